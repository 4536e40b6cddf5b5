"""Statistics for comparing methods on a benchmark: bootstrap intervals, paired cost ratios, win / tie / loss
counts and the primal integral of an anytime trace.

Every interval is a seeded percentile bootstrap, so the same rows give the same interval on any machine.
Paired comparisons resample instances, never runs of one method alone: the two methods' costs on an
instance stay together, which is what lets a 1-2% difference be resolved on instances whose costs differ
by far more than that.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Bootstrap resamples per interval: the percentile ends move by well under 0.001 between seeds at this count
#: on 30-instance cells.
RESAMPLES = 10_000
#: Two costs within this relative difference are a tie.
TIE_TOLERANCE = 1e-6
#: Where the primal integral's log-time axis starts (s): a method's first millisecond is not held against it.
INTEGRAL_START_S = 1e-3


@dataclass(frozen=True)
class Interval:
    """An estimate with its confidence interval ``[low, high]`` at ``level`` over ``n`` instances."""

    estimate: float
    low: float
    high: float
    level: float
    n: int

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2

    def excludes(self, value: float) -> bool:
        """Whether ``value`` lies outside the interval (e.g. 1 for a paired ratio: a real difference)."""
        return value < self.low or value > self.high

    def to_dict(self) -> dict:
        return {"estimate": self.estimate, "low": self.low, "high": self.high, "level": self.level, "n": self.n}


def _values(values: Sequence[float], what: str) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 or not len(x):
        raise ValueError(f"{what}: need a non-empty list of numbers")
    if not np.isfinite(x).all():
        raise ValueError(f"{what}: every value must be finite")
    return x


def bootstrap_mean(values: Sequence[float], level: float = 0.95, resamples: int = RESAMPLES,
                   seed: int = 0) -> Interval:
    """The mean of ``values`` with its percentile-bootstrap interval (one value: a zero-width interval)."""
    x = _values(values, "bootstrap_mean")
    if not 0 < level < 1:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    if len(x) == 1:
        return Interval(float(x[0]), float(x[0]), float(x[0]), level, 1)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), size=(resamples, len(x)))].mean(axis=1)
    low, high = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return Interval(float(x.mean()), float(low), float(high), level, len(x))


def paired_ratio(costs: Sequence[float], baseline: Sequence[float], level: float = 0.95,
                 resamples: int = RESAMPLES, seed: int = 0) -> Interval:
    """The geometric mean over instances of ``cost / baseline cost`` with its paired bootstrap interval.

    Below 1: the method is cheaper than the baseline. A geometric mean, so that a method twice as expensive
    on one instance and half on another ties, and the ratio of B to A is the inverse of A to B.
    """
    a, b = _values(costs, "paired_ratio costs"), _values(baseline, "paired_ratio baseline")
    if len(a) != len(b):
        raise ValueError(f"paired_ratio: {len(a)} costs against {len(b)} baseline costs (pairs must match)")
    if (a <= 0).any() or (b <= 0).any():
        raise ValueError("paired_ratio: costs must be positive")
    logs = bootstrap_mean(np.log(a / b), level, resamples, seed)
    return Interval(math.exp(logs.estimate), math.exp(logs.low), math.exp(logs.high), level, logs.n)


def win_tie_loss(costs: Sequence[float], baseline: Sequence[float],
                 tolerance: float = TIE_TOLERANCE) -> tuple[int, int, int]:
    """How many instances the method is cheaper than, ties with, and is dearer than the baseline on."""
    a, b = _values(costs, "win_tie_loss costs"), _values(baseline, "win_tie_loss baseline")
    if len(a) != len(b):
        raise ValueError(f"win_tie_loss: {len(a)} costs against {len(b)} baseline costs (pairs must match)")
    tie = np.abs(a - b) <= tolerance * np.maximum(1.0, np.maximum(np.abs(a), np.abs(b)))
    return int(((a < b) & ~tie).sum()), int(tie.sum()), int(((a > b) & ~tie).sum())


def primal_integral(trace: Sequence[tuple[float, float]], lower_bound: float, time_limit: float,
                    start: float = INTEGRAL_START_S) -> float:
    """The normalised area under ``gap(t) - 1`` over log time, from ``start`` to ``time_limit`` seconds.

    ``trace``: ``(time_s, cost)`` of every improvement, in time order (an anytime method's first entry
    is its first plan). Before the first plan the gap counts as the first plan's, so a method is charged
    for a late start only through what it then holds; after the last entry the last cost stands.
    The result is 0 for a method that holds a proved optimum from ``start`` on, and equals ``g - 1`` for
    one that holds gap ``g`` throughout; over log time, the first second weighs as much as the next ten.
    """
    if lower_bound <= 0 or not math.isfinite(lower_bound):
        raise ValueError(f"primal_integral: the lower bound must be positive and finite, got {lower_bound}")
    if not time_limit > start:
        raise ValueError(f"primal_integral: the time limit must exceed the start {start} s, got {time_limit}")
    points = [(float(t), float(c)) for t, c in trace]
    if not points:
        raise ValueError("primal_integral: the trace holds no plan")
    if any(t1 < t0 for (t0, _), (t1, _) in zip(points, points[1:])):
        raise ValueError("primal_integral: trace times must be in order")
    span = math.log(time_limit / start)
    area, gap = 0.0, points[0][1] / lower_bound - 1
    previous = start
    for t, cost in points:
        t = min(max(t, start), time_limit)
        area += gap * math.log(t / previous)
        previous, gap = t, cost / lower_bound - 1
    area += gap * math.log(time_limit / previous)
    return area / span


__all__ = ["Interval", "bootstrap_mean", "paired_ratio", "win_tie_loss", "primal_integral", "RESAMPLES"]
