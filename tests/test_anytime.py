"""Bounds and the anytime methods focal / subteam: exactness, proofs that hold, time limits kept."""

import math
import time

import numpy as np
import pytest
from bruteforce import brute_force_optimum
from conftest import make
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from test_solvers import tiny_instances

from gnncoord.dynamics import replay
from gnncoord.families import generate_family
from gnncoord.generator import generate
from gnncoord.methods import BudgetExceeded, solve
from gnncoord.solvers import ANYTIME, astar
from gnncoord.solvers.anytime import Incumbent
from gnncoord.solvers.bounds import baseline_lower_bound, detour_bound

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def check_answer(inst, result, best):
    """The plan replays to the cost, the cost is no better than the optimum, the bound is a proof."""
    rep = replay(inst, result.plan)
    assert rep.reached and rep.cost == pytest.approx(result.cost, abs=1e-9)
    assert result.cost >= best - 1e-9
    assert result.lower_bound <= best + 1e-9
    assert result.proved_gap == pytest.approx(result.cost / result.lower_bound) if result.lower_bound > 0 else True
    if result.optimal:
        assert result.cost == pytest.approx(best, abs=1e-9)


@SETTINGS
@given(tiny_instances())
def test_baseline_bound_never_exceeds_the_optimum(inst):
    assert baseline_lower_bound(inst) <= brute_force_optimum(inst) + 1e-9


@SETTINGS
@given(tiny_instances())
def test_the_detour_bound_never_exceeds_the_optimum_and_never_falls_below_the_baseline(inst):
    bound = detour_bound(inst)
    assert baseline_lower_bound(inst) - 1e-9 <= bound <= brute_force_optimum(inst) + 1e-9


def test_the_detour_bound_proves_naive_optimal_when_the_only_helper_lives_far_away(monkeypatch):
    # agent 0 must cross the risky edge (0, 1) (10, or 1 supported from node 5); agent 1's detour to 5 costs 40
    inst = make(6, [(0, 1, 10.0), (1, 2, 1.0), (2, 3, 1.0), (3, 4, 1.0), (4, 5, 20.0)], [(0, 1, 1.0, (5,))],
                starts=(0, 3), goals=(2, 4))
    assert baseline_lower_bound(inst) == pytest.approx(3.0)
    assert detour_bound(inst) == pytest.approx(12.0) == brute_force_optimum(inst) == solve(inst, "naive").cost
    for method in ("alns", "focal"):
        result = solve(inst, method, time_limit=1.0)
        assert result.optimal and result.lower_bound == pytest.approx(12.0)
    # astar proves the bound only once its first phase has not settled the instance: with a first phase of one
    # expansion, the bound meets the naive cost and no later phase runs
    monkeypatch.setattr(astar, "INCUMBENT_AFTER_EXPANSIONS", 1)
    result = solve(inst, "astar")
    assert result.optimal and result.cost == pytest.approx(12.0) and result.stats["expanded"] == 1
    assert result.stats["phases"] == ["detour bound meets the naive cost: naive plan proved optimal"]


@pytest.mark.parametrize("family, seed", [("grid", 0), ("roadmap", 1), ("voronoi", 2)])
def test_the_detour_bound_stays_below_every_plan_on_larger_instances(family, seed):
    inst = generate_family(family, 40, 5, seed=seed)
    plan = solve(inst, "subteam", work_limit=50, seed=seed)
    assert baseline_lower_bound(inst) <= detour_bound(inst) <= plan.cost + 1e-9


@SETTINGS
@given(tiny_instances())
def test_focal_without_weight_is_exact_and_its_bound_holds(inst):
    best = brute_force_optimum(inst)
    result = solve(inst, "focal", time_limit=30)
    check_answer(inst, result, best)
    assert result.optimal  # the schedule ends with plain A*, which finishes on tiny instances


@SETTINGS
@given(tiny_instances(), st.sampled_from([1.0, 1.2, 2.0, 5.0]))
# found by hypothesis: the weighted search finds nothing below the naive plan, which is then the answer
@example(make(2, [(0, 1, 2.0)], [(0, 1, 0.0, (1,))], starts=(0, 0), goals=(0, 1)), 1.2)
def test_focal_with_a_weight_keeps_its_promise(inst, weight):
    best = brute_force_optimum(inst)
    result = solve(inst, "focal", time_limit=30, weight=weight)
    check_answer(inst, result, best)
    assert result.cost <= weight * best + 1e-9
    assert result.lower_bound >= result.cost / weight - 1e-9


