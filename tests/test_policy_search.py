"""``solve --method gnn --search``: naive completion, the anytime rule, sampling, beam search and sub-team LNS."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gnncoord.dynamics import action_mask, joint_step, replay
from gnncoord.families import generate_family
from gnncoord.instance import load_instances
from gnncoord.methods import solve
from gnncoord.policy import solver as policy_solver
from gnncoord.policy.incumbent import complete_naively
from gnncoord.policy.region import local_instance
from gnncoord.policy.search import interactions, union_find_groups
from gnncoord.solvers.tables import CostTables, nominal_shortest_paths

ROOT = Path(__file__).resolve().parents[1]
SPARSE = load_instances(ROOT / "data" / "n30_a4_sparse_s10304.jsonl")


def hard_small():
    """A small hard-regime instance: per-agent goals, paid support."""
    return generate_family("random", 20, 6, seed=4, support_cost=0.2)


def random_prefix(inst, steps, seed):
    """A valid plan prefix of random actions (moves, stays and supports)."""
    rng = np.random.default_rng(seed)
    positions, plan = np.array(inst.starts), []
    for _ in range(steps):
        mask = action_mask(inst, positions)
        act = np.array([rng.choice(np.flatnonzero(row)) for row in mask])
        plan.append(act.tolist())
        positions = joint_step(inst, positions, act).next_positions
    return plan


@pytest.mark.parametrize("inst", [SPARSE[6], hard_small()], ids=["sparse", "hard"])
@pytest.mark.parametrize("steps", [0, 1, 5])
def test_complete_naively_costs_the_prefix_plus_nominal_distances(inst, steps):
    prefix = random_prefix(inst, steps, seed=steps)
    full = complete_naively(inst, prefix)
    assert full[: len(prefix)] == prefix
    before, after = replay(inst, prefix), replay(inst, full)
    dist = nominal_shortest_paths(inst)[0]
    home = sum(dist[v, g] for v, g in zip(before.positions[-1], inst.goals))
    assert after.reached and after.cost == pytest.approx(before.cost + home)
    assert CostTables(inst).naive_to_go(before.positions[-1]) == pytest.approx(home)
    if steps == 0:
        assert after.cost == pytest.approx(solve(inst, "naive").cost)


def test_a_greedy_decode_that_stops_short_is_completed_naively(monkeypatch):
    real = policy_solver.run_policy
    monkeypatch.setattr(policy_solver, "run_policy", lambda *a, **k: real(*a, **{**k, "max_steps": 2}))
    inst = SPARSE[8]
    result = solve(inst, "gnn")
    naive = solve(inst, "naive").cost
    assert result.reached and replay(inst, result.plan).cost == pytest.approx(result.cost)
    assert result.stats["greedy_reached"] is False and result.stats["greedy_cost"] is None
    assert result.stats["source"] in ("naive", "greedy+naive-completion")
    assert result.cost <= min(naive, result.stats["greedy_completed_cost"]) + 1e-9


def test_greedy_search_is_stopped_by_the_clock_and_still_returns_a_plan():
    inst = generate_family("grid", 60, 8, seed=1)
    result = solve(inst, "gnn", search="greedy", time_limit=0.05)
    assert result.reached and replay(inst, result.plan).cost == pytest.approx(result.cost)
    assert result.cost <= min(solve(inst, "naive").cost, result.stats["greedy_completed_cost"]) + 1e-9
    assert result.time_s < 0.5 and "samples" not in result.stats


def test_a_decode_stops_as_long_before_the_deadline_as_offering_the_naive_plan_took():
    import time

    from gnncoord.policy.incumbent import PolicyIncumbent
    policy = policy_solver.load_policy()
    inst = generate_family("grid", 60, 8, seed=1)
    best = PolicyIncumbent(inst, 60.0, time.perf_counter())
    best.offer_naive()
    assert best.offer_seconds > 0
    assert best.decode(policy, [inst], greedy=True, deadline=best.deadline) is not None
    best.offer_seconds = best.deadline - time.perf_counter()  # the offer would take all the time left
    assert best.decode(policy, [inst], greedy=True, deadline=best.deadline) is None
    # an empty prefix completes to the naive plan: nothing to replay, the naive plan stays
    assert best.offer_prefix([], CostTables(inst), "greedy", cut_walks=True) is False and best.source == "naive"


def test_the_decode_reserve_counts_the_naive_offer_not_the_paths_and_bound_built_before_it(monkeypatch):
    # timing the whole of offer_naive once reserved 0.48 s at 1,000 x 2,000 and left a 1 s limit no decode
    import time

    from gnncoord.policy.incumbent import PREFIX_OFFERS, PolicyIncumbent
    from gnncoord.solvers import anytime

    real = anytime.agent_paths
    monkeypatch.setattr(anytime, "agent_paths", lambda *a, **k: (time.sleep(0.3), real(*a, **k))[1])
    inst = generate_family("grid", 60, 8, seed=1)
    best = PolicyIncumbent(inst, 60.0, time.perf_counter())
    began = time.perf_counter()
    best.offer_naive()
    assert time.perf_counter() - began >= 0.3 and 0 < best.offer_seconds < 0.3 / PREFIX_OFFERS


CASES = [SPARSE[6], SPARSE[17], hard_small()]


# sampling is the unchanged baseline: one instance is enough
@pytest.mark.parametrize(("search", "index"), [("sample", 0), *((s, i) for s in ("beam", "lns") for i in range(3)),
                                               ("alns", 1), ("alns", 2)])
def test_every_search_returns_a_replayed_plan_no_worse_than_naive_or_greedy(search, index):
    inst = CASES[index]
    result = solve(inst, "gnn", search=search, time_limit=2.0 if search != "sample" else 1.0, seed=0)
    rep = replay(inst, result.plan)
    assert rep.reached and rep.cost == pytest.approx(result.cost)
    assert result.method == "gnn" and result.optimal is False and result.lower_bound <= result.cost + 1e-9
    assert result.cost <= solve(inst, "naive").cost + 1e-9
    assert result.cost <= result.stats["greedy_completed_cost"] + 1e-9
    assert result.stats["search"] == search and result.stats["source"]
    assert result.time_s < 3.0
    if search != "sample":  # no worse than the greedy decode run alone, completed naively
        greedy = solve(inst, "gnn")
        assert result.cost <= greedy.stats["greedy_completed_cost"] + 1e-9


@pytest.mark.parametrize("arms", ["repair", "destroy", "both"])
def test_the_policy_is_a_repair_or_destroy_arm_of_the_adaptive_lns_and_a_work_limit_repeats_the_run(arms):
    inst = generate_family("roadmap", 60, 10, seed=3)
    runs = [solve(inst, "gnn", search="alns", decisions="points", work_limit=180, seed=2, alns_arms=arms)
            for _ in range(2)]
    first = runs[0]
    assert first.plan == runs[1].plan and first.stats["bandit"] == runs[1].stats["bandit"]
    rep = replay(inst, first.plan)
    assert rep.reached and rep.cost == pytest.approx(first.cost) and first.cost <= solve(inst, "naive").cost + 1e-9
    assert first.stats["alns_policy_arms"] == arms and first.stats["work_used"] <= 180
    assert first.stats["alns_start_source"]  # which plan the search started from
    bandit = first.stats["bandit"]
    assert ("policy" in bandit["repair"]) == (arms != "destroy")
    assert ("policy" in bandit["destroy"]) == (arms != "repair")
    if arms != "destroy":
        arm = bandit["repair"]["policy"]
        assert arm["tries"] == first.stats["alns_policy_decodes"] > 0
        assert first.stats["alns_policy_plans"] <= arm["tries"]
    if arms != "repair":
        assert bandit["destroy"]["policy"]["tries"] == first.stats["alns_policy_destroys"] > 0
        assert first.stats["alns_policy_destroys_unscored"] == 0  # every planned action is one of its options


def test_the_policy_in_alns_starts_its_search_where_alns_does_when_the_start_did_not_beat_naive(monkeypatch):
    """Without the policy's arm the search is ``alns`` itself: from the start's plan even where that plan is
    no cheaper than naive (it used to start from the naive plan then, 4% dearer at 1 s with 128 agents)."""
    import gnncoord.policy.search as policy_search
    import gnncoord.solvers.alns as alns

    inst = generate_family("roadmap", 60, 10, seed=3)
    naive = solve(inst, "naive").plan
    delayed = [[inst.num_nodes] + naive[0][1:]] + [[naive[t - 1][0]] + naive[t][1:] for t in range(1, len(naive))]
    delayed += [[naive[-1][0]] + naive[-1][1:]]  # agent 0 supports first, then walks its path a step late
    assert replay(inst, delayed).reached

    def start_that_offers_nothing(inst, incumbent, paths, seed):
        return {"cost": incumbent.cost, "work_used": 0, "group_solves": 0, "lns_kept": 0}, delayed

    monkeypatch.setattr(alns, "start_with_subteam", start_that_offers_nothing)
    monkeypatch.setattr(policy_search, "start_with_subteam", start_that_offers_nothing)
    first_plans = []
    adaptive_init = alns.AdaptiveLNS.__init__

    def recording_init(self, *args, **kwargs):
        adaptive_init(self, *args, **kwargs)
        first_plans.append(self.timeline.plan())

    monkeypatch.setattr(alns.AdaptiveLNS, "__init__", recording_init)
    solve(inst, "alns", work_limit=40, seed=0)
    result = solve(inst, "gnn", search="alns", decisions="points", work_limit=40, seed=0)
    assert result.stats["alns_start_source"] == "naive"
    assert len(first_plans) == 2 and first_plans[0] == first_plans[1] == delayed


def test_beam_search_is_deterministic_with_a_seed():
    inst = SPARSE[8]
    runs = [solve(inst, "gnn", search="beam", time_limit=20.0, seed=5, beam_max_width=4) for _ in range(2)]
    assert all(r.time_s < 10 for r in runs)  # the search ended by itself, not by the clock
    assert runs[0].plan == runs[1].plan and runs[0].cost == runs[1].cost
    assert runs[0].stats["beam_rounds"] == runs[1].stats["beam_rounds"]


def test_lns_groups_come_from_supported_crossings(path4):
    # agent 1 supports from node 1 while agent 0 crosses the risky edge 1-2
    plan = [[1, 1], [2, 4], [3, 2], [3, 3]]
    assert interactions(path4, plan) == [(0, 1)]
    assert union_find_groups(4, [(0, 1), (2, 3), (1, 2)]) == [(0, 1, 2, 3)]
    assert union_find_groups(5, [(0, 3)]) == [(0, 3)]


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "gnncoord", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT)


def test_cli_search_flag(tmp_path):
    path = tmp_path / "one.json"
    path.write_text(json.dumps(hard_small().to_dict()))
    bad = run_cli("solve", path, "--method", "gnn", "--search", "bogus")
    assert bad.returncode == 2 and bad.stderr.startswith("error: ") and "--search" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and "Traceback" not in bad.stderr
    other = run_cli("solve", path, "--method", "naive", "--search", "lns")
    assert other.returncode == 2 and other.stderr.startswith("error: --search")
    good = run_cli("solve", path, "--method", "gnn", "--search", "lns", "--time-limit", "1", "--json")
    assert good.returncode == 0, good.stderr
    record = json.loads(good.stdout)
    assert record["stats"]["search"] == "lns" and record["reached"]
    assert replay(hard_small(), record["plan"]).cost == pytest.approx(record["cost"])


def test_evaluate_scores_the_search_and_it_is_never_worse_than_naive_or_greedy():
    from gnncoord.evaluation import evaluate_policy
    from gnncoord.policy.solver import load_policy

    instances = load_instances(ROOT / "data" / "shifted" / "shifted_any_support_n5-30_a1-4_x40_s30010.jsonl")[:4]
    policy = load_policy()
    greedy, _ = evaluate_policy(policy, instances)
    searched, rows = evaluate_policy(policy, instances, decode="lns", time_limit=0.3)
    assert searched["time_limit_s"] == 0.3 and greedy["time_limit_s"] is None
    assert searched["worse_than_naive_rate"] == 0.0 and searched["success_rate"] == 1.0
    assert searched["mean_optimality"] >= greedy["mean_optimality"] - 1e-9
    assert all(r["optimality"] <= 1.0 + 1e-9 for r in rows)


def test_the_lns_ablation_never_asks_the_policy():
    inst = hard_small()
    result = policy_solver.solve_gnn(inst, time_limit=0.5, search="lns-without-policy", seed=0)
    assert result.stats["lns_policy"] == 0 and result.stats["lns_interactions"] == 0
    assert result.stats["source"] in ("naive", "lns")
    assert replay(inst, result.plan).cost == pytest.approx(result.cost)
    assert result.cost <= solve(inst, "naive").cost + 1e-9


@pytest.mark.parametrize("view", ["local", "whole"])
def test_the_policy_arm_decodes_on_the_sub_teams_region_or_the_whole_graph(view):
    inst = generate_family("roadmap", 150, 12, seed=4)
    result = solve(inst, "gnn", search="alns", decisions="points", work_limit=200, seed=1, repair_view=view)
    rep = replay(inst, result.plan)
    assert rep.reached and rep.cost == pytest.approx(result.cost)
    assert result.stats["alns_policy_view"] == view and result.stats["alns_policy_decodes"] > 0
    if view == "local":  # some region is smaller than the 150-node graph
        assert 0 < result.stats["alns_policy_local_decodes"] <= result.stats["alns_policy_decodes"]
        assert result.stats["alns_policy_local_nodes_median"] < inst.num_nodes
    else:
        assert result.stats["alns_policy_local_decodes"] == 0


@pytest.mark.parametrize("family,seed", [("roadmap", 0), ("grid", 1), ("voronoi", 2), ("random", 3)])
def test_a_local_instance_keeps_every_shortest_route_and_its_plans_cost_no_more_on_the_full_graph(family, seed):
    inst = generate_family(family, 300, 6, seed=seed)
    region = local_instance(inst)
    assert region is not None and region.instance.num_nodes < inst.num_nodes
    local = region.instance
    assert solve(local, "naive").cost == pytest.approx(solve(inst, "naive").cost)  # every route is inside
    rng = np.random.default_rng(seed)
    for trial in range(5):  # naive, then random walks that end with the naive completion
        prefix = [] if trial == 0 else random_prefix(local, 6, seed=trial)
        plan = complete_naively(local, prefix)
        inside, outside = replay(local, plan), replay(inst, region.global_plan(plan, inst.num_nodes))
        assert inside.reached and outside.reached
        assert outside.cost <= inside.cost + 1e-9
        support = [[local.num_nodes if rng.random() < 0.3 else a for a in step] for step in plan]
        assert region.global_plan(support, inst.num_nodes)[0].count(inst.num_nodes) == support[0].count(local.num_nodes)


def test_unknown_policy_arms_rules_and_offer_shares_are_a_solver_input_error():
    from gnncoord.solvers.base import SolverInputError

    with pytest.raises(SolverInputError, match="alns_arms"):
        solve(generate_family("roadmap", 30, 4, seed=0), "gnn", search="alns", work_limit=20, alns_arms="all")
    with pytest.raises(SolverInputError, match="alns_bandit"):
        solve(generate_family("roadmap", 30, 4, seed=0), "gnn", search="alns", work_limit=20, alns_bandit="time")
    with pytest.raises(SolverInputError, match="alns_offer_overhead"):
        solve(generate_family("roadmap", 30, 4, seed=0), "gnn", search="alns", work_limit=20, alns_offer_overhead=1)


def test_the_policy_in_alns_passes_the_draw_rule_on():
    inst = generate_family("roadmap", 40, 6, seed=1)
    result = solve(inst, "gnn", search="alns", decisions="points", work_limit=80, seed=0, alns_bandit="draws")
    assert "odds by weight alone" in result.stats["bandit"]["rule"]


def test_the_policy_in_alns_passes_the_offer_share_on(monkeypatch):
    import gnncoord.policy.search as policy_search

    shares = []
    real = policy_search.AdaptiveLNS

    def recording(*args, **kwargs):
        shares.append(kwargs["offer_overhead"])
        return real(*args, **kwargs)

    monkeypatch.setattr(policy_search, "AdaptiveLNS", recording)
    inst = generate_family("roadmap", 40, 6, seed=1)
    for share in (0.0, 0.3):
        solve(inst, "gnn", search="alns", decisions="points", work_limit=80, seed=0, alns_offer_overhead=share)
    assert shares == [0.0, 0.3]


def test_agent_log_probs_are_the_factors_of_the_teams_log_probability():
    import torch

    from gnncoord.policy.features import build_batch
    from gnncoord.policy.network import agent_log_probs, evaluate_actions
    from gnncoord.policy.solver import load_policy

    policy = load_policy(None, "cpu")
    inst = generate_family("grid", 40, 6, seed=5)
    batch = build_batch([inst], [np.asarray(inst.starts)], node_features=policy.config.node_features)
    with torch.no_grad():
        actions, logprob, _, _ = evaluate_actions(policy, batch, generator=torch.Generator().manual_seed(0))
        per_agent, entropy = agent_log_probs(policy, batch, actions)
        _, again, _, _ = evaluate_actions(policy, batch, actions=actions)
    assert per_agent.shape == (inst.num_agents,) and bool((per_agent <= 0).all()) and bool((entropy >= 0).all())
    assert float(per_agent.sum()) == pytest.approx(float(logprob[0]), abs=1e-4) == pytest.approx(float(again[0]))
    with pytest.raises(ValueError, match="not one of its options"):
        agent_log_probs(policy, batch, torch.full_like(actions, inst.num_nodes + 5))
