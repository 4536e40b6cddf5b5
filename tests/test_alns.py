"""The adaptive LNS and its concurrent repair: best responses that are exact against fixed plans, plans that replay."""

import functools
import itertools
import math

import numpy as np
import pytest
from bruteforce import brute_force_optimum, next_positions, step_cost
from conftest import make
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_anytime import check_answer
from test_solvers import tiny_instances

from gnncoord.dynamics import plan_positions, replay
from gnncoord.families import generate_family
from gnncoord.methods import SolverInputError, solve
from gnncoord.solvers.alns import DESTROYS, REPAIRS, AdaptiveWeights
from gnncoord.solvers.naive import agent_paths
from gnncoord.solvers.tables import CostTables
from gnncoord.solvers.timeline import Geometry, Timeline, best_response

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def timeline_of(inst, plan) -> Timeline:
    paths = agent_paths(inst)
    return Timeline.from_plan(Geometry.of(inst, CostTables(inst), paths.dist, paths.row), plan)


def random_plan(inst, rng, steps: int) -> list[list[int]]:
    """Random moves, stays and supports for ``steps`` steps, then every agent walks home."""
    n = inst.num_nodes
    positions = list(inst.starts)
    plan = []
    for _ in range(steps):
        joint = [int(rng.choice([*inst.neighbors[v].tolist(), v, n, n])) for v in positions]
        plan.append(joint)
        positions = list(next_positions(inst, positions, joint))
    tables = CostTables(inst)
    homes = [tables.path_home(k, v) for k, v in enumerate(positions)]
    for t in range(1, max(len(h) for h in homes)):
        plan.append([h[min(t, len(h) - 1)] for h in homes])
    return plan


def others_alone_cost(timeline: Timeline, k: int) -> float:
    """The team's cost with agent ``k`` standing on its start throughout (it costs and supports nothing)."""
    alone = timeline.copy()
    if alone.active[k]:
        alone.remove(k)
    alone.insert(k, np.array([timeline.inst.starts[k]]), np.zeros(0, dtype=bool))
    return float(alone.costs().sum())


def brute_force_response(inst, plan, k: int) -> float:
    """The cheapest team cost over every action sequence of agent ``k`` against the others' fixed ``plan``, by
    the independent one-step rule of tests/bruteforce.py, ``k`` walking home at nominal cost afterwards.

    With the others fixed, what follows step ``t`` depends only on where ``k`` stands, so the sequences
    are enumerated by (step, node) with memoisation."""
    n = inst.num_nodes
    tables = CostTables(inst)
    others = replay(inst, plan).positions

    @functools.cache
    def best(t: int, v: int) -> float:
        if t == len(plan):
            return float(tables.naive[k][v])
        positions = list(others[t])
        positions[k] = v
        options = []
        for a in [*inst.neighbors[v].tolist(), v, n]:
            joint = list(plan[t])
            joint[k] = a
            options.append(step_cost(inst, positions, joint) + best(t + 1, next_positions(inst, positions, joint)[k]))
        return min(options)

    return best(0, inst.starts[k])


@SETTINGS
@given(tiny_instances(agents=st.integers(2, 3)), st.integers(0, 2**31), st.integers(1, 6))
def test_a_best_response_is_the_cheapest_plan_against_the_others(inst, seed, steps):
    plan = random_plan(inst, np.random.default_rng(seed), steps)
    timeline = timeline_of(inst, plan)
    timeline.remove(0)
    answer = best_response(timeline, 0, slack=math.inf)
    timeline.insert(0, answer.positions, answer.supporting)
    cost = float(timeline.costs().sum())
    assert cost == pytest.approx(brute_force_response(inst, plan, 0), abs=1e-9)
    assert cost == pytest.approx(others_alone_cost(timeline, 0) + answer.value, abs=1e-9)
    assert replay(inst, timeline.plan()).cost == pytest.approx(cost, abs=1e-9)


@SETTINGS
@given(tiny_instances(agents=st.integers(2, 4)), st.integers(0, 2**31), st.integers(1, 6))
def test_the_tables_team_cost_is_the_replayed_cost_through_every_change(inst, seed, steps):
    # random plans support at steps where nobody moves, so compact() drops supports that cost c'
    rng = np.random.default_rng(seed)
    timeline = timeline_of(inst, random_plan(inst, rng, steps))
    assert timeline.team_cost() == pytest.approx(float(timeline.costs().sum()), abs=1e-9)
    for k in rng.permutation(inst.num_agents):
        timeline.remove(int(k))
        other = np.asarray(random_plan(inst, rng, int(rng.integers(0, 8))), dtype=np.int64).reshape(-1, inst.num_agents)
        timeline.insert(int(k), plan_positions(inst, other)[:, k], other[:, k] == inst.num_nodes)
        assert timeline.team_cost() == pytest.approx(float(timeline.costs().sum()), abs=1e-9)
    timeline.compact()
    cost = replay(inst, timeline.plan()).cost
    assert timeline.team_cost() == pytest.approx(cost, abs=1e-9)
    assert timeline.copy().team_cost() == pytest.approx(cost, abs=1e-9)


