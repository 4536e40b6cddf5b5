"""The classical solvers, exact and anytime: each maps an instance to a replay-checked :class:`SolveResult`.

The learned methods join them in :mod:`gnncoord.methods`; this package knows nothing of learning.
"""

from __future__ import annotations

from collections.abc import Callable

from ..instance import Instance
from . import alns, astar, decentralised, focal, lns, mip
from .astar import solve_astar
from .base import SolveResult, SolverInputError, registered
from .cjsg import solve_cjsg
from .clock import BudgetExceeded, collector_paused
from .focal import solve_focal
from .jsg import solve_jsg
from .naive import solve_naive
from .subteam import solve_subteam

#: Every classical method by name.
SOLVERS: dict[str, Callable[..., SolveResult]] = {
    "astar": solve_astar,
    "jsg": solve_jsg,
    "cjsg": solve_cjsg,
    "naive": solve_naive,
    "focal": solve_focal,
    "subteam": solve_subteam,
    "alns": alns.solve_alns,
    "mip": mip.solve_mip,  # OR-Tools itself loads inside solve_mip, outside its limit
    "dec-astar": decentralised.solve_dec_astar,
}
#: Anytime methods (SPEC section 7): best plan at ``time_limit``, ``lower_bound`` and ``proved_gap``.
ANYTIME = ("focal", "subteam", "alns", "mip")
#: Methods that take ``work_limit`` (SPEC section 7), and the unit each counts.
WORK_UNITS = {"astar": astar.WORK_UNIT, "focal": focal.WORK_UNIT, "subteam": lns.WORK_UNIT, "alns": lns.WORK_UNIT,
              "mip": mip.WORK_UNIT, "dec-astar": decentralised.WORK_UNIT}


def solve(inst: Instance, method: str = "astar", **options) -> SolveResult:
    """Solve ``inst`` with the classical ``method`` (see :data:`SOLVERS`; every method: :mod:`gnncoord.methods`)."""
    solver = registered(SOLVERS, method)
    with collector_paused():  # the limit is the method's, not the collector's (clock.collector_paused)
        return solver(inst, **options)


__all__ = ["SOLVERS", "ANYTIME", "WORK_UNITS", "solve", "SolveResult", "BudgetExceeded", "SolverInputError"]
