"""The classical solvers, exact and anytime: each maps an instance to a replay-checked :class:`SolveResult`.

The learned methods join them in :mod:`gnncoord.methods`; this package knows nothing of learning.
"""

from __future__ import annotations

from collections.abc import Callable

from ..instance import Instance
from .astar import solve_astar
from .base import SolveResult, SolverInputError, imported_on_use, registered
from .cjsg import solve_cjsg
from .clock import BudgetExceeded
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
    "mip": imported_on_use("gnncoord.solvers.mip", "solve_mip"),  # OR-Tools loads in about a second
}
#: Anytime methods (SPEC section 7): best plan at ``time_limit``, ``lower_bound`` and ``proved_gap``.
ANYTIME = ("focal", "subteam", "mip")


def solve(inst: Instance, method: str = "astar", **options) -> SolveResult:
    """Solve ``inst`` with the classical ``method`` (see :data:`SOLVERS`; every method: :mod:`gnncoord.methods`)."""
    return registered(SOLVERS, method)(inst, **options)


__all__ = ["SOLVERS", "ANYTIME", "solve", "SolveResult", "BudgetExceeded", "SolverInputError"]