@pytest.mark.parametrize("family, seed, options", [("roadmap", 0, {}), ("grid", 1, {}), ("voronoi", 2, {}),
                                                   ("random", 3, {"support_cost": 0.2})])
def test_a_best_response_is_never_dearer_than_the_plan_the_agent_had(family, seed, options):
    inst = generate_family(family, 40, 6, seed=seed, **options)
    plan = solve(inst, "subteam", work_limit=30, seed=seed).plan
    timeline = timeline_of(inst, plan)
    before = float(timeline.costs().sum())
    for k in range(inst.num_agents):
        timeline.remove(k)
        alone = others_alone_cost(timeline, k)
        answer = best_response(timeline, k, slack=4.0)
        timeline.insert(k, answer.positions, answer.supporting)
        after = float(timeline.costs().sum())
        assert after <= alone + answer.value + 1e-9  # the walk home may still be supported: never dearer
        assert after <= before + 1e-9
        before = after
    timeline.compact()
    assert replay(inst, timeline.plan()).cost == pytest.approx(before, abs=1e-9)


def test_the_response_waits_for_a_teammate_who_supports_later():
    # agent 0 walks 0-1-2-3 and must cross the risky edge (1, 2); agent 1 walks 4-5-6 and supports at 5
    # (a support node of (1, 2)) only in step 3: agent 0 waits at 1 and crosses then.
    inst = make(7, [(0, 1, 1.0), (1, 2, 10.0), (2, 3, 1.0), (4, 5, 1.0), (5, 6, 1.0)], [(1, 2, 1.0, (5,))],
                starts=(0, 4), goals=(3, 6))
    n = inst.num_nodes
    plan = [[1, 5], [1, 5], [1, 5], [1, n], [2, 6], [3, 6]]
    timeline = timeline_of(inst, plan)
    timeline.remove(0)
    answer = best_response(timeline, 0, slack=math.inf)
    crossing = [t for t in range(len(answer.supporting)) if answer.positions[t] == 1 and answer.positions[t + 1] == 2]
    assert crossing == [3]
    assert answer.value == pytest.approx(1 + 1 + 1)
    # and the other way: agent 1 supports the crossing agent 0 makes at step 1, at no cost (c' = 0)
    plan = [[1, 5], [2, 5], [3, 6]]
    timeline = timeline_of(inst, plan)
    timeline.remove(1)
    answer = best_response(timeline, 1, slack=math.inf)
    assert answer.positions[1] == 5 and answer.supporting[1]
    assert answer.value == pytest.approx(2 - 9)  # its own two moves, less the nine it saves agent 0


@SETTINGS
@given(tiny_instances(agents=st.integers(1, 3)))
def test_alns_is_valid_never_worse_than_naive_and_its_bound_holds(inst):
    best = brute_force_optimum(inst)
    result = solve(inst, "alns", work_limit=30, seed=0)
    check_answer(inst, result, best)
    assert result.cost <= solve(inst, "naive").cost + 1e-9


def test_alns_reports_its_bandit_and_improves_on_subteam_at_the_same_work():
    inst = generate_family("roadmap", 80, 12, seed=5)
    result = solve(inst, "alns", work_limit=400, seed=0)
    subteam = solve(inst, "subteam", work_limit=400, seed=0)
    assert result.cost <= subteam.cost + 1e-9
    bandit = result.stats["bandit"]
    assert set(bandit["destroy"]) == set(DESTROYS) and set(bandit["repair"]) == set(REPAIRS)
    assert sum(arm["tries"] for arm in bandit["destroy"].values()) == result.stats["alns_steps"]
    assert sum(arm["kept"] for arm in bandit["size"].values()) == result.stats["alns_kept"] > 0
    assert "roulette" in bandit["rule"]
    assert result.stats["work_used"] <= 400


def test_the_bandit_draws_rewarded_arms_more_often_but_never_starves_one():
    wheel = AdaptiveWeights(["a", "b", "c"])
    rng = np.random.default_rng(0)
    assert {wheel.choose(rng) for _ in range(60)} == {"a", "b", "c"}  # all weights 0: uniform
    for _ in range(20):
        wheel.update("b", 1.0, 1.0)
    draws = [wheel.choose(rng) for _ in range(2000)]
    assert draws.count("b") > 0.8 * len(draws)
    assert draws.count("a") > 0 and draws.count("c") > 0


