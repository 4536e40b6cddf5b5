"""Decentralised execution (SPEC section 9): views, what each agent hears, and the dec-* methods' plans."""

import json
import time

import networkx as nx
import numpy as np
import pytest
from test_cli import assert_one_error_line, call

from gnncoord import Instance
from gnncoord.dynamics import replay
from gnncoord.families import generate_family
from gnncoord.generator import generate
from gnncoord.methods import solve
from gnncoord.policy.decentralised import policy_rule
from gnncoord.policy.decoding import run_policy
from gnncoord.policy.solver import load_numpy_policy
from gnncoord.solvers.base import SolverInputError
from gnncoord.solvers.decentralised import Comms, Heard, heard, run_decentralised
from gnncoord.solvers.views import Compass, hop_distances, local_problem


def corridor() -> Instance:
    """0 - 1 - 2 = 3 - 4 - 5 - 6 - 7 (2-3 risky, supported from 1), agents at 0, 1 and far away at 7."""
    edges = [(i, i + 1) for i in range(7)]
    return Instance.from_dict({
        "num_nodes": 8, "edges": [{"u": u, "v": v, "cost": 4.0 if (u, v) == (2, 3) else 1.0} for u, v in edges],
        "risky_edges": [{"u": 2, "v": 3, "reduced_cost": 1.0, "support_nodes": [1, 6]}],
        "support_cost": 0.0, "starts": [0, 1, 7], "goals": [5, 1, 7]})


def test_hop_balls_match_breadth_first_search():
    inst = generate(num_nodes=40, num_agents=3, density="sparse", seed=4)
    g = inst.to_networkx()
    for radius in (1, 2, 3):
        hops = hop_distances(inst, [5], radius)[0]
        expected = set(nx.single_source_shortest_path_length(g, 5, cutoff=radius))
        assert set(np.flatnonzero(np.isfinite(hops)).tolist()) == expected
    assert np.isfinite(hop_distances(inst, [5], 0)[0]).all()


def test_a_view_holds_its_edges_its_visible_support_and_the_teammates_in_it():
    inst = corridor()
    positions = np.array(inst.starts)
    p = local_problem(inst, positions, 0, 3, hop_distances(inst, [0], 3)[0], message_hops=3)
    assert p.nodes.tolist() == [0, 1, 2, 3]
    assert p.team.tolist() == [0, 1] and p.me == 0  # agent 2 at node 7 is out of view
    assert [(u, v) for u, v, _ in p.instance.edges] == [(0, 1), (1, 2), (2, 3)]
    (risky,) = p.instance.risky_edges
    assert (risky.u, risky.v, risky.support_nodes) == (2, 3, (1,))  # support node 6 is out of view
    # agent 0's goal 5 is beyond the view: its waypoint is where its route leaves it; agent 1 is home
    assert p.instance.goals == (3, 1)
    assert p.to_global(p.instance.num_nodes, inst.num_nodes) == inst.num_nodes  # support
    assert p.to_local(5, inst.num_nodes) is None and p.to_local(2, inst.num_nodes) == 2


def test_a_view_without_support_in_sight_sees_a_plain_edge():
    inst = corridor()
    p = local_problem(inst, np.array([3, 1, 7]), 0, 1, hop_distances(inst, [3], 1)[0], message_hops=1)
    assert p.nodes.tolist() == [2, 3, 4] and p.instance.risky_edges == ()


def test_the_whole_view_is_the_instance_itself():
    inst = generate_family("roadmap", 30, 5, seed=2)
    p = local_problem(inst, np.array(inst.starts), 3, 0, hop_distances(inst, [inst.starts[3]], 0)[0], 0)
    assert (p.instance.num_nodes, p.instance.edges, p.instance.risky_edges, p.instance.starts, p.instance.goals) == \
        (inst.num_nodes, inst.edges, inst.risky_edges, inst.starts, inst.goals)


def test_nothing_outside_the_view_and_message_range_reaches_an_agent():
    """Moving a teammate that is out of sight and out of range, or changing an edge out of sight that no
    shortest route to the goal uses, leaves the agent's local problem as it was."""
    inst = corridor()
    compass = Compass.of(inst)
    base = local_problem(inst, np.array([0, 1, 7]), 0, 2, hop_distances(inst, [0], 2)[0], 2, compass)
    moved = local_problem(inst, np.array([0, 1, 6]), 0, 2, hop_distances(inst, [0], 2)[0], 2, compass)
    assert base.instance == moved.instance and base.positions.tolist() == moved.positions.tolist()
    d = inst.to_dict()
    d["edges"][6]["cost"] = 9.0  # edge 6-7, beyond agent 0's goal
    other = Instance.from_dict(d)
    far = local_problem(other, np.array([0, 1, 7]), 0, 2, hop_distances(other, [0], 2)[0], 2)
    assert far.instance == base.instance


