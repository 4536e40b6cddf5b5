"""Masked PPO with an MLP: masking is exact, one update behaves, the solve method and its seeding."""

import time
from collections import Counter

import numpy as np
import pytest
import torch

from gnncoord.dynamics import action_mask, replay
from gnncoord.generator import generate
from gnncoord.methods import BudgetExceeded, solve
from gnncoord.seed_learners.ppo_mlp import (
    Agent,
    Args,
    exploring_start,
    masked_entropy,
    masked_log_softmax,
    ppo_update,
    sample_actions,
    solve_ppo_mlp,
    train,
)


def random_masks(rng, shape):
    masks = rng.random(shape) < 0.4
    masks[..., -1] = masks[..., -1] | ~masks.any(-1)  # every agent keeps at least one valid action
    return torch.from_numpy(masks)


def test_masking_never_lets_an_invalid_action_through():
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    for _ in range(50):
        batch, agents, actions = (int(x) for x in rng.integers(1, 8, size=3))
        masks = random_masks(rng, (batch, agents, actions + 1))
        logits = torch.from_numpy(rng.normal(0, 5, size=masks.shape).astype(np.float32))
        log_probs = masked_log_softmax(logits, masks)
        probs = log_probs.exp()
        assert torch.all(probs[~masks] == 0.0)
        assert torch.allclose(probs.sum(-1), torch.ones(batch, agents))
        for _ in range(20):
            drawn = sample_actions(log_probs)
            assert masks.gather(-1, drawn.unsqueeze(-1)).all()
        # entropy over the valid actions only, i.e. that of a categorical restricted to them
        for b in range(batch):
            for k in range(agents):
                valid = torch.distributions.Categorical(logits=logits[b, k][masks[b, k]])
                assert masked_entropy(log_probs, masks)[b, k].item() == pytest.approx(valid.entropy().item(), abs=1e-5)


def test_masks_of_real_states_only_allow_valid_moves():
    inst = generate(num_nodes=8, num_agents=3, density="moderate", seed=4)
    agent = Agent(3 * 8, 3, 9)
    rng = np.random.default_rng(1)
    positions = rng.integers(0, 8, size=(64, 3))
    masks = torch.from_numpy(action_mask(inst, positions))
    obs = torch.zeros(64, 24)
    obs[torch.arange(64)[:, None], torch.from_numpy(positions + np.arange(3) * 8)] = 1.0
    action, _, entropy, _ = agent.get_action_and_value(obs, masks, positions=torch.from_numpy(positions))
    for row, pos in zip(action.numpy(), positions):
        replay_inst = inst.to_dict() | {"starts": pos.tolist()}
        assert replay(type(inst).from_dict(replay_inst), [row.tolist()], strict=True).invalid == 0
        # the no-idle rule: somebody moves in every joint step
        assert any(a != p and a != 8 for a, p in zip(row, pos))
    assert torch.isfinite(entropy).all()


def random_states(rng, size, agents, nodes):
    """Positions and env-like masks: own node, support and at least one neighbour always valid."""
    positions = rng.integers(0, nodes, size=(size, agents))
    masks = rng.random((size, agents, nodes + 1)) < 0.4
    rows, cols = np.arange(size)[:, None], np.arange(agents)[None, :]
    masks[rows, cols, (positions + 1 + rng.integers(0, nodes - 1, size=positions.shape)) % nodes] = True
    masks[rows, cols, positions] = True
    masks[..., nodes] = True
    return torch.from_numpy(positions), torch.from_numpy(masks)


def fixed_batch(agent, rng, size=256, agents=2, nodes=6):
    obs = torch.from_numpy(rng.random((size, agents * nodes)).astype(np.float32))
    positions, masks = random_states(rng, size, agents, nodes)
    with torch.no_grad():
        action, log_prob, _, value = agent.get_action_and_value(obs, masks, positions=positions)
    advantages = torch.from_numpy(rng.normal(size=size).astype(np.float32))
    return {"obs": obs, "masks": masks, "positions": positions, "actions": action, "log_probs": log_prob,
            "advantages": advantages, "returns": value + advantages, "values": value}