def test_the_bandit_shares_out_effort_so_a_dear_arm_that_does_not_pay_explores_at_the_price_of_a_cheap_one():
    wheel = AdaptiveWeights(["good", "cheap", "dear"])
    for _ in range(20):
        wheel.update("good", 1.0, 1.0, effort=1.0)
        wheel.update("cheap", 0.0, 0.0, effort=1.0)
        wheel.update("dear", 0.0, 0.0, effort=10.0)
    rng = np.random.default_rng(0)
    draws = [wheel.choose(rng) for _ in range(20000)]
    cheap, dear = draws.count("cheap"), draws.count("dear")
    assert 0 < dear and 7 < cheap / dear < 14  # the same share of effort: a tenth of the draws
    assert wheel.stats()["dear"]["effort"] == pytest.approx(200.0)


def test_the_earlier_draw_rule_ignores_effort_and_a_bad_rule_is_an_input_error():
    wheel = AdaptiveWeights(["cheap", "dear"], rule="draws")
    for _ in range(20):
        wheel.update("cheap", 0.0, 0.0, effort=1.0)
        wheel.update("dear", 0.0, 0.0, effort=10.0)
    rng = np.random.default_rng(0)
    draws = [wheel.choose(rng) for _ in range(4000)]
    assert 0.45 < draws.count("dear") / len(draws) < 0.55
    with pytest.raises(ValueError, match="rule"):
        AdaptiveWeights(["a"], rule="time")
    inst = generate_family("grid", 36, 5, seed=3)
    with pytest.raises(SolverInputError, match="bandit"):
        solve(inst, "alns", work_limit=20, bandit="time")
    assert "odds by weight alone" in solve(inst, "alns", work_limit=60, bandit="draws").stats["bandit"]["rule"]


def test_a_timeline_round_trips_a_plan_and_compaction_keeps_its_cost():
    inst = generate_family("grid", 36, 5, seed=3)
    plan = solve(inst, "subteam", work_limit=20).plan
    timeline = timeline_of(inst, plan)
    assert timeline.plan() == plan
    cost = replay(inst, plan).cost
    padded = timeline_of(inst, plan[:2] + [list(replay(inst, plan[:2]).positions[-1])] + plan[2:])
    padded.compact()
    assert float(padded.costs().sum()) == pytest.approx(cost) and padded.steps <= len(plan)
    assert replay(inst, padded.plan()).reached


def test_same_seed_same_answer_under_a_work_limit_and_another_seed_runs_another_search():
    inst = generate_family("voronoi", 60, 10, seed=7)
    first, second = (solve(inst, "alns", work_limit=150, seed=3) for _ in range(2))
    assert first.plan == second.plan and first.stats["bandit"] == second.stats["bandit"]
    other = solve(inst, "alns", work_limit=150, seed=4)
    assert other.stats["bandit"] != first.stats["bandit"]


@pytest.mark.parametrize("inst", [make(4, [(0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0)], starts=(0,), goals=(3,))])
def test_a_lone_agent_gets_its_shortest_path_at_once(inst):
    result = solve(inst, "alns", time_limit=1.0)
    assert result.optimal and result.cost == 3.0 and "alns_steps" not in result.stats


@pytest.mark.usefixtures("collector_off_the_old_heap")
def test_the_time_limit_is_kept_and_nothing_is_lost_at_its_end():
    inst = generate_family("roadmap", 300, 40, seed=1)
    result = solve(inst, "alns", time_limit=1.5)
    own = result.time_s - result.stats["import_s"]
    assert own <= 1.5 * 1.05 + 0.05
    assert replay(inst, result.plan).cost == pytest.approx(result.cost)
    assert result.cost <= solve(inst, "naive").cost


def test_every_step_count_is_a_real_loop_step():
    inst = generate_family("grid", 49, 8, seed=2)
    result = solve(inst, "alns", work_limit=120)
    starts = result.stats["start"]["work_used"]
    assert starts + result.stats["alns_steps"] == result.stats["work_used"] <= 120
    assert list(itertools.accumulate(c for _, c in result.stats["trace"]))  # a trace of improvements
    assert all(b < a for (_, a), (_, b) in zip(result.stats["trace"], result.stats["trace"][1:]))