def test_a_teammate_out_of_message_range_is_seen_but_has_told_nothing():
    inst = corridor()
    p = local_problem(inst, np.array([0, 2, 7]), 0, 3, hop_distances(inst, [0], 3)[0], message_hops=1)
    assert p.team.tolist() == [0, 1] and p.informed.tolist() == [True, False]
    assert p.instance.goals[1] == p.instance.starts[1]  # its goal (node 1) is unknown: it stays put
    decided = [{0: 1, 1: 3}, {1: 3, 0: 9}, {2: 7}]
    assert heard(p, decided, inst.num_nodes) == Heard({}, None)


def test_intentions_come_from_informed_lower_rank_teammates_and_advice_from_the_lowest():
    inst = corridor()
    positions = np.array([0, 1, 2])
    hops = hop_distances(inst, [2], 0)[0]
    p = local_problem(inst, positions, 2, 0, hops, 0)
    decided = [{0: 1, 1: 1, 2: 3}, {0: 1, 1: inst.num_nodes, 2: 2}, {2: 3}]
    got = heard(p, decided, inst.num_nodes)
    assert got.intentions == {0: 1, 1: inst.num_nodes}  # its own agent's intention is never "heard"
    assert got.advice == 3  # agent 0 is the lowest-ranked adviser


def test_comms_reject_bad_values():
    for bad in (dict(radius=-1), dict(message_hops=1.5), dict(rounds=0), dict(radius=True)):
        with pytest.raises(SolverInputError):
            Comms(**bad)


@pytest.mark.parametrize("decisions", ["all", "points"])
@pytest.mark.parametrize("seed", range(4))
def test_unlimited_views_give_the_centralised_greedy_decode(seed, decisions):
    """With everything in sight every local problem is the instance, and each agent's own decode of it is the
    centralised greedy decode (without cycle escapes), with every agent deciding or only those at decision
    points (each with its own patience): one message round is enough."""
    inst = generate(num_nodes=15, num_agents=4, density="moderate", seed=seed)
    policy = load_numpy_policy()
    central = run_policy(policy, [inst], break_cycles=False, max_steps=30, decisions=decisions)[0]
    run = run_decentralised(inst, policy_rule(policy, decisions), Comms(0, 0, 1), max_steps=30)
    assert run.plan == central.plan


def test_intentions_heard_in_later_rounds_change_decisions_in_limited_views():
    policy = load_numpy_policy()
    differ = 0
    for seed in range(6):
        inst = generate_family("grid", 49, 8, seed=seed)
        one, three = (run_decentralised(inst, policy_rule(policy, "all"), Comms(2, 2, rounds), max_steps=40).plan
                      for rounds in (1, 3))
        differ += one != three
    assert differ > 0


@pytest.mark.parametrize("seed", range(4))
def test_dec_astar_with_unlimited_views_is_optimal(seed):
    inst = generate(num_nodes=10, num_agents=3, density="dense", seed=seed)
    optimum = solve(inst, "astar").cost
    result = solve(inst, "dec-astar", view_radius=0, message_hops=0)
    assert result.cost == pytest.approx(optimum) and result.stats["reached_by_rule"]


@pytest.mark.parametrize("method", ["dec-gnn", "dec-astar"])
def test_plans_replay_and_are_deterministic(method):
    inst = generate_family("grid", 36, 4, seed=1)
    a = solve(inst, method, view_radius=2, message_hops=2)
    b = solve(inst, method, view_radius=2, message_hops=2)
    assert a.plan == b.plan and a.cost == pytest.approx(replay(inst, a.plan).cost)
    assert replay(inst, a.plan).reached
    assert a.stats["largest_view_nodes"] < inst.num_nodes and a.stats["work_unit"] == "local decisions"


def test_a_work_limit_stops_the_rule_and_the_compass_walks_the_team_home():
    inst = generate_family("roadmap", 40, 4, seed=0)
    result = solve(inst, "dec-gnn", work_limit=2 * inst.num_agents * 2)
    assert result.stats["rule_steps"] == 2 and result.stats["stopped_by_limit"]
    assert replay(inst, result.plan).reached
    again = solve(inst, "dec-gnn", work_limit=2 * inst.num_agents * 2)
    assert again.plan == result.plan