def test_ppo_update_on_a_fixed_batch_clips_and_stays_finite():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    agent = Agent(12, 2, 7)
    batch = fixed_batch(agent, rng)
    before = [p.detach().clone() for p in agent.parameters()]
    args = Args(learning_rate=3e-2, update_epochs=8, num_minibatches=4)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate)
    stats = ppo_update(agent, optimizer, batch, args, rng)
    assert any(not torch.equal(a, b) for a, b in zip(before, agent.parameters()))
    assert stats["clipfrac"] > 0  # the policy moved past the clip range on some samples
    assert all(np.isfinite(stats[k]) for k in ("loss", "policy_loss", "value_loss", "approx_kl", "old_approx_kl"))
    with torch.no_grad():  # masked actions still have probability exactly 0 after the update
        probs = agent.masked_log_probs(batch["obs"], batch["masks"], batch["actions"], batch["positions"]).exp()
    assert torch.all(probs[~batch["masks"]] == 0.0)


def test_untouched_policy_gives_ratio_one():
    torch.manual_seed(0)
    rng = np.random.default_rng(3)
    agent = Agent(12, 2, 7)
    batch = fixed_batch(agent, rng)
    stats = ppo_update(agent, torch.optim.SGD(agent.parameters(), lr=0.0), batch,
                       Args(update_epochs=1, num_minibatches=1), rng)
    assert stats["clipfrac"] == 0 and stats["approx_kl"] == pytest.approx(0.0, abs=1e-6)


def quick_instance():
    """A 6-node instance on which the stopping rule fires soon after ``min_updates``."""
    return generate(num_nodes=6, num_agents=2, density="moderate", seed=5001, risky_ratio=0.5)


def test_solve_returns_a_valid_plan_or_a_budget_error():
    inst = quick_instance()
    result = solve(inst, "ppo-mlp", seed=0, time_limit=8)
    assert result.reached
    assert replay(inst, result.plan).reached and result.cost == pytest.approx(replay(inst, result.plan).cost)
    assert result.cost >= solve(inst, "astar").cost - 1e-9
    assert not result.optimal and result.time_s <= 8 * 1.1
    torch.optim.Adam(Agent(4, 2, 3).parameters())  # torch's first optimizer pulls in seconds of imports
    started = time.perf_counter()
    try:
        solve_ppo_mlp(generate(num_nodes=15, num_agents=3, density="dense", seed=1), time_limit=0.05)
    except BudgetExceeded as exc:  # no plan is a budget error, never a result without a plan
        assert "time budget of 0.05 s ran out" in str(exc)
    assert time.perf_counter() - started < 2  # the time limit is respected


def test_same_seed_same_result():
    inst = quick_instance()
    args = Args(seed=5, total_timesteps=2048, log_dir=None)
    (agent_a, stats_a), (agent_b, stats_b) = train(args, inst), train(args, inst)
    assert stats_a["greedy_return"] == stats_b["greedy_return"] and stats_a["loss"] == stats_b["loss"]
    assert all(torch.equal(a, b) for a, b in zip(agent_a.parameters(), agent_b.parameters()))
    quick = Args(seed=0, min_updates=30, stop_window=15, log_dir=None)
    (_, first), (_, second) = train(quick, inst), train(quick, inst)
    assert first["stop"] == "converged" and first["best_plan"] == second["best_plan"]
    assert first["iterations"] == second["iterations"]


