"""Benchmark statistics: intervals that cover, paired ratios that pair, ties, and the primal integral."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gnncoord.stats import bootstrap_mean, paired_ratio, primal_integral, win_tie_loss


def test_the_bootstrap_interval_covers_the_true_mean_about_as_often_as_it_says():
    rng = np.random.default_rng(1)
    covered = sum(bootstrap_mean(rng.normal(5.0, 2.0, size=30), resamples=2000, seed=k).excludes(5.0) is False
                  for k in range(200))
    assert 0.88 <= covered / 200 <= 0.99  # a percentile bootstrap at n = 30 under-covers slightly


def test_the_same_seed_gives_the_same_interval_and_a_single_value_has_no_width():
    values = [1.0, 1.2, 0.9, 1.5, 1.1]
    assert bootstrap_mean(values, seed=3) == bootstrap_mean(values, seed=3)
    one = bootstrap_mean([2.5])
    assert one.low == one.high == one.estimate == 2.5


def test_pairing_resolves_a_small_difference_that_the_spread_of_instances_hides():
    rng = np.random.default_rng(0)
    baseline = rng.uniform(50, 500, size=30)  # instance costs spread over a factor 10
    method = baseline * rng.uniform(0.975, 0.985, size=30)  # 2% cheaper on every instance
    ratio = paired_ratio(method, baseline)
    assert ratio.excludes(1.0) and ratio.high < 0.99 and ratio.half_width < 0.005
    assert ratio.estimate == pytest.approx(0.98, abs=0.003)
    unpaired = bootstrap_mean(method).low < bootstrap_mean(baseline).high  # the unpaired intervals overlap
    assert unpaired


def test_the_ratio_is_symmetric_and_identical_costs_give_exactly_one():
    a, b = [10.0, 20.0, 30.0], [12.0, 18.0, 33.0]
    assert paired_ratio(a, b).estimate == pytest.approx(1 / paired_ratio(b, a).estimate)
    same = paired_ratio(a, a)
    assert same.estimate == same.low == same.high == 1.0
    assert paired_ratio([2.0, 0.5], [1.0, 1.0]).estimate == pytest.approx(1.0)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="pairs must match"):
        paired_ratio([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="positive"):
        paired_ratio([0.0], [1.0])
    with pytest.raises(ValueError, match="finite"):
        bootstrap_mean([1.0, math.nan])
    with pytest.raises(ValueError, match="non-empty"):
        bootstrap_mean([])


def test_win_tie_loss_counts_each_instance_once_with_a_relative_tie():
    assert win_tie_loss([1.0, 2.0, 3.0, 4.0], [1.5, 2.0 + 1e-9, 2.5, 4.0]) == (1, 2, 1)


def test_the_primal_integral_of_a_constant_gap_is_that_gap_and_earlier_improvements_score_lower():
    assert primal_integral([(0.0, 120.0)], 100.0, 10.0) == pytest.approx(0.2)
    assert primal_integral([(0.0, 100.0)], 100.0, 10.0) == pytest.approx(0.0)
    early = primal_integral([(0.0, 150.0), (0.1, 110.0)], 100.0, 10.0)
    late = primal_integral([(0.0, 150.0), (5.0, 110.0)], 100.0, 10.0)
    assert 0.1 < early < late < 0.5
    # half of the log-time span (1 ms .. 10 s: the middle is 0.1 s) at gap 1.5, the other half at 1.1
    assert early == pytest.approx((0.5 + 0.1) / 2)


def test_the_primal_integral_refuses_what_it_cannot_score():
    with pytest.raises(ValueError, match="no plan"):
        primal_integral([], 1.0, 1.0)
    with pytest.raises(ValueError, match="lower bound"):
        primal_integral([(0.0, 1.0)], 0.0, 1.0)
    with pytest.raises(ValueError, match="in order"):
        primal_integral([(1.0, 2.0), (0.5, 1.5)], 1.0, 2.0)