def test_cli_decentralised_flags(tmp_path, capsys):
    path = tmp_path / "i.json"
    path.write_text(json.dumps(generate(num_nodes=12, num_agents=2, density="moderate", seed=3).to_dict()))
    code, out, _ = call(capsys, "solve", path, "--method", "dec-gnn", "--view-radius", "1", "--message-hops", "1",
                        "--message-rounds", "3", "--json")
    record = json.loads(out)
    assert code == 0 and (record["stats"]["view_radius"], record["stats"]["message_rounds"]) == (1, 3)
    code, _, err = call(capsys, "solve", path, "--method", "astar", "--view-radius", "1")
    assert_one_error_line(code, err, 2, "--view-radius", "dec-gnn")
    code, _, err = call(capsys, "solve", path, "--method", "dec-astar", "--view-radius", "-1")
    assert_one_error_line(code, err, 2, "--view-radius")
    code, _, err = call(capsys, "solve", path, "--method", "dec-astar", "--search", "beam")
    assert_one_error_line(code, err, 2, "--search")


def test_the_pettingzoo_env_passes_the_parallel_api_test():
    from pettingzoo.test import parallel_api_test

    from gnncoord.envs.decentralised import DecentralisedTeamCoordEnv
    parallel_api_test(DecentralisedTeamCoordEnv(generate_family("grid", 36, 4, seed=1)), num_cycles=40)


def test_the_pettingzoo_env_shows_each_agent_its_view_and_scores_the_team():
    from gnncoord.envs.decentralised import DecentralisedTeamCoordEnv
    inst = generate_family("roadmap", 40, 4, seed=3)
    env = DecentralisedTeamCoordEnv(inst, view_radius=1, message_hops=1)
    observations, infos = env.reset(seed=0)
    space = env.observation_space("agent_0")
    for name, problem in zip(env.possible_agents, env.local_problems()):
        obs = observations[name]
        assert space.contains(obs)
        assert obs["nodes"].tolist() == problem.nodes.tolist() and int(obs["me"][0]) == problem.me
        assert obs["nodes"][obs["agent_node"][problem.me]] == inst.starts[int(name.split("_")[1])]
        assert len(obs["nodes"]) < inst.num_nodes
    plan = solve(inst, "dec-astar", view_radius=1, message_hops=1).plan
    total = 0.0
    for joint in plan:
        observations, reward, terminated, truncated, infos = env.step(
            {name: a for name, a in zip(env.possible_agents, joint)})
        total += infos["agent_0"]["team_cost"]
        assert len(set(reward.values())) == 1  # one team reward
    assert all(terminated.values()) and not any(truncated.values()) and env.agents == []
    assert total == pytest.approx(replay(inst, plan).cost)
    _, infos = env.reset()
    not_allowed = int(np.flatnonzero(infos["agent_0"]["action_mask"] == 0)[0])
    stay = {name: start for name, start in zip(env.possible_agents, inst.starts)}
    with pytest.raises(ValueError, match="agent_0"):
        env.step({**stay, "agent_0": not_allowed})


def test_an_agent_on_an_isolated_node_stays_and_the_env_says_why_it_cannot_observe():
    inst = Instance.from_dict({"num_nodes": 4, "edges": [{"u": 0, "v": 1, "cost": 1.0}, {"u": 1, "v": 2, "cost": 1.0}],
                               "risky_edges": [], "support_cost": 0.0, "starts": [0, 3], "goals": [2, 3]})
    for method in ("dec-gnn", "dec-astar"):
        result = solve(inst, method, view_radius=1)
        assert result.cost == pytest.approx(2.0) and all(step[1] == 3 for step in result.plan)
    from gnncoord.envs.decentralised import DecentralisedTeamCoordEnv
    with pytest.raises(ValueError, match="agent_1 stands on isolated node 3"):
        DecentralisedTeamCoordEnv(inst)


@pytest.mark.parametrize("method", ["dec-gnn", "dec-astar"])
def test_a_time_limit_is_kept_and_the_plan_is_still_complete(method):
    inst = generate_family("roadmap", 200, 32, seed=2)
    solve(inst, method, view_radius=1, work_limit=1)  # loads the policy outside the timed call
    started = time.perf_counter()
    result = solve(inst, method, view_radius=3, message_hops=3, time_limit=0.2)
    elapsed = time.perf_counter() - started
    assert result.stats["stopped_by_limit"] and replay(inst, result.plan).reached
    assert elapsed < 0.2 * 1.05 + 0.05 + 0.5  # SPEC's margin, and room for the compass walk, the replay and CI
