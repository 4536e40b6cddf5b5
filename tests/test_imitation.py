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
