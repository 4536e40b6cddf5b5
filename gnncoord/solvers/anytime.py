"""The anytime protocol (SPEC section 7): an incumbent plan, a proved bound, a wall-clock and a work limit.

Every anytime method holds an :class:`Incumbent` from its first plan on: each plan it offers is
replayed through the dynamics, improved by letting idle agents support (never worse), and
replayed again before it is kept, so the method can be stopped at any moment with a valid answer.
The result records the trace of improvements ``(seconds, cost)``, the time the returned plan was
found and the best bound proved on the way. A *work limit* counts the method's own unit
(:meth:`Incumbent.spend`); under a work limit alone there is no wall clock, and the answer is a
function of the instance, the seed and the limit.
"""

from __future__ import annotations

import math
import time

from ..dynamics import Replay, replay
from ..instance import Instance
from .base import PROOF_TOLERANCE, SolveResult, finish
from .bounds import DETOUR_SHARE, baseline_lower_bound, detour_bound
from .clock import BudgetExceeded, Deadline
from .naive import AgentPaths, agent_paths
from .support_pass import improve_support

#: ``--time-limit`` of an anytime method when none is given.
DEFAULT_TIME_LIMIT = 10.0
#: Share of the limit kept back from the search for wrapping up (freeing a search's millions of
#: states, recovering and replaying the plan, the support pass of the last offer), so the whole call
#: ends within the limit.
WRAP_UP_SHARE = 0.08
#: Seconds to replay one plan entry (a step of one agent) and convert it, with a margin of two over
#: the dev box's ~0.5 us (a team of thousands has plans of millions of entries).
REPLAY_SECONDS_PER_ENTRY = 1e-6


