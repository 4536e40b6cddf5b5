"""Tabular Q-learning: optimal on small instances, structurally masked, budgets and failures."""

import numpy as np
import pytest
from conftest import make

from gnncoord.dynamics import action_mask, decode_states
from gnncoord.generator import generate
from gnncoord.qlearning import QLearningConfig, QTable, solve_qlearning, train_qlearning
from gnncoord.reward import RewardConfig
from gnncoord.solvers import BudgetExceeded, solve


@pytest.mark.parametrize("seed", range(6))
def test_reaches_the_optimum_on_small_two_agent_instances(seed):
    inst = generate(num_nodes=5 + seed % 3, num_agents=2, density=["sparse", "moderate", "dense"][seed % 3],
                    seed=1000 + seed, risky_ratio=0.5, cost_jitter=0.2 * (seed % 2))
    result = solve(inst, "qlearning", seed=seed, time_limit=60)
    assert result.reached and not result.optimal
    assert result.cost == pytest.approx(solve(inst, "jsg").cost)
    assert result.stats["stop"] == "converged"


def test_every_stored_joint_action_is_valid():
    inst = generate(num_nodes=8, num_agents=3, density="dense", seed=5)
    q_table = QTable(inst, RewardConfig(), budget=10**7)
    rng = np.random.default_rng(0)
    for state in rng.integers(0, inst.num_nodes**3, size=40).tolist():
        _, actions, _, _ = q_table.row(state)
        positions = decode_states(np.array(state), inst.num_nodes, 3)
        mask = action_mask(inst, positions)
        assert all(mask[k, a] for joint in actions for k, a in enumerate(joint))
        # and every valid joint action is there: the product of the per-agent valid counts
        assert len(actions) == int(np.prod(mask.sum(axis=1)))


def test_rewards_cached_with_the_row_follow_spec():
    inst = make(3, [(0, 1, 2.0), (1, 2, 1.0)], [(0, 1, 0.5, (0,))], starts=(0, 0), goals=(2, 2))
    q_table = QTable(inst, RewardConfig(), budget=1000)
    _, actions, nxt, rewards = q_table.row(0)  # both at node 0
    by_action = {tuple(a): r for a, r in zip(actions.tolist(), rewards)}
    # agent 0 crosses supported by agent 1: -0.5 team cost, +0.2 * 2 coordination, -0.01 step
    assert by_action[(1, 3)] == pytest.approx(-0.5 + 0.4 - 0.01)
    # both cross unsupported: -4 cost, -0.2 * 5 * 2
    assert by_action[(1, 1)] == pytest.approx(-4.0 - 2.0 - 0.01)


def test_table_budget_reports_intractable():
    inst = generate(num_nodes=10, num_agents=4, density="dense", seed=0)
    with pytest.raises(BudgetExceeded, match="budget"):
        train_qlearning(inst, QLearningConfig(table_budget=5_000), seed=0)


def test_rollout_that_never_reaches_is_a_failure_not_a_plan():
    inst = generate(num_nodes=15, num_agents=3, density="sparse", seed=2)
    plan, reached, stats = train_qlearning(inst, QLearningConfig(max_episodes=3, min_episodes=10), seed=0)
    assert not reached and stats["episodes"] == 3
    result = solve_qlearning(inst, time_limit=0.001)
    assert not result.reached and result.cost is None and result.plan == []


def test_same_seed_same_answer():
    inst = generate(num_nodes=7, num_agents=2, density="moderate", seed=9)
    a, b = solve(inst, "qlearning", seed=3), solve(inst, "qlearning", seed=3)
    assert a.plan == b.plan and a.stats["episodes"] == b.stats["episodes"]
