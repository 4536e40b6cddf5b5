"""The budgets every method runs under: one wall-clock deadline shared by its phases, and the error when one runs out."""

from __future__ import annotations

import contextlib
import gc
import math
import time


class BudgetExceeded(RuntimeError):
    """A solver ran out of its time or memory budget; it returns nothing partial.

    ``lower_bound`` is what the search had proved by then (e.g. the largest ``f`` that ``astar``
    expanded), or None.
    """

    def __init__(self, message: str, lower_bound: float | None = None):
        super().__init__(message)
        self.lower_bound = lower_bound


class Deadline:
    """A wall-clock budget shared by every phase of a method; ``check()`` raises :class:`BudgetExceeded`
    once it has passed.

    Every loop whose iteration can take long (per agent, per goal, per chunk of Dijkstra rows, per
    search expansion) calls ``check()`` or ``expired()``: a ``perf_counter`` call, far below any
    iteration's own cost, so no phase runs on past the end. ``seconds`` is the budget that messages
    name; ``end`` (a ``time.perf_counter()`` value) defaults to now plus ``seconds`` and may be set
    earlier, as anytime methods do to keep time back for wrapping up.
    """

    def __init__(self, seconds: float | None, what: str, end: float | None = None):
        self.seconds = seconds
        self.what = what
        if end is None:
            end = math.inf if seconds is None else time.perf_counter() + seconds
        self.end = end

    def expired(self) -> bool:
        return time.perf_counter() > self.end

    def remaining(self) -> float:
        return max(0.0, self.end - time.perf_counter())

    def check(self) -> None:
        if time.perf_counter() > self.end:
            budget = "time budget" if self.seconds is None else f"time budget of {self.seconds:g} s"
            raise BudgetExceeded(f"{self.what}: {budget} exceeded")


_paused_depth = 0


@contextlib.contextmanager
def collector_paused():
    """Run a method with Python's cyclic garbage collector paused.

    A full collection scans every object alive. In a benchmark worker that had loaded torch, one took
    0.35-0.45 s inside a 1 s limit (1,000 x 64); inside a search it rescans the tables and states the
    method itself built (focal at 2,000 x 128: four collections of 0.02-0.1 s in 1 s). Either breaks the
    time limit and steals the method's time. The searches' data (tuples, lists, dicts) is freed by
    reference counting; only cyclic garbage waits, and the collector takes it up where it left off when
    the method returns (no object changes generation, unlike :func:`gc.freeze`). Nested calls pause once.
    """
    global _paused_depth
    if _paused_depth or not gc.isenabled():
        yield
        return
    _paused_depth += 1
    gc.disable()
    try:
        yield
    finally:
        _paused_depth -= 1
        gc.enable()


#: A deadline that never passes (the default of helpers that take one).
NO_DEADLINE = Deadline(None, "unbounded")


__all__ = ["BudgetExceeded", "Deadline", "NO_DEADLINE", "collector_paused"]