def test_autoregressive_sampling_and_scoring_agree():
    """The joint log-prob PPO stores equals the product of the sequential per-agent choices."""
    torch.manual_seed(2)
    rng = np.random.default_rng(2)
    agent = Agent(15, 3, 6)
    positions, masks = random_states(rng, 64, 3, 5)
    obs = torch.from_numpy(rng.random((64, 15)).astype(np.float32))
    with torch.no_grad():
        action, joint, _, _ = agent.get_action_and_value(obs, masks, positions=positions)
        by_hand = torch.zeros(64)
        partial = positions.clone()  # placeholders for the agents that have not decided yet
        for k in range(3):
            row = agent.masked_log_probs(obs, masks, partial, positions)[:, k]
            by_hand += row.gather(-1, action[:, k:k + 1]).squeeze(-1)
            partial[:, k] = action[:, k]
    assert torch.allclose(joint, by_hand, atol=1e-5)
    # a later agent's distribution depends on the earlier choice, an earlier one's never on a later
    other = action.clone()
    other[:, 0] = torch.where(masks[:, 0, 5], 5, positions[:, 0])  # support, else stay
    with torch.no_grad():
        a = agent.masked_log_probs(obs, masks, action, positions)
        b = agent.masked_log_probs(obs, masks, other, positions)
    changed = (action[:, 0] != other[:, 0])
    assert torch.equal(a[:, 0], b[:, 0]) and not torch.allclose(a[changed, 1], b[changed, 1])


def test_independent_heads_ignore_teammates():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    agent = Agent(12, 2, 7, autoregressive=False)
    positions, masks = random_states(rng, 32, 2, 6)
    obs = torch.from_numpy(rng.random((32, 12)).astype(np.float32))
    with torch.no_grad():
        a = agent.masked_log_probs(obs, masks, positions, positions)
        b = agent.masked_log_probs(obs, masks, (positions + 1) % 6, positions)
    assert torch.equal(a, b)


def test_shaping_potential_is_minus_the_supported_distance_to_the_goals():
    from gnncoord.envs import TeamCoordEnv
    from gnncoord.seed_learners.ppo_mlp import GoalDistancePotential
    from gnncoord.solvers.tables import nominal_shortest_paths

    inst = generate(num_nodes=7, num_agents=2, density="moderate", seed=5005)
    env = TeamCoordEnv(inst, "positions")
    env.reset()
    potential = GoalDistancePotential()
    dist, _ = nominal_shortest_paths(inst, inst.edge_reduced_cost)
    assert potential(env) == pytest.approx(-sum(dist[s, g] for s, g in zip(inst.starts, inst.goals)))
    # strictly below the nominal distance here: the route through supported risky edges is shorter
    nominal, _ = nominal_shortest_paths(inst)
    assert -potential(env) < sum(nominal[s, g] for s, g in zip(inst.starts, inst.goals))
    for step in solve(inst, "astar").plan:
        env.step(np.array(step))
    assert potential(env) == 0.0  # phi vanishes on the goals, so shaping adds nothing at the end


def test_multi_eg_trains_on_full_observations_and_logs(tmp_path):
    args = Args(num_nodes=5, num_agents=2, total_timesteps=512, num_envs=4, num_steps=64, log_dir=str(tmp_path))
    agent, stats = train(args)
    assert stats["iterations"] == 2 and np.isfinite(stats["loss"])
    assert agent.actor[0].in_features == 2 * 2 * 5 + 25 + 125 + 1
    run_dirs = list(tmp_path.iterdir())
    assert len(run_dirs) == 1 and run_dirs[0].name.startswith("multi-n5-N2-moderate__ppo_mlp__0__")
    assert any(f.name.startswith("events.out.tfevents") for f in run_dirs[0].iterdir())


def test_greedy_rollout_breaks_cycles():
    from plan_checks import revisits

    from gnncoord.envs import TeamCoordEnv
    from gnncoord.seed_learners.ppo_mlp import greedy_rollout

    looped = escaped = 0
    for seed in range(6):
        inst = generate(num_nodes=8, num_agents=2, density="moderate", seed=seed)
        torch.manual_seed(seed)
        agent = Agent(16, 2, 9)  # untrained: greedy wanders between a few states
        env = TeamCoordEnv(inst, "positions")
        looped += revisits(inst, greedy_rollout(agent, env, break_cycles=False)[0])
        plan = greedy_rollout(agent, env)[0]
        escaped += revisits(inst, plan)
        assert plan == greedy_rollout(agent, env)[0]  # seeded escapes: deterministic
    assert looped > 0 and escaped < looped / 4


