"""The method registry: the classical solvers, the trained GNN policy and the seed's learners behind one ``solve``."""

from __future__ import annotations

from collections.abc import Callable

from .instance import Instance
from .solvers import ANYTIME, SOLVERS, BudgetExceeded, SolveResult, SolverInputError
from .solvers import WORK_UNITS as CLASSICAL_WORK_UNITS
from .solvers.base import imported_on_use, registered
from .solvers.clock import collector_paused
from .solvers.decentralised import WORK_UNIT as DECENTRALISED_WORK_UNIT

#: Every ``--method``: the classical solvers (:data:`gnncoord.solvers.SOLVERS`), the trained policy
#: (``gnn``) and the seed's single-EG learners, whose ``time_s`` is training plus inference and whose
#: ``optimal`` is False.
METHODS: dict[str, Callable[..., SolveResult]] = {
    **SOLVERS,
    "gnn": imported_on_use("gnncoord.policy.solver", "solve_gnn"),
    "dec-gnn": imported_on_use("gnncoord.policy.decentralised", "solve_dec_gnn"),
    "qlearning": imported_on_use("gnncoord.seed_learners.qlearning", "solve_qlearning"),
    "ppo-mlp": imported_on_use("gnncoord.seed_learners.ppo_mlp", "solve_ppo_mlp"),
}
#: Methods that take ``work_limit`` (SPEC section 7), and the unit each counts: the classical ones and ``gnn``.
WORK_UNITS = {**CLASSICAL_WORK_UNITS, "gnn": "policy decode steps and LNS steps", "dec-gnn": DECENTRALISED_WORK_UNIT}
#: Methods executed decentrally (SPEC section 9): they take ``view_radius``, ``message_hops``, ``message_rounds``.
DECENTRALISED = ("dec-gnn", "dec-astar")
#: Methods that take ``time_limit`` as a budget and return their best plan by then (SPEC section 7).
ANYTIME_METHODS = (*ANYTIME, "gnn")


def solve(inst: Instance, method: str = "astar", **options) -> SolveResult:
    """Solve ``inst`` with ``method`` (see :data:`METHODS`); options go to the method."""
    solver = registered(METHODS, method)
    with collector_paused():  # the limit is the method's, not the collector's (clock.collector_paused)
        return solver(inst, **options)


def solve_many(instances: list[Instance], method: str = "astar", **options) -> list[SolveResult]:
    """Solve every instance; ``gnn`` decodes them in batches, the others one after another."""
    if method == "gnn":
        from .policy.solver import solve_gnn_many  # imported on use, as in :data:`METHODS`

        with collector_paused():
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


__all__ = ["METHODS", "ANYTIME_METHODS", "DECENTRALISED", "WORK_UNITS",
           "solve", "solve_many", "solve_job", "SolveResult", "BudgetExceeded",
           "SolverInputError"]