class Incumbent:
    """The best valid plan found so far, with its cost, when it was found and the bound proved.

    ``clock`` is the method's :class:`~.base.Deadline` (the limit less :data:`WRAP_UP_SHARE`): every
    long loop of the method checks it. The baseline bound is proved by :meth:`offer_naive`, after the
    first plan (on a big team either can take seconds).
    """

    def __init__(self, inst: Instance, method: str, time_limit: float | None, started: float | None = None,
                 improve: bool = True, work_limit: float | None = None, work_unit: str = ""):
        self.inst = inst
        self.improve = improve
        self.method = method
        self.started = time.perf_counter() if started is None else started
        self.work_limit, self.work_unit, self.work_used = work_limit, work_unit, 0.0
        if time_limit is None:  # a work limit alone: no wall clock at all (SPEC section 7)
            time_limit = math.inf if work_limit is not None else DEFAULT_TIME_LIMIT
        self.time_limit = float(time_limit)
        self.deadline = self.started + self.time_limit * (1 - WRAP_UP_SHARE)  # when the work stops
        self.clock = Deadline(self.time_limit if math.isfinite(self.time_limit) else None, method, end=self.deadline)
        self.plan: list[list[int]] | None = None
        self.replayed: Replay | None = None  # the replay of ``plan``
        self.cost = math.inf
        self.found_at: float | None = None
        self.source: str | None = None  # which step of the method found the kept plan (``offer``'s label)
        self.baseline: float | None = None  # the baseline bound, once proved
        self.lower_bound = 0.0
        self.trace: list[tuple[float, float]] = []  # (seconds since start, cost) per improvement
        self.naive_offer_s = 0.0  # seconds :meth:`offer_naive`'s offer took (its replays and support pass)

    # ------------------------------------------------------------------ time
    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    def remaining(self) -> float:
        return self.clock.remaining()

    def expired(self) -> bool:
        """The time limit has passed or the work limit is spent."""
        return self.clock.expired() or self.work_left() <= 0

    def timed(self) -> bool:
        """Whether a wall-clock limit applies (not under a work limit alone)."""
        return math.isfinite(self.time_limit)

    # ------------------------------------------------------------------ work
    def spend(self, amount: float = 1.0) -> None:
        """Count ``amount`` units of the method's work against the work limit."""
        self.work_used += amount

    def work_left(self) -> float:
        return math.inf if self.work_limit is None else self.work_limit - self.work_used

    def replay_seconds(self, plan) -> float:
        """About how long replaying ``plan`` twice takes (time proportional to its steps x agents)."""
        return 2 * len(plan) * self.inst.num_agents * REPLAY_SECONDS_PER_ENTRY

    def affords(self, plan) -> bool:
        """Whether ``plan`` can still be offered and returned within the limit (the clock may have
        passed, the limit not yet)."""
        return time.perf_counter() + self.replay_seconds(plan) < self.started + self.time_limit

    # ------------------------------------------------------------------ plans and bounds
    def offer(self, plan, claimed_cost: float | None = None, source: str = "") -> bool:
        """Replay ``plan``, let idle agents support (:func:`~.support_pass.improve_support`), and keep
        the result if it reaches the goals more cheaply, labelled ``source``. Returns whether it was kept."""
        plan = [[int(a) for a in step] for step in plan]
        rep = replay(self.inst, plan)
        if not rep.reached:
            raise AssertionError(f"{self.method}: offered a plan that does not reach the goals")
        if claimed_cost is not None and not math.isclose(rep.cost, claimed_cost, rel_tol=1e-9, abs_tol=1e-9):
            raise AssertionError(f"{self.method}: claimed cost {claimed_cost} but the plan replays to {rep.cost}")
        if self.improve:
            # the pass may use the wrap-up time, less what replaying its result takes
            until = Deadline(self.time_limit, self.method, end=self.started + self.time_limit - self.replay_seconds(plan))
            better = improve_support(self.inst, plan, until)
            if better != plan:  # (the limit may have stopped the pass before any change)
                better_rep = replay(self.inst, better)
                if not better_rep.reached or better_rep.cost > rep.cost + PROOF_TOLERANCE * max(1.0, rep.cost):
                    raise AssertionError(f"{self.method}: the support pass made a plan worse")
                plan, rep = better, better_rep
        if rep.cost < self.cost - PROOF_TOLERANCE * max(1.0, self.cost if self.cost < math.inf else 1.0):
            self.plan, self.replayed, self.cost, self.found_at = plan, rep, rep.cost, self.elapsed()
            self.source = source
            self.trace.append((round(self.found_at, 6), rep.cost))
            return True
        return False

    def offer_naive(self) -> AgentPaths:
        """The first incumbent, the naive plan (always valid), then the baseline bound; returns the
        agents' paths it was made of.

        :class:`BudgetExceeded` when even the naive plan cannot be built in time (no plan at all);
        a bound cut short by the clock is the partial sum :func:`~.bounds.baseline_lower_bound` proves.
        """
        try:
            paths = agent_paths(self.inst, self.clock)
        except BudgetExceeded as exc:
            raise BudgetExceeded(f"{exc} before the first plan (the naive one) was built") from None
        began = time.perf_counter()
        self.offer(paths.plan(), paths.cost, source="naive")
        self.naive_offer_s = time.perf_counter() - began  # what offering a plan of the team's length costs here
        self.prove_baseline()
        return paths

    def prove_baseline(self) -> None:
        if self.baseline is None:
            self.baseline = baseline_lower_bound(self.inst, self.clock)
            self.raise_bound(self.baseline)

    def prove_detour_bound(self) -> float:
        """Raise the bound to :func:`~gnncoord.solvers.bounds.detour_bound`, proved within
        :data:`~gnncoord.solvers.bounds.DETOUR_SHARE` of the time limit (cut short, the bound held stands);
        returns the bound held."""
        clock = None
        if self.timed():
            share = DETOUR_SHARE * self.time_limit
            clock = Deadline(share, f"{self.method} bound", end=min(self.deadline, time.perf_counter() + share))
        self.raise_bound(detour_bound(self.inst, clock))
        return self.lower_bound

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
            budget = f"time budget of {self.time_limit:g} s" if self.timed() else f"work budget of {self.work_limit:g}"
            raise BudgetExceeded(f"{self.method}: {budget} exceeded before any plan was found",
                                 lower_bound=self.lower_bound)
        self.prove_baseline()
        bound = min(self.lower_bound, self.cost)
        stats = {**(stats or {}), "trace": self.trace, "time_limit_s": self.time_limit if self.timed() else None}
        if self.work_limit is not None:
            stats.update(work_limit=self.work_limit, work_used=self.work_used, work_unit=self.work_unit)
        return finish(self.inst, self.method, self.plan, optimal=self.solved(), started=self.started,
                      claimed_cost=self.cost, stats=stats, lower_bound=bound, time_to_best=self.found_at,
                      baseline=self.baseline, replayed=self.replayed)


def validate_time_limit(time_limit: float | None, what: str = "time_limit") -> float | None:
    """Reject a non-positive or non-finite limit (a time or, named by ``what``, a work limit) with a
    ``ValueError`` naming it."""
    if time_limit is not None and not (time_limit > 0 and math.isfinite(time_limit)):
        raise ValueError(f"{what} must be a finite number > 0, got {time_limit!r}")
    return time_limit