def episode(rng, agent, length, rewards, agents=2, nodes=6):
    """``length`` random steps in :class:`SelfImitationBuffer.add`'s format, with the given rewards."""
    obs = torch.from_numpy(rng.random((length, agents * nodes)).astype(np.float32))
    positions, masks = random_states(rng, length, agents, nodes)
    with torch.no_grad():
        actions = agent.act(obs, masks, positions)
    return [(obs[t], masks[t], positions[t], actions[t], rewards[t]) for t in range(length)]


def test_self_imitation_buffer_keeps_the_best_distinct_episodes_with_their_returns():
    from gnncoord.seed_learners.ppo_mlp import SelfImitationBuffer

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    agent = Agent(12, 2, 7)
    buffer = SelfImitationBuffer(capacity=2, gamma=0.5)
    assert buffer.batch() is None
    low, high, middle = (episode(rng, agent, 3, r) for r in ([1.0, 1.0, 1.0], [0.0, 0.0, 8.0], [2.0, 0.0, 4.0]))
    for ep in (low, high, middle):
        buffer.add(ep)
    buffer.add(list(high))  # the same action sequence again: not stored twice
    kept = [e[0] for e in buffer.episodes]
    assert kept == [3.0, 2.0]  # middle: 2 + 0.25 * 4; high: 0.25 * 8; low (1.75) dropped
    batch = buffer.batch()
    assert batch["returns"].tolist() == [3.0, 2.0, 4.0, 2.0, 4.0, 8.0]  # returns-to-go per step
    assert torch.equal(batch["actions"][3:], torch.stack([s[3] for s in high]))
    buffer.add(episode(rng, agent, 2, [0.5, 0.5]))  # worse than both: ignored
    assert [e[0] for e in buffer.episodes] == [3.0, 2.0]


def test_self_imitation_step_imitates_only_where_the_return_beats_the_critic():
    from gnncoord.seed_learners.ppo_mlp import SelfImitationBuffer, self_imitation_update

    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    agent = Agent(12, 2, 7)
    args = Args(learning_rate=1e-2)
    buffer = SelfImitationBuffer(capacity=4, gamma=0.99)
    buffer.add(episode(rng, agent, 6, [-100.0] * 6))  # far below any critic value: nothing to imitate
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate)
    before = [p.detach().clone() for p in agent.parameters()]
    assert self_imitation_update(agent, optimizer, buffer, args)["sil_active"] == 0.0
    assert all(torch.equal(a, b) for a, b in zip(before, agent.parameters()))

    buffer = SelfImitationBuffer(capacity=4, gamma=0.99)
    buffer.add(episode(rng, agent, 6, [100.0] * 6))
    batch = buffer.batch()

    def joint_log_prob():
        with torch.no_grad():
            return agent.get_action_and_value(batch["obs"], batch["masks"], batch["actions"], batch["positions"])[1]

    start = joint_log_prob()
    for _ in range(5):
        assert self_imitation_update(agent, optimizer, buffer, args)["sil_active"] == 1.0
    assert joint_log_prob().mean() > start.mean() + 0.5  # the stored actions became more likely


@pytest.mark.slow
def test_self_imitation_learns_a_supported_detour_that_plain_ppo_misses():
    # seed 40006 of experiments/seed_learners.py: the optimum (cost 3) has both agents cross a risky
    # edge in turn, each supported by the other; plain PPO settles on the nominal route (cost 4)
    inst = generate(num_nodes=5, num_agents=2, density="dense", seed=40006)
    assert solve(inst, "astar").cost == 3.0
    # a constant step size, as in the first few hundred updates of the default (1M-step) schedule
    # (the recipe before exploring starts, under which self-imitation was added)
    updates = {"total_timesteps": 8 * 32 * 120, "min_updates": 120, "anneal_lr": False, "log_dir": None,
               "exploring_starts": 0.0, "ent_coef": 0.05}
    _, plain = train(Args(**updates, self_imitation=False), inst)
    _, imitating = train(Args(**updates), inst)
    assert plain["iterations"] == imitating["iterations"] == 120
    assert plain["best_cost"] == 4.0 and imitating["best_cost"] == 3.0


