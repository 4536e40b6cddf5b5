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


_frozen_depth = 0


@contextlib.contextmanager
def caller_heap_frozen():
    """Run a method with the caller's objects out of the garbage collector's view (:func:`gc.freeze`).

    A full collection scans every object alive; in a process that has loaded torch and solved for a while
    that is hundreds of thousands, and one such collection inside a 1 s limit took 0.35-0.45 s (a worker of
    the benchmark, 1,000 x 64). Frozen, collections scan only what the method itself allocates; the
    caller's objects are handed back to the collector when it returns. Nested calls freeze once.
    """
    global _frozen_depth
    if _frozen_depth:
        yield
        return
    _frozen_depth += 1
    gc.freeze()
    try:
        yield
    finally:
        _frozen_depth -= 1
        gc.unfreeze()


#: A deadline that never passes (the default of helpers that take one).
NO_DEADLINE = Deadline(None, "unbounded")


__all__ = ["BudgetExceeded", "Deadline", "NO_DEADLINE", "caller_heap_frozen"]
