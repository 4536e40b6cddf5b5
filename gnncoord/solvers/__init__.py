"""Solvers: each maps an instance to a replay-checked :class:`SolveResult`."""

from __future__ import annotations

from collections.abc import Callable

from ..instance import Instance
from .astar import solve_astar
from .base import BudgetExceeded, SolveResult, SolverInputError
from .cjsg import solve_cjsg
from .focal import solve_focal
from .jsg import solve_jsg
from .naive import solve_naive
from .subteam import solve_subteam

SOLVERS: dict[str, Callable[..., SolveResult]] = {
    "astar": solve_astar,
    "jsg": solve_jsg,
    "cjsg": solve_cjsg,
    "naive": solve_naive,
}


def _solve_mip(inst: Instance, **options) -> SolveResult:
    from .mip import solve_mip  # imported on use: OR-Tools loads in about a second

    return solve_mip(inst, **options)


#: Anytime methods (SPEC section 7): best plan at ``time_limit``, ``lower_bound`` and ``proved_gap``.
ANYTIME = ("focal", "subteam", "mip")
SOLVERS["focal"] = solve_focal
SOLVERS["subteam"] = solve_subteam
SOLVERS["mip"] = _solve_mip


def _solve_qlearning(inst: Instance, **options) -> SolveResult:
    from ..seed_learners.qlearning import solve_qlearning  # imported on use: learners are heavier than solvers

    return solve_qlearning(inst, **options)


def _solve_ppo_mlp(inst: Instance, **options) -> SolveResult:
    from ..seed_learners.ppo_mlp import solve_ppo_mlp  # imported on use: torch must not load for the other methods

    return solve_ppo_mlp(inst, **options)


def _solve_gnn(inst: Instance, **options) -> SolveResult:
    from ..policy.solver import solve_gnn  # imported on use: torch must not load for the other methods

    return solve_gnn(inst, **options)


SOLVERS["gnn"] = _solve_gnn

#: Learned single-EG methods: their ``time_s`` is training plus inference and ``optimal`` is False.
SOLVERS["qlearning"] = _solve_qlearning
SOLVERS["ppo-mlp"] = _solve_ppo_mlp


def solve_many(instances: list[Instance], method: str = "astar", **options) -> list[SolveResult]:
    """Solve every instance; ``gnn`` decodes them in batches, the others one after another."""
    if method == "gnn":
        from ..policy.solver import solve_gnn_many

        return solve_gnn_many(instances, **options)
    return [solve(inst, method, **options) for inst in instances]


def solve(inst: Instance, method: str = "astar", **options) -> SolveResult:
    """Solve ``inst`` with ``method`` (see :data:`SOLVERS`); options go to the solver."""
    try:
        solver = SOLVERS[method]
    except KeyError:
        raise SolverInputError(f"unknown method {method!r}; choose from {', '.join(SOLVERS)}") from None
    return solver(inst, **options)


def solve_job(job: tuple) -> SolveResult | SolverInputError | BudgetExceeded:
    """One ``(instance or its dict, method, options)`` solve as an executor task: the result, or its
    input or budget error as a value (the caller decides how to report which instance failed)."""
    inst, method, options = job
    try:
        return solve(inst if isinstance(inst, Instance) else Instance.from_dict(inst), method, **options)
    except (SolverInputError, BudgetExceeded) as exc:
        return exc


__all__ = ["SOLVERS", "ANYTIME", "solve", "solve_job", "solve_many", "SolveResult", "BudgetExceeded", "SolverInputError"]