def test_a_plugged_group_planner_is_one_more_bandit_arm_and_a_useless_one_costs_nothing():
    from gnncoord.solvers.alns import AdaptiveLNS
    from gnncoord.solvers.anytime import Incumbent

    inst = generate_family("roadmap", 60, 8, seed=2)
    calls = []

    def planner(agents):
        calls.append(agents)
        return None  # a repair arm that never has a plan: the members still respond to the others

    incumbent = Incumbent(inst, "alns", math.inf, 0.0, work_limit=120)
    paths = incumbent.offer_naive()
    stats = AdaptiveLNS(inst, incumbent, paths, 0, group_planners={"never": planner}).run()
    arms = stats["bandit"]["repair"]
    assert set(arms) == {*REPAIRS, "never"} and arms["never"]["tries"] == len(calls) > 0
    assert all(len(c) > 1 and list(c) == sorted(c) for c in calls)
    assert incumbent.cost <= solve(inst, "naive").cost + 1e-9
    assert replay(inst, incumbent.plan).cost == pytest.approx(incumbent.cost)


def test_a_plugged_destroy_heuristic_is_one_more_bandit_arm_and_may_not_shadow_a_built_in_one():
    from gnncoord.solvers.alns import DESTROYS, AdaptiveLNS
    from gnncoord.solvers.anytime import Incumbent

    inst = generate_family("roadmap", 60, 8, seed=2)
    asked = []

    def first_agents(size):
        asked.append(size)
        return list(range(size))

    incumbent = Incumbent(inst, "alns", math.inf, 0.0, work_limit=120)
    paths = incumbent.offer_naive()
    search = AdaptiveLNS(inst, incumbent, paths, 0, destroy_heuristics={"first": first_agents})
    stats = search.run()
    arms = stats["bandit"]["destroy"]
    # a size of the whole team takes everyone without asking the heuristic
    assert set(arms) == {*DESTROYS, "first"} and arms["first"]["tries"] >= len(asked) > 0
    assert all(size < inst.num_agents for size in asked)
    assert replay(inst, incumbent.plan).cost == pytest.approx(incumbent.cost)
    with pytest.raises(ValueError, match="shadow"):
        AdaptiveLNS(inst, incumbent, paths, 0, destroy_heuristics={"random": first_agents})


@pytest.mark.usefixtures("collector_off_the_old_heap")  # the final offer must fit in the limit's last 8% (CI)
def test_under_a_clock_a_deferred_offer_is_made_when_the_search_ends():
    import time

    from gnncoord.solvers.alns import AdaptiveLNS
    from gnncoord.solvers.anytime import Incumbent

    inst = generate_family("roadmap", 120, 16, seed=4)
    incumbent = Incumbent(inst, "alns", 1.5, time.perf_counter())
    paths = incumbent.offer_naive()
    naive = incumbent.cost
    search = AdaptiveLNS(inst, incumbent, paths, 0, offer_overhead=0.5)
    search.offer_due = math.inf  # every kept plan waits: only the offer at the end can reach the incumbent
    stats = search.run()
    assert stats["alns_kept"] > 0 and stats["alns_offers_deferred"] == stats["alns_kept"]
    assert stats["alns_offers"] == 1 and not search.pending
    assert incumbent.source == "alns" and incumbent.cost < naive
    assert incumbent.cost <= search.cost * (1 + 1e-9)  # the support pass only ever lowers what was kept
    assert replay(inst, incumbent.plan).cost == pytest.approx(incumbent.cost)


def test_every_kept_plan_is_offered_at_once_under_a_work_limit_or_a_share_of_0_and_a_bad_share_is_refused():
    inst = generate_family("roadmap", 80, 12, seed=5)
    eager, lazy = (solve(inst, "alns", work_limit=400, seed=0, offer_overhead=share) for share in (0.0, 0.5))
    assert eager.plan == lazy.plan and eager.stats["bandit"] == lazy.stats["bandit"]
    assert lazy.stats["alns_offers_deferred"] == 0 and lazy.stats["alns_offers"] == lazy.stats["alns_kept"] > 0
    timed = solve(inst, "alns", time_limit=1.0, seed=3, offer_overhead=0.0)
    assert timed.stats["alns_offers_deferred"] == 0 and timed.stats["alns_offers"] == timed.stats["alns_kept"]
    for share in (-0.1, 1.0, math.nan):
        with pytest.raises(SolverInputError, match="offer_overhead"):
            solve(inst, "alns", work_limit=20, offer_overhead=share)
    with pytest.raises(ValueError, match="offer_overhead"):
        from gnncoord.solvers.alns import AdaptiveLNS
        from gnncoord.solvers.anytime import Incumbent

        incumbent = Incumbent(inst, "alns", math.inf, 0.0, work_limit=10)
        AdaptiveLNS(inst, incumbent, incumbent.offer_naive(), 0, offer_overhead=1.0)
