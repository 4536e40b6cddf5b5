"""Sub-team decomposition: groups formed where coordination pays, solved exactly, run one after another.

In the spirit of independence detection (Standley 2010) and RHOC-A* (Limbu et al.), with
large-neighbourhood search on top: the sub-team LNS of :mod:`gnncoord.solvers.lns` with its classical
hooks (proximity scores propose, A* re-plans). Its phases:

1. **Singletons.** An agent alone is never supported, so its optimum is its nominal shortest path;
   all of them walking at once is the naive plan, the first incumbent, and run one after another
   (idle agents may then support) the second.
2. **Pairs where coordination pays.** A cheap score estimates what each pair could save: for each
   risky edge on one agent's supported-cost shortest path, the saving ``c_e - w_e`` less the
   detour the partner would make to pass a support node on its own way. The best-scored pairs
   are solved exactly (``astar``'s search, pruned by what the two pay apart), and a maximum-weight
   matching on the measured savings picks disjoint pairs.
3. **Merges.** Groups whose members score together are merged while the merged group's optimum
   is cheaper than the groups apart, up to ``lns.EXACT_GROUP_SIZE`` agents (a group whose exact
   solve runs out of its share is retried once by weighted A*, ``w =`` ``lns.LARGE_GROUP_WEIGHT``).
4. **Large-neighbourhood improvement** until the time runs out: a random group (drawn by its
   cost) and one or two groups that score with it are re-solved jointly, exactly when small
   enough and by weighted A* otherwise, and kept when cheaper; one step in five instead tries a
   random order of the groups, since the anytime protocol's support pass lets agents that wait
   for their turn support the crossings of the group that moves, and who waits where depends on
   the order.

Composition (SPEC section 7): waiting is free and the objective has no time term, so the plans of
disjoint groups executed one after another, everyone else staying, form a valid plan whose cost is
the sum of theirs. That plan has (sum of the groups' lengths) x N entries: on a team of hundreds it
would take longer to replay than the limit, so beyond ``lns.SEQUENTIAL_MAX_ENTRIES`` the groups run
side by side instead (:meth:`gnncoord.solvers.lns.Decomposition.compose`). Every composed plan is
replayed before it is kept. Every group solve runs under a share of the budget (``lns.GROUP_SHARE``
of the limit, capped at ``lns.MAX_GROUP_BUDGET`` seconds), so no single group can use it up, and
every table of the decomposition is built under the incumbent's clock: on a team of thousands the
naive plan may be all the time allows. The search ends at the limit, at a proved optimum, or after
50 N random-neighbourhood steps in a row that keep nothing.
The bound reported is the baseline bound (sub-team costs are not bounds on the whole team).
"""

from __future__ import annotations

import time

from ..instance import Instance
from .anytime import Incumbent
from .base import SolveResult
from .lns import EXACT_GROUP_SIZE, MAX_GROUP_SIZE, WORK_UNIT, Decomposition, SubteamLNS


def solve_subteam(inst: Instance, *, time_limit: float | None = None, seed: int = 0, work_limit: float | None = None,
                  **_ignored) -> SolveResult:
    """Best composed plan within ``time_limit`` and ``work_limit`` LNS steps (module docstring)."""
    imported = time.perf_counter()
    import networkx  # noqa: F401  (outside the limit, SPEC section 7, reported as ``import_s``)

    started = time.perf_counter()
    incumbent = Incumbent(inst, "subteam", time_limit, started, work_limit=work_limit, work_unit=WORK_UNIT)
    search = SubteamLNS(Decomposition(inst, incumbent, seed, incumbent.offer_naive()))
    stats = {"import_s": round(started - imported, 4), **search.run()}
    return incumbent.result(stats)


__all__ = ["solve_subteam", "EXACT_GROUP_SIZE", "MAX_GROUP_SIZE"]
