"""The anytime protocol (SPEC section 7): an incumbent plan, a proved bound, a wall-clock limit.

Every anytime method holds an :class:`Incumbent` from its first plan on: each plan it offers is
replayed through the dynamics, improved by letting idle agents support (never worse), and
replayed again before it is kept, so the method can be stopped at any moment with a
valid answer. The result records the trace of improvements ``(seconds, cost)``, the time the
returned plan was found and the best bound proved on the way.
"""

from __future__ import annotations

import math
import time

from ..dynamics import replay
from ..instance import Instance
from .base import PROOF_TOLERANCE, BudgetExceeded, SolveResult, finish
from .bounds import baseline_lower_bound
from .support_pass import improve_support

#: ``--time-limit`` of an anytime method when none is given.
DEFAULT_TIME_LIMIT = 10.0
#: Share of the limit kept back from the search for wrapping up (freeing a search's millions of
#: states, recovering and replaying the plan), so the whole call ends within the limit.
WRAP_UP_SHARE = 0.08


class Incumbent:
    """The best valid plan found so far, with its cost, when it was found and the bound proved."""

    def __init__(self, inst: Instance, method: str, time_limit: float | None, started: float | None = None,
                 improve: bool = True):
        self.inst = inst
        self.improve = improve
        self.method = method
        self.started = time.perf_counter() if started is None else started
        self.time_limit = DEFAULT_TIME_LIMIT if time_limit is None else float(time_limit)
        self.deadline = self.started + self.time_limit * (1 - WRAP_UP_SHARE)  # when the work stops
        self.plan: list[list[int]] | None = None
        self.cost = math.inf
        self.found_at: float | None = None
        self.lower_bound = baseline_lower_bound(inst)
        self.trace: list[tuple[float, float]] = []  # (seconds since start, cost) per improvement

    # ------------------------------------------------------------------ time
    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    def remaining(self) -> float:
        return max(0.0, self.deadline - time.perf_counter())

    def expired(self) -> bool:
        return time.perf_counter() >= self.deadline

    # ------------------------------------------------------------------ plans and bounds
    def offer(self, plan, claimed_cost: float | None = None) -> bool:
        """Replay ``plan``, let idle agents support (:func:`~.support_pass.improve_support`), and keep
        the result if it reaches the goals more cheaply. Returns whether it was kept."""
        plan = [[int(a) for a in step] for step in plan]
        rep = replay(self.inst, plan)
        if not rep.reached:
            raise AssertionError(f"{self.method}: offered a plan that does not reach the goals")
        if claimed_cost is not None and not math.isclose(rep.cost, claimed_cost, rel_tol=1e-9, abs_tol=1e-9):
            raise AssertionError(f"{self.method}: claimed cost {claimed_cost} but the plan replays to {rep.cost}")
        if self.improve:
            better = improve_support(self.inst, plan)
            better_rep = replay(self.inst, better)
            if not better_rep.reached or better_rep.cost > rep.cost + PROOF_TOLERANCE * max(1.0, rep.cost):
                raise AssertionError(f"{self.method}: the support pass made a plan worse")
            plan, rep = better, better_rep
        if rep.cost < self.cost - PROOF_TOLERANCE * max(1.0, self.cost if self.cost < math.inf else 1.0):
            self.plan, self.cost, self.found_at = plan, rep.cost, self.elapsed()
            self.trace.append((round(self.found_at, 6), rep.cost))
            return True
        return False

    def raise_bound(self, bound: float | None) -> None:
        """Record a proved lower bound (ignored when None or weaker than the one held)."""
        if bound is not None and bound > self.lower_bound:
            self.lower_bound = bound

    def solved(self) -> bool:
        """The incumbent meets the bound: nothing is left to improve."""
        return self.plan is not None and self.cost <= self.lower_bound * (1 + PROOF_TOLERANCE) + PROOF_TOLERANCE

    # ------------------------------------------------------------------ the answer
    def result(self, stats: dict | None = None) -> SolveResult:
        """The incumbent as a replay-checked result; :class:`BudgetExceeded` if there is none."""
        if self.plan is None:
            raise BudgetExceeded(f"{self.method}: time budget of {self.time_limit:g} s exceeded before any plan "
                                 f"was found", lower_bound=self.lower_bound)
        bound = min(self.lower_bound, self.cost)
        stats = {**(stats or {}), "trace": self.trace, "time_limit_s": self.time_limit}
        return finish(self.inst, self.method, self.plan, optimal=self.solved(), started=self.started,
                      claimed_cost=self.cost, stats=stats, lower_bound=bound, time_to_best=self.found_at)


def validate_time_limit(time_limit: float | None) -> float | None:
    """Reject a non-positive or non-finite limit with a ``ValueError`` naming it."""
    if time_limit is not None and not (time_limit > 0 and math.isfinite(time_limit)):
        raise ValueError(f"time_limit must be a finite number > 0, got {time_limit!r}")
    return time_limit