@pytest.mark.slow
def test_exploring_starts_learn_a_double_leapfrog_the_earlier_recipe_misses():
    # seed 50008 of experiments/seed_learners.py: the optimum (cost 2) crosses two risky edges
    # twice each, every crossing supported by the other agent; the nominal route costs 4
    inst = generate(num_nodes=7, num_agents=2, density="dense", seed=50008)
    assert solve(inst, "astar").cost == 2.0 and solve(inst, "naive").cost == 4.0
    updates = {"total_timesteps": 8 * 32 * 200, "min_updates": 200, "anneal_lr": False, "log_dir": None}
    _, earlier = train(Args(**updates, exploring_starts=0.0, ent_coef=0.05), inst)
    _, current = train(Args(**updates), inst)
    assert earlier["iterations"] == current["iterations"] == 200
    assert earlier["best_cost"] == 4.0 and current["best_cost"] == 2.0


def test_restarts_share_the_time_limit_and_keep_the_cheapest_plan():
    inst = quick_instance()
    quick = {"min_updates": 30, "stop_window": 15}
    singles = [solve_ppo_mlp(inst, seed=s, overrides={**quick, "restarts": 1}) for s in (3, 4)]
    both = solve_ppo_mlp(inst, seed=3, overrides={**quick, "restarts": 2})
    assert both.stats["runs"] == 2 and both.stats["stop"] == "converged,converged"
    assert both.cost == min(r.cost for r in singles)
    assert both.stats["iterations"] == sum(r.stats["iterations"] for r in singles)
    torch.optim.Adam(Agent(4, 2, 3).parameters())  # torch's first optimizer pulls in seconds of imports
    started = time.perf_counter()
    try:
        solve_ppo_mlp(generate(num_nodes=15, num_agents=3, density="dense", seed=1), time_limit=1.0)
    except BudgetExceeded:
        pass  # no plan within the second: the budget error (its runs and updates are tested below)
    assert time.perf_counter() - started < 1.5  # the runs share one budget
    with pytest.raises(BudgetExceeded, match=r"\(0 updates, 1 run\)$"):  # no time for an update: one run, no plan
        solve_ppo_mlp(inst, time_limit=1e-9)


def test_exploring_starts_cover_every_joint_state_but_the_goals():
    rng = np.random.default_rng(0)
    goals = np.array([1, 2])
    assert all(exploring_start(rng, 3, goals, 0.0) is None for _ in range(50))
    drawn = [exploring_start(rng, 3, goals, 1.0) for _ in range(4000)]
    counts = Counter(tuple(p.tolist()) for p in drawn)
    assert set(counts) == {(a, b) for a in range(3) for b in range(3)} - {(1, 2)}
    assert min(counts.values()) > 4000 / 8 * 0.8  # uniform over the 8 others
    some = [exploring_start(rng, 3, goals, 0.25) for _ in range(4000)]
    assert 0.2 < np.mean([p is not None for p in some]) < 0.3


def test_exploring_starts_keep_the_greedy_answer_and_the_buffer_on_the_starts():
    inst = quick_instance()
    _, stats = train(Args(min_updates=20, stop_window=10, total_timesteps=8 * 32 * 20, exploring_starts=1.0,
                          log_dir=None), inst)
    # every training episode began elsewhere: nothing to imitate, yet the greedy answer is from the starts
    assert stats["sil_loss"] == 0.0
    assert stats["best_plan"] is not None  # the instance is easy: some greedy rollout reached the goals
    answer = replay(inst, stats["best_plan"])
    assert answer.reached and answer.cost == stats["best_cost"]
