"""The method registry: the classical solvers, the trained GNN policy and the seed's learners behind one ``solve``."""

from __future__ import annotations

from collections.abc import Callable

from .instance import Instance
from .solvers import ANYTIME, SOLVERS, BudgetExceeded, SolveResult, SolverInputError


def _solve_gnn(inst: Instance, **options) -> SolveResult:
    from .policy.solver import solve_gnn  # imported on use: torch must not load for the other methods

    return solve_gnn(inst, **options)


def _solve_qlearning(inst: Instance, **options) -> SolveResult:
    from .seed_learners.qlearning import solve_qlearning  # imported on use: learners are heavier than solvers

    return solve_qlearning(inst, **options)


def _solve_ppo_mlp(inst: Instance, **options) -> SolveResult:
    from .seed_learners.ppo_mlp import solve_ppo_mlp  # imported on use: torch must not load for the other methods

    return solve_ppo_mlp(inst, **options)


#: Every ``--method``: the classical solvers (:data:`gnncoord.solvers.SOLVERS`), the trained policy
#: (``gnn``) and the seed's single-EG learners, whose ``time_s`` is training plus inference and whose
#: ``optimal`` is False.
METHODS: dict[str, Callable[..., SolveResult]] = {
    **SOLVERS,
    "gnn": _solve_gnn,
    "qlearning": _solve_qlearning,
    "ppo-mlp": _solve_ppo_mlp,
}
#: Methods that take ``time_limit`` as a budget and return their best plan by then (SPEC section 7).
ANYTIME_METHODS = (*ANYTIME, "gnn")


def solve(inst: Instance, method: str = "astar", **options) -> SolveResult:
    """Solve ``inst`` with ``method`` (see :data:`METHODS`); options go to the method."""
    try:
        solver = METHODS[method]
    except KeyError:
        raise SolverInputError(f"unknown method {method!r}; choose from {', '.join(METHODS)}") from None
    return solver(inst, **options)


def solve_many(instances: list[Instance], method: str = "astar", **options) -> list[SolveResult]:
    """Solve every instance; ``gnn`` decodes them in batches, the others one after another."""
    if method == "gnn":
        from .policy.solver import solve_gnn_many  # imported on use, as in :data:`METHODS`

        return solve_gnn_many(instances, **options)
    return [solve(inst, method, **options) for inst in instances]


def solve_job(job: tuple) -> SolveResult | SolverInputError | BudgetExceeded:
    """One ``(instance or its dict, method, options)`` solve as an executor task: the result, or its
    input or budget error as a value (the caller decides how to report which instance failed)."""
    inst, method, options = job
    try:
        return solve(inst if isinstance(inst, Instance) else Instance.from_dict(inst), method, **options)
    except (SolverInputError, BudgetExceeded) as exc:
        return exc


__all__ = ["METHODS", "ANYTIME_METHODS", "solve", "solve_many", "solve_job", "SolveResult", "BudgetExceeded",
           "SolverInputError"]
