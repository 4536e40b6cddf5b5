"""mip: the time-expanded CP-SAT model is a valid anytime method: plans replay, bounds are proofs."""

import time

import pytest
from bruteforce import brute_force_optimum
from conftest import make
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_solvers import tiny_instances

from gnncoord.dynamics import replay
from gnncoord.generator import generate
from gnncoord.methods import solve
from gnncoord.solvers.bounds import baseline_lower_bound
from gnncoord.solvers.mip import integer_scale, solve_mip

pytest.importorskip("ortools")


def check_valid(inst, result, optimum):
    """The answer is a plan that replays to its cost, with a bound that is a proof."""
    rep = replay(inst, result.plan)
    assert rep.reached and rep.cost == pytest.approx(result.cost, abs=1e-9)
    assert result.cost >= optimum - 1e-9
    assert result.lower_bound <= optimum + 1e-9
    assert result.lower_bound <= result.cost + 1e-9
    if result.optimal:
        assert result.cost == pytest.approx(optimum, abs=1e-6)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tiny_instances(agents=st.integers(2, 3)))  # one agent: naive is optimal (see the last test)
def test_tiny_instances_agree_with_exact_solvers(inst):
    best = brute_force_optimum(inst)
    result = solve_mip(inst, time_limit=20)
    check_valid(inst, result, best)
    if result.optimal:
        assert result.cost == pytest.approx(solve(inst, "astar").cost, abs=1e-6)
        assert result.cost == pytest.approx(solve(inst, "jsg").cost, abs=1e-6)


def test_proves_optimality_on_most_tiny_instances():
    proved, total = 0, 0
    for seed in range(24):
        inst = generate(num_nodes=4 + seed % 3, num_agents=1 + seed % 3, density=["sparse", "moderate", "dense"][seed % 3],
                        risky_ratio=0.6, support=["endpoints", "neighbors", "any"][seed % 3], cost_jitter=0.5,
                        support_cost=[0.0, 0.2][seed % 2], common_endpoints=seed % 4 < 2, seed=seed)
        best = brute_force_optimum(inst)
        result = solve_mip(inst, time_limit=20)
        check_valid(inst, result, best)
        proved += result.optimal
        total += 1
    assert proved >= 0.9 * total


@pytest.mark.parametrize("support_cost", [0.0, 0.2])
def test_support_pays_on_path4(support_cost):
    """0 - 1 = 2 - 3, two agents from 0 to 3: one crosses 1 = 2 supported, which the baseline bound misses."""
    inst = make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.5, (1, 0))], support_cost=support_cost)
    result = solve_mip(inst, time_limit=20)
    best = solve(inst, "astar").cost
    assert best < solve(inst, "naive").cost - 1e-9  # support really pays
    assert baseline_lower_bound(inst) < best - 1e-9  # and the baseline bound cannot prove it
    assert result.optimal and result.cost == pytest.approx(best, abs=1e-9)
    assert result.lower_bound == pytest.approx(best, abs=1e-9)
    assert result.cost == pytest.approx(brute_force_optimum(inst), abs=1e-9)
    assert any(a == inst.num_nodes for step in result.plan for a in step)  # somebody supports
    trace = result.stats["trace"]
    assert trace[0][1] <= solve(inst, "naive").cost + 1e-9 and trace[-1][1] == pytest.approx(best)  # naive first
    for key in ("horizons", "scale", "variables", "constraints", "status", "cpsat_bound", "build_s"):
        assert key in result.stats
    assert result.stats["scale"] == 10 and result.stats["status"] == "OPTIMAL"


def detour_instance():
    """Agent 0 crosses the costly risky edge 1 = 2; agent 1 (goal: its start) supports it from the far end
    of a cheap chain of 8 edges. The optimal plan takes 17 steps; the w-shortest paths take at most 2."""
    chain = [(0, 3, 0.01)] + [(3 + i, 4 + i, 0.01) for i in range(7)]
    return make(11, [(0, 1, 1.0), (1, 2, 100.0), *chain], [(1, 2, 0.0, (10,))], starts=(0, 0), goals=(2, 0))


def test_optimal_plan_longer_than_the_first_horizon():
    inst = detour_instance()
    best = solve(inst, "astar").cost
    assert best == pytest.approx(1.16)
    # work limits (CP-SAT's deterministic time), not wall time: the proof at horizon 20 takes ~4 units (9 s
    # alone), which a loaded parallel test run did not always give it within 20 s
    first = solve_mip(inst, work_limit=20, deepen=False)
    assert first.stats["horizons"] == [5]  # T_0 = ceil(1.5 * 2) + 2: too short for the optimal plan
    check_valid(inst, first, best)  # the terminal term keeps the one-horizon bound a proof
    assert not first.optimal
    result = solve_mip(inst, work_limit=20)
    check_valid(inst, result, best)
    assert result.optimal and result.cost == pytest.approx(best, abs=1e-9)
    assert len(result.stats["horizons"]) > 1 and max(result.stats["horizons"]) >= 17


def test_scale_detection():
    assert integer_scale([1.0, 2.0, 0.0]) == (1, True)
    assert integer_scale([1.5, 0.25]) == (100, True)
    assert integer_scale([1.2345, 0.3]) == (10_000, True)
    assert integer_scale([1 / 3, 1.0]) == (10**6, False)


def test_non_integral_costs_use_the_floor_scale():
    third = 1 / 3
    inst = make(5, [(0, 1, third), (1, 2, 2 * third), (2, 3, 1 + third), (3, 4, third), (0, 4, 4.0)],
                [(1, 2, third / 7, (0, 1)), (2, 3, third, (1, 4))], support_cost=third / 10, starts=(0, 0, 1),
                goals=(4, 4, 3))
    best = brute_force_optimum(inst)
    result = solve_mip(inst, time_limit=3)  # floored costs rarely prove optimality: it runs to the limit
    assert result.stats["scale"] == 10**6 and result.stats["scale_exact"] is False
    check_valid(inst, result, best)
    assert result.stats["cpsat_bound"] <= best + 1e-9


@pytest.mark.usefixtures("collector_off_the_old_heap")
def test_time_limit_is_honoured_on_a_larger_instance():
    inst = generate(num_nodes=40, num_agents=6, density="dense", seed=1, common_endpoints=False)
    started = time.perf_counter()
    result = solve_mip(inst, time_limit=2)
    wall = time.perf_counter() - started - result.stats["import_s"]  # SPEC section 7 leaves imports out
    assert wall <= 2 * 1.05 + 0.05
    rep = replay(inst, result.plan)
    assert rep.reached and rep.cost == pytest.approx(result.cost)
    assert result.cost <= solve(inst, "naive").cost + 1e-9
    assert baseline_lower_bound(inst) - 1e-9 <= result.lower_bound <= result.cost + 1e-9
    assert result.time_s <= 2.2 and result.to_dict()["proved_gap"] >= 1


def test_registered_and_ignores_unknown_options(path4):
    result = solve(path4, "mip", time_limit=10, some_other_option=3)
    assert result.method == "mip" and result.optimal and result.cost == pytest.approx(6.5)


def test_single_agent_is_solved_without_a_model():
    inst = make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.5, (1, 0))], starts=(0,))
    result = solve_mip(inst, time_limit=5)
    assert result.optimal and result.cost == pytest.approx(4.0) and result.stats["solves"] == []
