"""Decision points: who asks the policy at a joint step, and the decoder that asks only them."""

import numpy as np
import pytest
import torch

from gnncoord import Instance
from gnncoord.dynamics import joint_step, replay
from gnncoord.families import generate_family
from gnncoord.policy.decision_points import PATIENCE, decision_points, default_actions
from gnncoord.policy.decoding import run_policy
from gnncoord.policy.features import build_batch, static_graph
from gnncoord.policy.network import GNNPolicy, PolicyConfig, evaluate_actions, option_rows
from gnncoord.solvers.naive import solve_naive


def line_with_a_risky_edge() -> Instance:
    """0 - 1 = 2 - 3 (1-2 risky, support from node 4 hanging off 1), and 5 far away down 0."""
    return Instance.from_dict({
        "num_nodes": 7,
        "edges": [{"u": 0, "v": 1, "cost": 1.0}, {"u": 1, "v": 2, "cost": 4.0}, {"u": 2, "v": 3, "cost": 1.0},
                  {"u": 1, "v": 4, "cost": 1.0}, {"u": 0, "v": 5, "cost": 1.0}, {"u": 5, "v": 6, "cost": 1.0}],
        "risky_edges": [{"u": 1, "v": 2, "reduced_cost": 1.0, "support_nodes": [4]}],
        "support_cost": 0.0, "starts": [1, 4, 6, 0], "goals": [3, 4, 6, 3]})


def test_crossers_helpers_and_bystanders():
    inst = line_with_a_risky_edge()
    sg = static_graph(inst)
    points = decision_points(sg, np.array(inst.starts))
    # agent 0 faces the risky edge; agent 1 stands on its support node; agent 2 is at its goal, far away;
    # agent 3 is one hop from node 1 but two from the support node 4 (reach 1 counts hops from 4: 4, 1)
    assert points.crossers.tolist() == [True, False, False, False]
    assert points.deciding.tolist() == [True, True, False, False]
    assert default_actions(sg, np.array(inst.starts)).tolist() == [2, 4, 6, 1]
    # a crosser alone cannot be its own helper: without agent 1 nobody near node 4 decides for it
    alone = decision_points(sg, np.array([1, 6, 6, 6]))
    assert alone.deciding.tolist() == [True, False, False, False]


def test_an_agent_out_of_patience_takes_its_default():
    inst = line_with_a_risky_edge()
    points = decision_points(static_graph(inst), np.array(inst.starts), idle=np.array([PATIENCE, 5, 0, 0]))
    # agent 0 has waited long enough; agent 1 is at its goal, so its patience does not run out
    assert points.deciding.tolist() == [False, True, False, False]


@pytest.mark.parametrize("family", ["roadmap", "grid", "random", "voronoi"])
def test_walking_every_default_is_the_naive_plan(family):
    inst = generate_family(family, 40, 6, seed=3)
    sg = static_graph(inst)
    positions, cost = np.array(inst.starts), 0.0
    for _ in range(inst.num_nodes):
        if np.array_equal(positions, inst.goals):
            break
        step = joint_step(inst, positions, default_actions(sg, positions))
        cost += float(step.team_cost)
        positions = step.next_positions
    assert np.array_equal(positions, inst.goals)
    assert cost == pytest.approx(solve_naive(inst).cost)


def test_fixed_agents_keep_their_options_and_the_rest_decode_as_before():
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    inst = generate_family("roadmap", 30, 5, seed=1)
    positions = np.array(inst.starts)
    batch = build_batch([inst], [positions])
    with torch.no_grad():
        free, _, _, _ = evaluate_actions(policy, batch, greedy=True)
        nobody, _, _, _ = evaluate_actions(policy, batch, greedy=True, fixed=torch.full((5,), -1))
        assert torch.equal(free, nobody)
        defaults = torch.from_numpy(default_actions(static_graph(inst), positions))
        given = torch.tensor([True, False, True, False, False])
        fixed = torch.where(given, option_rows(batch, defaults), -1)
        actions, logprob, _, _ = evaluate_actions(policy, batch, greedy=True, fixed=fixed)
    assert torch.equal(actions[given], defaults[given])
    everyone, logprob_all, _, _ = evaluate_actions(policy, batch, greedy=True, fixed=option_rows(batch, defaults))
    assert torch.equal(everyone, defaults) and float(logprob_all) == 0.0


def test_the_points_decoder_asks_only_deciders_and_reaches_the_goals():
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    instances = [generate_family(f, 40, 8, seed=s) for s, f in enumerate(["roadmap", "grid", "random", "voronoi"])]
    outcomes = run_policy(policy, instances, greedy=True, decisions="points")
    for inst, out in zip(instances, outcomes):
        assert out.reached and replay(inst, out.plan).cost == pytest.approx(out.cost)
        sg, positions, idle = static_graph(inst), np.array(inst.starts), np.zeros(inst.num_agents, dtype=int)
        for action in out.plan:
            points = decision_points(sg, positions, idle)
            action = np.array(action)
            after = joint_step(inst, positions, action).next_positions
            assert np.array_equal(action[~points.deciding], points.default[~points.deciding])
            idle = np.where(after == positions, idle + 1, 0)
            positions = after


@pytest.mark.parametrize("decisions", ["all", "points"])
def test_a_lone_agent_walks_its_shortest_path_which_is_optimal(decisions):
    from gnncoord.solvers.astar import solve_astar

    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()  # untrained: it wanders if asked
    lone = [generate_family(f, 20, 1, seed=s) for s in range(3) for f in ["roadmap", "grid", "random"]]
    team = generate_family("grid", 20, 3, seed=0)
    outcomes = run_policy(policy, lone + [team], greedy=True, decisions=decisions)
    for inst, out in zip(lone, outcomes):
        assert out.reached and out.cost == pytest.approx(solve_astar(inst).cost)
        assert out.cost == pytest.approx(replay(inst, out.plan).cost)
    assert outcomes[-1].plan != [] and outcomes[-1].cost == pytest.approx(replay(team, outcomes[-1].plan).cost)


def test_an_unknown_decisions_mode_is_refused():
    with pytest.raises(ValueError, match="decisions"):
        run_policy(GNNPolicy(), [line_with_a_risky_edge()], decisions="some")


def test_solve_takes_the_mode_and_refuses_an_unknown_one():
    from gnncoord.policy.solver import solve_gnn
    from gnncoord.solvers.base import SolverInputError

    inst = generate_family("grid", 60, 6, seed=0)
    assert solve_gnn(inst, search="greedy").stats["decisions"] == "all"
    for limit in (None, 5.0):
        result = solve_gnn(inst, search="greedy", decisions="points", time_limit=limit)
        assert result.stats["decisions"] == "points"
        assert replay(inst, result.plan).cost == pytest.approx(result.cost)
        assert result.cost <= solve_naive(inst).cost + 1e-9
    with pytest.raises(SolverInputError, match="--decisions"):
        solve_gnn(inst, decisions="some")


def test_the_static_graph_lives_on_its_instance_and_dies_with_it():
    import gc
    import weakref

    inst = line_with_a_risky_edge()
    assert static_graph(inst) is static_graph(inst)
    assert static_graph(line_with_a_risky_edge()) is not static_graph(inst)  # per instance, not per content
    alive = weakref.ref(inst)
    del inst
    gc.collect()
    assert alive() is None  # no module-level cache keeps training's episode instances (and their tables) alive
