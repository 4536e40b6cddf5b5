"""Bounded-suboptimal search: weighted A* over ``astar``'s canonical joint steps, with a proof.

With ``weight = w >= 1`` one weighted-A* search (``f = g + w h``, states closed once) returns a plan
that costs at most ``w`` times the optimum, because ``h`` is consistent (Likhachev, Gordon and
Thrun 2003), so the result carries the bound ``cost / w``. Without a weight the method is anytime,
in the manner of ARA*: searches with decreasing weights (:data:`WEIGHT_SCHEDULE`), each pruned
by the incumbent's cost (a state with ``g + h`` at or above it cannot lead to a cheaper plan),
until the last one, plain A* (``w = 1``), proves optimality or the time runs out; an A* search
stopped by the clock still proves the largest ``f`` it expanded. The naive plan is the first
incumbent, so there is always an answer. The canonical steps are those of ``astar`` (its
docstring proves they lose no optimality), so every bound here holds for the full step rule.
"""

from __future__ import annotations

import math
import time

from ..instance import Instance
from .anytime import Incumbent
from .astar import DEFAULT_MEMORY_BUDGET, ExpansionLimit, SearchModel, best_first_search
from .base import SolveResult
from .clock import BudgetExceeded

#: The unit of focal's work limit.
WORK_UNIT = "node expansions"
#: Weights of the anytime schedule, largest first; the last, 1, is A*.
WEIGHT_SCHEDULE = (3.0, 2.0, 1.5, 1.25, 1.1, 1.05, 1.0)


def solve_focal(inst: Instance, *, time_limit: float | None = None, weight: float | None = None,
                memory_budget: int = DEFAULT_MEMORY_BUDGET, work_limit: float | None = None, **_ignored) -> SolveResult:
    """Best plan within ``time_limit`` and ``work_limit`` node expansions (summed over its searches; module
    docstring); ``weight`` fixes one bounded search."""
    if weight is not None and not (weight >= 1 and math.isfinite(weight)):
        raise ValueError(f"weight must be a finite number >= 1, got {weight!r}")
    started = time.perf_counter()
    incumbent = Incumbent(inst, "focal", time_limit, started, work_limit=work_limit, work_unit=WORK_UNIT)
    incumbent.offer_naive()
    incumbent.prove_detour_bound()
    schedule = WEIGHT_SCHEDULE if weight is None else (float(weight),)
    runs = []
    try:  # a big team's distance tables alone can outlast the limit: the naive plan is then the answer
        model = SearchModel(inst, symmetry=True, prune=True, clock=incumbent.clock, decompose=True)
    except BudgetExceeded as exc:
        runs.append({"outcome": "budget", "message": f"building the model: {exc}"})
        schedule = ()
    for w in schedule:
        if incumbent.solved() or incumbent.expired():
            break
        left = incumbent.work_left()
        try:
            found = best_first_search(model, weight=w, deadline=incumbent.deadline, memory_budget=memory_budget,
                                      upper_bound=incumbent.cost, max_expansions=left, what=f"focal w={w:g}")
        except BudgetExceeded as exc:  # time, memory, or the work limit's expansions
            incumbent.raise_bound(exc.lower_bound)
            if isinstance(exc, ExpansionLimit):
                incumbent.spend(left)
            runs.append({"weight": w, "outcome": "budget", "message": str(exc)})
            break
        incumbent.spend(found.stats["expanded"])
        runs.append({"weight": w, "outcome": "plan" if found.chain else "none cheaper",
                     "cost": found.cost, "expanded": found.stats["expanded"]})
        if found.chain is None:
            # Exhausted below the incumbent U: a plan cheaper than U / w would keep a state with
            # g + h <= w (g* + h) < U open (states closed once have g <= w g*), so OPT >= U / w
            # (w = 1: the incumbent is optimal).
            incumbent.raise_bound(incumbent.cost / w)
            continue
        incumbent.offer(model.plan(found.chain), found.cost)
        incumbent.raise_bound(found.cost / w)
    return incumbent.result({"runs": runs, "weight": weight})
