"""Tabular Q-learning: optimal on small instances, structurally masked, budgets and failures."""

import numpy as np
import pytest
from conftest import make
from hypothesis import given, settings
from hypothesis import strategies as st

from gnncoord.dynamics import action_mask, decode_states
from gnncoord.generator import generate
from gnncoord.methods import BudgetExceeded, solve
from gnncoord.reward import RewardConfig
from gnncoord.seed_learners.qlearning import (
    QLearningConfig,
    QTable,
    ReturnBound,
    solve_qlearning,
    solver_reward,
    train_qlearning,
)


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


def test_rollout_that_never_reaches_is_a_budget_error_not_a_plan():
    inst = generate(num_nodes=15, num_agents=3, density="sparse", seed=2)
    config = QLearningConfig(max_episodes=3, min_episodes=10, initial_values="flat")
    plan, reached, stats = train_qlearning(inst, config, seed=0)
    assert not reached and stats["episodes"] == 3
    # Which of the two time checks fires first depends on the machine's speed (the deadline may lapse while
    # a row is being refused or after the episodes ran); both must be a time-budget error, never a plan.
    with pytest.raises(BudgetExceeded, match="time budget of 0.001 s"):
        solve_qlearning(inst, time_limit=0.001)
    with pytest.raises(BudgetExceeded, match="budget of 3 episodes"):
        solve_qlearning(inst, overrides={"max_episodes": 3, "min_episodes": 10, "initial_values": "flat"})


def test_same_seed_same_answer():
    inst = generate(num_nodes=7, num_agents=2, density="moderate", seed=9)
    a, b = solve(inst, "qlearning", seed=3), solve(inst, "qlearning", seed=3)
    assert a.plan == b.plan and a.stats["episodes"] == b.stats["episodes"]


def optimal_q_values(inst, reward, initial_values="zero"):
    """Every row of the full joint state space, and ``Q*`` on it by value iteration."""
    q_table = QTable(inst, reward, budget=10**7, initial_values=initial_values)
    states = [s for s in range(inst.num_nodes ** inst.num_agents) if s != q_table.goal]
    rows = {s: q_table.row(s) for s in states}
    value = np.zeros(inst.num_nodes ** inst.num_agents)
    for _ in range(5000):
        q_star = {s: r + np.where(nxt == q_table.goal, 0.0, reward.gamma * value[nxt])
                  for s, (_, _, nxt, r) in rows.items()}
        new = value.copy()
        for s, q in q_star.items():
            new[s] = q.max()
        if np.abs(new - value).max() < 1e-10:
            break
        value = new
    return rows, q_star, value


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), num_nodes=st.integers(3, 6), num_agents=st.integers(1, 3),
       density=st.sampled_from(["sparse", "moderate", "dense"]), support_cost=st.sampled_from([0.0, 0.3]),
       gamma=st.sampled_from([0.95, 0.99]), bonus=st.sampled_from([1.0, 10.0, 40.0]),
       reduced_cost=st.sampled_from([0.5, 1.0, 0.1]))
def test_bound_initial_values_never_fall_below_the_optimal_q(seed, num_nodes, num_agents, density, support_cost,
                                                            gamma, bonus, reduced_cost):
    """Admissible on small instances: both the informed bound and its fallback (reduced cost 0.1 makes a
    supported crossing earn more than it costs, so rewards can be farmed)."""
    inst = generate(num_nodes=num_nodes, num_agents=num_agents, density=density, seed=seed, risky_ratio=0.6,
                    support="any", cost_jitter=0.2, support_cost=support_cost, reduced_cost=reduced_cost)
    reward = RewardConfig(goal_bonus=bonus, gamma=gamma)
    rows, q_star, value = optimal_q_values(inst, reward, initial_values="bound")
    bound = ReturnBound(inst, reward)
    assert (bound.flat is None) == (reduced_cost != 0.1)  # jitter 0.2: 0.1 * 1.2 < 0.4 < 0.5 * 0.8
    for s, (q_init, _, _, _) in rows.items():
        assert np.all(q_init >= q_star[s] - 1e-9)
        positions = decode_states(np.array(s), inst.num_nodes, inst.num_agents)
        assert bound(positions) >= value[s] - 1e-9


def test_bound_is_tight_on_a_path_and_zero_at_the_goal():
    inst = make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.5, (1,))], starts=(0, 0), goals=(3, 3))
    reward = RewardConfig(goal_bonus=10.0, gamma=0.9)
    bound = ReturnBound(inst, reward)
    # per agent the best crossing of the risky edge earns -0.5 + 0.2 * 2 = -0.1, so C = 2 * (1 + 0.1 + 1)
    assert bound(np.array([0, 0])) == pytest.approx(0.9 ** 2 * (10.0 - 4.2))
    assert bound(np.array([3, 3])) == 0.0
    assert bound(np.array([[2, 3], [3, 1]])) == pytest.approx([10.0 - 1.0, 0.9 * (10.0 - 1.1)])
    # supported at 0.1 the crossing earns +0.3 per agent, again and again: bonus plus that gain for ever
    farmable = make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.1, (1,))], starts=(0, 0), goals=(3, 3))
    fallback = ReturnBound(farmable, reward)
    assert fallback.flat == pytest.approx(10.0 + 2 * 0.3 / 0.1)
    assert fallback(np.array([[0, 0], [3, 3]])) == pytest.approx([16.0, 0.0])


def test_bound_steers_the_first_greedy_episode_to_the_goals():
    """Where flat optimism tries every joint action near the start first, the bound heads for the goals."""
    config = dict(max_episodes=1, min_episodes=10, epsilon_start=0.0, epsilon_end=0.0)
    reached = {"bound": 0, "flat": 0}
    for seed in range(6):
        inst = generate(num_nodes=12, num_agents=3, density="moderate", seed=seed)
        for initial_values in reached:
            _, ok, _ = train_qlearning(inst, QLearningConfig(initial_values=initial_values, **config),
                                       reward=solver_reward(inst), seed=0)
            reached[initial_values] += ok
    assert reached["bound"] >= 5 and reached["flat"] <= 1


def test_unknown_initial_values_are_rejected():
    with pytest.raises(ValueError, match="initial_values"):
        QLearningConfig(initial_values="optimistic")
