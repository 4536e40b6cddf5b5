"""Imitation data: canonical expert labels keep optimal cost; DAgger labels are valid expert actions."""

import numpy as np
import pytest
import torch

from gnncoord.dynamics import action_mask, replay
from gnncoord.generator import generate, generate_grid
from gnncoord.methods import solve
from gnncoord.policy.network import GNNPolicy, PolicyConfig
from gnncoord.reward import RewardConfig
from gnncoord.training.imitation import canonical_plan, dagger_samples, expert_samples


@pytest.mark.parametrize("seed", range(8))
def test_canonical_plan_keeps_the_optimal_cost_and_drops_idle_supports(seed):
    inst = generate(num_nodes=9, num_agents=3, density="dense", seed=seed, support=["endpoints", "any"][seed % 2],
                    support_cost=[0.0, 0.2][seed % 2 if seed < 6 else 0])
    plan = solve(inst, "astar").plan
    canon = canonical_plan(inst, np.array(inst.starts), plan)
    assert replay(inst, canon).cost == pytest.approx(replay(inst, plan).cost) and replay(inst, canon).reached
    traj = replay(inst, canon).positions
    for t, actions in enumerate(canon):
        pos = traj[t]
        risky = [int(inst.edge_between(pos[j], a)) for j, a in enumerate(actions) if a not in (inst.num_nodes, pos[j])]
        risky = [e for e in risky if inst.edge_risky[e]]
        edge_of, node_of = inst.support_index
        for k, a in enumerate(actions):
            if a == inst.num_nodes:
                assert any(((edge_of == e) & (node_of == pos[k])).any() for e in risky)


def test_expert_and_dagger_samples_are_valid_and_valued():
    reward = RewardConfig(goal_bonus=20.0, gamma=0.99)
    instances = [generate(num_nodes=7, num_agents=k, density="moderate", seed=k) for k in (1, 2, 3)]
    samples = expert_samples(instances, reward)
    assert len(samples) == sum(len(solve(i, "astar").plan) for i in instances)
    for s in samples:
        assert action_mask(s.instance, s.positions)[np.arange(len(s.action)), s.action].all()
    # the value of a plan's last state is its last step's reward, goal bonus included
    from gnncoord.dynamics import joint_step

    for s in samples:
        out = joint_step(s.instance, s.positions, s.action)
        if np.array_equal(out.next_positions, s.instance.goals):
            assert s.value == pytest.approx(float(reward.reward(out.team_cost, out.cc, out.rc, True)))
    assert max(s.value for s in samples) <= 20.0
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=1))
    visited = dagger_samples(policy, instances, reward, torch.Generator().manual_seed(0))
    assert visited
    for s in visited:
        assert action_mask(s.instance, s.positions)[np.arange(len(s.action)), s.action].all()
        assert not np.array_equal(s.positions, s.instance.goals)


def test_grid_family():
    g = generate_grid(4, 5, 3, seed=0)
    assert g.num_nodes == 20 and g.num_edges == 4 * 4 + 3 * 5
    assert np.diff(g.csr[0]).max() <= 4 and all(s % 5 == 0 for s in g.starts) and all(t % 5 == 4 for t in g.goals)
    assert generate_grid(4, 5, 3, seed=0) == g and generate_grid(4, 5, 3, seed=1) != g


def test_alns_teaches_repeatably_under_a_work_limit():
    from gnncoord.families import generate_family
    from gnncoord.training.cost_signal import CostSignal

    inst = generate_family("grid", 49, 6, seed=2)
    first, second = (expert_samples([inst], CostSignal("complete"), teacher="alns", work_limit=40) for _ in range(2))
    assert len(first) == len(second) > 0
    assert all(np.array_equal(a.action, b.action) and a.value == b.value for a, b in zip(first, second))
    for s in first:
        assert action_mask(s.instance, s.positions)[np.arange(len(s.action)), s.action].all()
    plan = [s.action.tolist() for s in first]
    assert replay(inst, plan).reached
    assert replay(inst, plan).cost <= solve(inst, "naive").cost + 1e-9


def test_eager_plans_keep_the_cost_and_the_waits_a_crossing_needs_but_drop_the_free_ones():
    from conftest import make

    from gnncoord.training.imitation import eager_plan

    # 0 - 1 = 2 - 3, the risky edge 1-2 supported from node 1: agent 1 must stand on 1 while agent 0 crosses
    inst = make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.5, (1,))], starts=(0, 0))
    plan = [[0, 0], [1, 1], [2, 4], [3, 2], [3, 3]]  # both wait first, for nothing
    eager = eager_plan(inst, plan)
    assert eager == [[1, 1], [2, 4], [3, 2], [3, 3]]
    assert replay(inst, eager).cost == pytest.approx(replay(inst, plan).cost) == 6.5
    # 4 - 0 - 1 = 2 - 3: the supporter starts two hops from node 1, so agent 0 must wait one step; eager, it
    # waits beside the risky edge, not at its start
    far = make(5, [(4, 0, 1.0), (0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.5, (1,))], starts=(0, 4),
               goals=(3, 3))
    needed = [[0, 0], [1, 1], [2, 5], [3, 2], [3, 3]]
    assert eager_plan(far, needed) == [[1, 0], [1, 1], [2, 5], [3, 2], [3, 3]]
    assert replay(far, eager_plan(far, needed)).cost == pytest.approx(replay(far, needed).cost)


@pytest.mark.parametrize("family", ["roadmap", "grid", "random", "voronoi"])
def test_eager_plans_of_an_anytime_teacher_cost_the_same_with_fewer_waits(family):
    from gnncoord.families import generate_family
    from gnncoord.training.imitation import eager_plan

    inst = generate_family(family, 40, 6, seed=1)
    plan = canonical_plan(inst, np.array(inst.starts), solve(inst, "alns", work_limit=60, seed=0).plan)
    eager = eager_plan(inst, plan)

    def waits(p):
        positions = replay(inst, p).positions
        return sum(a == v != g for t, step in enumerate(p) for a, v, g in zip(step, positions[t], inst.goals))

    assert replay(inst, eager).reached and replay(inst, eager).cost == pytest.approx(replay(inst, plan).cost)
    assert waits(eager) <= waits(plan) and len(eager) <= len(plan)