@SETTINGS
@given(tiny_instances())
def test_subteam_is_valid_never_worse_than_naive_and_bounded(inst):
    best = brute_force_optimum(inst)
    result = solve(inst, "subteam", time_limit=5)
    check_answer(inst, result, best)
    assert result.cost <= solve(inst, "naive").cost + 1e-9


def test_subteam_finds_the_supported_pair():
    # 0 - 1 = 2 - 3: crossing 1-2 costs 10 alone, 0.5 with the other agent supporting from 1.
    inst = make(4, [(0, 1, 1.0), (1, 2, 10.0), (2, 3, 1.0)], [(1, 2, 0.5, (1,))], starts=(0, 1), goals=(3, 2))
    result = solve(inst, "subteam", time_limit=5)
    assert result.cost == pytest.approx(solve(inst, "astar").cost)
    assert result.cost < solve(inst, "naive").cost


def test_astar_budget_error_carries_a_bound_below_the_optimum():
    stopped = 0
    for seed in range(8):
        inst = generate_family("roadmap", 20, 5, seed=seed)
        optimum = solve(inst, "astar").cost
        try:
            solve(inst, "astar", node_budget=500)
        except BudgetExceeded as exc:
            stopped += 1
            assert exc.lower_bound is not None
            assert max(baseline_lower_bound(inst), detour_bound(inst)) - 1e-9 <= exc.lower_bound <= optimum + 1e-9
    assert stopped >= 3


@pytest.mark.parametrize("method", ["naive", "astar", "jsg", "focal", "subteam"])
def test_every_result_carries_a_bound_and_a_gap(path4, method):
    record = solve(path4, method, time_limit=5).to_dict()
    assert {"lower_bound", "proved_gap", "time_to_best_s"} <= record.keys()
    assert record["lower_bound"] <= record["cost"] + 1e-9 and record["proved_gap"] >= 1.0


@pytest.mark.usefixtures("collector_off_the_old_heap")
@pytest.mark.parametrize("method", ["focal", "subteam"])
def test_anytime_methods_keep_their_time_limit_and_improve_on_naive(method):
    inst = generate_family("roadmap", 100, 16, seed=3)
    naive = solve(inst, "naive")
    started = time.perf_counter()
    result = solve(inst, method, time_limit=2.0)
    elapsed = time.perf_counter() - started
    # SPEC section 7: within the limit + 5% + 50 ms of the method's own start, its imports excluded
    # (the first call in a test process pays networkx's, 0.3 s alone and more on a loaded machine)
    own = elapsed - result.stats.get("import_s", 0.0)
    assert own <= 2.0 * 1.05 + 0.05, f"{method} took {own:.2f} s for a 2 s limit"
    assert result.time_to_best_s <= elapsed
    assert result.cost < naive.cost and result.lower_bound <= result.cost
    trace = result.stats["trace"]
    assert [c for _, c in trace] == sorted((c for _, c in trace), reverse=True)  # each entry improves
    assert trace[-1][1] == pytest.approx(result.cost)


def test_focal_weighted_run_proves_its_factor():
    inst = generate_family("grid", 50, 6, seed=0)
    result = solve(inst, "focal", time_limit=20, weight=1.5)
    assert result.lower_bound >= result.cost / 1.5 - 1e-9
    assert result.proved_gap <= 1.5 + 1e-9


def test_incumbent_rejects_plans_that_do_not_arrive(path4):
    incumbent = Incumbent(path4, "test", 1.0)
    with pytest.raises(AssertionError):
        incumbent.offer([[1, 1]])
    with pytest.raises(BudgetExceeded):
        incumbent.result()
    assert incumbent.offer([[1, 1], [2, 2], [3, 3]]) and not incumbent.offer([[1, 1], [2, 2], [3, 3]])
    assert incumbent.cost == pytest.approx(replay(path4, [[1, 1], [2, 2], [3, 3]]).cost)


def test_anytime_registry_names_the_new_methods():
    assert set(ANYTIME) == {"focal", "subteam", "alns", "mip"}


def test_bad_weight_is_rejected(path4):
    for bad in (0.5, math.inf, -1.0):
        with pytest.raises(ValueError, match="weight"):
            solve(path4, "focal", weight=bad)


def test_same_seed_same_subteam_answer_when_the_clock_does_not_decide():
    inst = generate(num_nodes=12, num_agents=4, density="moderate", seed=5, common_endpoints=False)
    costs = {solve(inst, "subteam", time_limit=3, seed=1).cost for _ in range(2)}
    assert len(costs) == 1
    assert np.isfinite(list(costs)[0])
