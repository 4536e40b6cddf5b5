"""The gymnasium environments against SPEC section 2: API, masks, rewards, optimal plans, batching."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from gnncoord import Instance, load_instances
from gnncoord.dynamics import InvalidActionError, action_mask, joint_step, joint_step_batched
from gnncoord.envs import BatchedTeamCoordEnv, TeamCoordEnv, default_max_steps, to_pyg
from gnncoord.generator import generate
from gnncoord.instance import NO_EDGE
from gnncoord.methods import solve

PAPER_GRAPHS = "/work/shared/benchmarks/paper_graphs.jsonl"


def line_instance(support_cost: float = 0.1, starts=(0, 0), goals=(3, 3)) -> Instance:
    """0 -1- 1 -2(risky, 0.5 supported from 1 or 2)- 2 -1- 3."""
    return Instance.from_dict({
        "num_nodes": 4,
        "edges": [{"u": 0, "v": 1, "cost": 1.0}, {"u": 1, "v": 2, "cost": 2.0}, {"u": 2, "v": 3, "cost": 1.0}],
        "risky_edges": [{"u": 1, "v": 2, "reduced_cost": 0.5, "support_nodes": [1, 2]}],
        "support_cost": support_cost, "starts": list(starts), "goals": list(goals)})


def random_instance(rng: np.random.Generator, max_nodes: int = 9, max_agents: int = 3,
                    nodes: int | None = None) -> Instance:
    return generate(None, rng, num_nodes=nodes or int(rng.integers(2, max_nodes + 1)),
                    num_agents=int(rng.integers(1, max_agents + 1)),
                    density=str(rng.choice(["sparse", "moderate", "dense"])),
                    support=str(rng.choice(["endpoints", "neighbors", "any"])),
                    common_endpoints=bool(rng.random() < 0.5), support_cost=float(rng.choice([0.0, 0.25])),
                    cost_jitter=float(rng.choice([0.0, 0.3])))


def masked_random_actions(mask: np.ndarray, rng: np.random.Generator, invalid_rate: float = 0.0) -> np.ndarray:
    """A random allowed action per agent row; with ``invalid_rate`` a uniformly random one instead."""
    actions = (rng.random(mask.shape) * mask).argmax(axis=-1)
    wild = rng.random(actions.shape) < invalid_rate
    return np.where(wild, rng.integers(0, mask.shape[-1], size=actions.shape), actions)


# ---------------------------------------------------------------------- API and registration
@pytest.mark.parametrize("observation", ["positions", "full", "edges", "local", "graph"])
def test_check_env_passes_for_every_observation_mode(observation):
    inst = generate(None, 3, num_nodes=6, num_agents=3)
    envs = [gym.make("gnncoord/TeamCoord-v0", instance=inst, observation=observation),
            gym.make("gnncoord/TeamCoord-v0", observation=observation, num_nodes=5, num_agents=2,
                     density="dense", support="any")]
    for env in envs:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        gym_warnings = [str(w.message) for w in caught if "WARN:" in str(w.message)]  # gymnasium.logger.warn
        assert not gym_warnings, gym_warnings


def test_import_registers_the_env_without_importing_torch():
    code = ("import sys, gymnasium, gnncoord; env = gymnasium.make('gnncoord/TeamCoord-v0', num_nodes=5, "
            "observation='graph'); env.reset(seed=0); env.step(env.action_space.sample()); "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_spaces_and_observation_layouts():
    inst = line_instance()
    n, N = 4, 2
    env = TeamCoordEnv(inst, "full")
    assert env.action_space == gym.spaces.MultiDiscrete([n + 1] * N)
    obs, _ = env.reset()
    assert obs.shape == (2 * N * n + n * n + n**3 + 1,)
    positions, goals = obs[: N * n].reshape(N, n), obs[N * n: 2 * N * n].reshape(N, n)
    assert positions.argmax(axis=1).tolist() == [0, 0] and goals.argmax(axis=1).tolist() == [3, 3]
    adj = obs[2 * N * n: 2 * N * n + n * n].reshape(n, n)
    sup = obs[2 * N * n + n * n: -1].reshape(n, n, n)
    np.testing.assert_array_equal(adj, inst.adjacency_matrix().astype(np.float32))
    np.testing.assert_array_equal(sup, inst.support_tensor().astype(np.float32))
    assert adj[0, 2] == NO_EDGE and sup[1, 1, 2] == 0.5 and sup[0, 1, 2] == 2.0 and obs[-1] == np.float32(0.1)

    obs, *_ = TeamCoordEnv(inst, "positions").reset()
    assert obs.tolist() == [1, 0, 0, 0, 1, 0, 0, 0]

    g, _ = TeamCoordEnv(inst, "graph").reset()
    assert g["edge_index"].tolist() == [[0, 1, 2, 1, 2, 3], [1, 2, 3, 0, 1, 2]]
    assert g["edge_attr"][:, 2].tolist() == [0, 1, 0, 0, 1, 0] and g["edge_attr"][1, 1] == 0.5
    # Node 1 and node 2 support directed edges 1 (1->2) and 4 (2->1).
    assert sorted(map(tuple, g["support_index"].T.tolist())) == [(1, 1), (1, 4), (2, 1), (2, 4)]
    assert g["x"].tolist() == [[1, 0, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0]]
    assert g["agent_node"].tolist() == [0, 0] and g["goal_node"].tolist() == [3, 3]


def test_edges_observation_lists_each_pair_once_with_its_support_nodes():
    inst = line_instance()
    n, N, pairs = 4, 2, 6
    env = TeamCoordEnv(inst, "edges")
    obs, _ = env.reset()
    assert obs.shape == env.observation_space.shape == (2 * N * n + pairs * (3 + n) + 1,)
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs[: 2 * N * n], TeamCoordEnv(inst, "full").reset()[0][: 2 * N * n])
    costs = obs[2 * N * n: 2 * N * n + 3 * pairs].reshape(pairs, 3)
    support = obs[2 * N * n + 3 * pairs: -1].reshape(pairs, n)
    # pairs in row-major order: (0,1) (0,2) (0,3) (1,2) (1,3) (2,3); the risky 1-2 is supported from 1 and 2
    assert costs.tolist() == [[1, 1, 1], [0, 0, 0], [0, 0, 0], [1, 2, 0.5], [0, 0, 0], [1, 1, 1]]
    assert support.tolist() == [[0] * 4, [0] * 4, [0] * 4, [0, 1, 1, 0], [0] * 4, [0] * 4]
    assert obs[-1] == np.float32(0.1)
    obs, *_ = env.step([1, 0])
    assert obs[:N * n].tolist() == [0, 1, 0, 0, 1, 0, 0, 0]
    static = obs[2 * N * n:].copy()
    env.reset(options={"instance": generate(None, 1, num_nodes=4, num_agents=2, density="dense")})
    assert env._observation()[2 * N * n:].tolist() != static.tolist()  # the graph part follows the instance


def test_local_observation_shows_each_agents_moves_and_their_support_now():
    inst = line_instance(starts=(1, 2))
    n, N = 4, 2
    env = TeamCoordEnv(inst, "local")
    obs, _ = env.reset()
    edges_obs, _ = TeamCoordEnv(inst, "edges").reset()
    assert obs.shape == env.observation_space.shape == (len(edges_obs) + 4 * N * n,)
    np.testing.assert_array_equal(obs[: len(edges_obs)], edges_obs)
    local = obs[len(edges_obs):].reshape(N, n, 4)
    # agent 0 on node 1: to 0 (safe, 1) or to 2 (risky 2 / 0.5), supported now by agent 1 standing on node 2
    assert local[0].tolist() == [[1, 1, 1, 0], [0, 0, 0, 0], [1, 2, 0.5, 1], [0, 0, 0, 0]]
    assert local[1].tolist() == [[0, 0, 0, 0], [1, 2, 0.5, 1], [0, 0, 0, 0], [1, 1, 1, 0]]
    obs, *_ = env.step([0, 2])  # agent 0 steps back to node 0: nobody supports 1-2 from an endpoint any more
    local = obs[len(edges_obs):].reshape(N, n, 4)
    assert local[0].tolist() == [[0, 0, 0, 0], [1, 1, 1, 0], [0, 0, 0, 0], [0, 0, 0, 0]]
    assert local[1][1].tolist() == [1, 2, 0.5, 0]
    assert env.observation_space.contains(obs)


def test_graph_mode_with_size_ranges_resizes_the_action_space_at_reset():
    # check_env cannot run here: it samples an action before the reset that changes the size.
    env = gym.make("gnncoord/TeamCoord-v0", observation="graph", num_nodes=(3, 8), num_agents=(1, 4))
    sizes = set()
    for seed in range(12):
        obs, info = env.reset(seed=seed)
        n, N = obs["x"].shape[0], obs["agent_node"].shape[0]
        sizes.add((n, N))
        assert obs in env.observation_space and env.action_space == gym.spaces.MultiDiscrete([n + 1] * N)
        assert info["action_mask"].shape == (N, n + 1)
        obs, *_ = env.step(env.action_space.sample())
        assert obs in env.observation_space
    assert len(sizes) > 3


def test_fixed_size_modes_refuse_size_ranges():
    with pytest.raises(ValueError, match="fixed num_nodes"):
        TeamCoordEnv(observation="positions", num_nodes=(4, 8))
    with pytest.raises(TypeError, match="unknown option"):
        TeamCoordEnv(observation="graph", num_nodez=5)


# ---------------------------------------------------------------------- masks and invalid actions
def test_masks_on_a_hand_made_graph():
    inst = Instance.from_dict({"num_nodes": 4, "edges": [{"u": 0, "v": 1, "cost": 1.0}, {"u": 1, "v": 2, "cost": 1.0},
                                                         {"u": 1, "v": 3, "cost": 1.0}],
                               "starts": [0, 1, 3], "goals": [2, 2, 2]})
    env = TeamCoordEnv(inst)
    _, info = env.reset()
    expected = [[True, True, False, False, True],   # at 0: stay, move to 1, support
                [True, True, True, True, True],     # at 1: every neighbour
                [False, True, False, True, True]]   # at 3: move to 1, stay, support
    assert env.action_masks().dtype == bool
    assert env.action_masks().tolist() == expected and info["action_mask"].tolist() == expected
    _, _, _, _, info = env.step([1, 2, 4])
    after = [[True, True, True, True, True], [False, True, True, False, True], [False, True, False, True, True]]
    assert env.action_masks().tolist() == after and info["action_mask"].tolist() == after


def test_invalid_actions_stay_cost_nothing_and_are_penalised():
    env = TeamCoordEnv(line_instance())
    env.reset()
    _, reward, terminated, truncated, info = env.step([2, 0])  # 0 -> 2 is no edge; agent 1 stays
    assert env.positions.tolist() == [0, 0] and info["invalid"] == 1 and info["team_cost"] == 0.0
    assert reward == pytest.approx(-0.01 - 5.0) and not terminated and not truncated
    strict = TeamCoordEnv(line_instance(), strict=True)
    strict.reset()
    with pytest.raises(InvalidActionError, match="agent 0 at node 0"):
        strict.step([3, 0])


# ---------------------------------------------------------------------- rewards by hand
def test_scripted_episode_rewards_follow_the_spec_formula():
    env = TeamCoordEnv(line_instance(support_cost=0.1))
    env.reset()
    # Each row: actions, then by hand: team cost, CC, RC, reward = 1*r_g + 1*(-cost) + 0.2*(2 CC - 5 RC).
    script = [([1, 1], 2.0, 0, 0, -0.01 - 2.0),                 # both walk 0 -> 1
              ([4, 2], 0.6, 1, 0, -0.01 - 0.6 + 0.2 * 2),       # 0 supports from 1 (pays 0.1), 1 crosses at 0.5
              ([2, 4], 0.6, 1, 0, -0.01 - 0.6 + 0.2 * 2),       # roles swapped, supporter on node 2
              ([3, 3], 2.0, 0, 0, 10.0 - 2.0)]                  # both reach 3: goal bonus, episode ends
    for t, (actions, cost, cc, rc, reward) in enumerate(script):
        _, r, terminated, truncated, info = env.step(actions)
        assert (info["team_cost"], info["cc"], info["rc"], info["invalid"]) == pytest.approx((cost, cc, rc, 0))
        assert r == pytest.approx(reward), t
        assert info["r_g"] == (10.0 if t == 3 else -0.01) and info["r_m"] == pytest.approx(-cost)
        assert info["r_c"] == pytest.approx(2 * cc - 5 * rc)
        assert terminated == (t == 3) and not truncated
    assert info["episode_team_cost"] == pytest.approx(5.2) and info["episode_steps"] == 4 and info["is_success"]
    assert info["episode_return"] == pytest.approx(sum(row[-1] for row in script))


def test_unsupported_crossing_and_custom_reward_options():
    env = TeamCoordEnv(line_instance(support_cost=0.0), w_goal=2.0, w_move=0.5, w_coord=1.0, alpha=3.0,
                       beta=1.0, goal_bonus=20.0, step_penalty=0.1, invalid_penalty=1.0)
    env.reset()
    env.step([1, 1])
    _, r, *_ , info = env.step([2, 2])  # both cross the risky edge with nobody supporting
    assert (info["team_cost"], info["cc"], info["rc"]) == (4.0, 0, 2)
    assert r == pytest.approx(2.0 * -0.1 + 0.5 * -4.0 + 1.0 * (3.0 * 0 - 1.0 * 2))
    _, r, terminated, _, _ = env.step([3, 1])  # agent 1 moves 2 -> 1 (allowed), agent 0 reaches 3
    assert not terminated
    _, r, *_ = env.step([0, 1])  # agent 0: 3 -> 0 is invalid (penalty 1), agent 1 stays
    assert r == pytest.approx(2.0 * -0.1 - 1.0)


def test_episode_truncates_at_max_steps():
    env = TeamCoordEnv(line_instance(), max_steps=3)
    env.reset()
    flags = [env.step([0, 0])[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    assert default_max_steps(line_instance()) == 16 and TeamCoordEnv(line_instance()).max_steps == 16


def test_instance_starting_at_its_goal_terminates_on_the_first_step():
    env = TeamCoordEnv(line_instance(starts=(3, 3), goals=(3, 3)))
    _, info = env.reset()
    assert info["at_goal"]
    _, r, terminated, truncated, info = env.step([3, 3])  # both stay
    assert terminated and not truncated and r == 10.0 and info["episode_team_cost"] == 0.0


# ---------------------------------------------------------------------- exact plans
def test_optimal_plans_replay_to_the_optimum_and_terminate_on_their_last_step():
    rng = np.random.default_rng(11)
    instances = [random_instance(rng) for _ in range(25)]
    instances += [i for i in load_instances(PAPER_GRAPHS) if i.num_agents == 2 and i.num_nodes <= 15]
    for inst in instances:
        result = solve(inst, "jsg")
        env = TeamCoordEnv(inst)
        _, info = env.reset()
        if not result.plan:
            assert info["at_goal"]
            continue
        total = 0.0
        for t, actions in enumerate(result.plan):
            assert info["action_mask"][np.arange(inst.num_agents), actions].all()
            _, _, terminated, truncated, info = env.step(actions)
            total += info["team_cost"]
            assert terminated == (t == len(result.plan) - 1) and not truncated, (inst.name, t)
        assert total == pytest.approx(result.cost, abs=1e-9)
        assert info["episode_team_cost"] == pytest.approx(result.cost, abs=1e-9)


def test_default_max_steps_covers_optimal_plans_up_to_30_nodes():
    rng = np.random.default_rng(2024)
    longest = 0.0
    for n in [*range(2, 31), *rng.integers(3, 31, size=50).tolist()]:
        inst = random_instance(rng, nodes=n, max_agents=2 if n > 12 else 3 if n > 6 else 4)
        steps = solve(inst, "jsg").steps
        assert steps <= default_max_steps(inst), (inst.num_nodes, inst.num_agents, steps)
        longest = max(longest, steps / inst.num_nodes)
    for inst in load_instances(PAPER_GRAPHS):
        if inst.num_agents == 2:
            assert solve(inst, "jsg").steps <= default_max_steps(inst), inst.name
    assert longest < 4


# ---------------------------------------------------------------------- seeding
def test_seeded_resets_reproduce():
    env = TeamCoordEnv(observation="graph", num_nodes=(4, 9), num_agents=(1, 3), density=["sparse", "dense"])
    first, _ = env.reset(seed=7)
    inst_a, then = env.instance, env.reset()[0]
    again, _ = env.reset(seed=7)
    assert env.instance == inst_a and all(np.array_equal(first[k], again[k]) for k in first)
    after_again, _ = env.reset()
    assert all(np.array_equal(then[k], after_again[k]) for k in then)
    other = TeamCoordEnv(observation="graph", num_nodes=(4, 9), num_agents=(1, 3), density=["sparse", "dense"])
    other.reset(seed=7)
    assert other.instance == inst_a
    drawn = set()
    for s in range(5):
        env.reset(seed=s)
        drawn.add(env.instance)
    assert len(drawn) > 1

    b1, b2 = BatchedTeamCoordEnv(4, num_nodes=(3, 7), seed=1), BatchedTeamCoordEnv(4, num_nodes=(3, 7), seed=5)
    b1.reset()
    b2.reset(seed=1)
    assert b1.instances == b2.instances
    b2.reset()
    assert b1.instances != b2.instances


# ---------------------------------------------------------------------- batched env
def test_joint_step_batched_matches_joint_step():
    rng = np.random.default_rng(5)
    env = BatchedTeamCoordEnv(12, num_nodes=(2, 9), num_agents=(1, 4), support="any", support_cost=0.3, seed=3)
    env.reset()
    for _ in range(30):
        env.positions = np.where(env.agent_valid, rng.integers(0, env.num_nodes[:, None], size=env.positions.shape), 0)
        actions = rng.integers(0, env.num_nodes[:, None] + 1, size=env.positions.shape)
        actions = np.where(rng.random(actions.shape) < 0.2, rng.integers(-1, env.V + 2, size=actions.shape), actions)
        out = joint_step_batched(env.positions, actions, num_nodes=env.num_nodes, tables=env.edge_tables,
                                 graph_of_row=np.arange(env.num_envs), support_cost=env.support_cost,
                                 agent_valid=env.agent_valid)
        for b, inst in enumerate(env.instances):
            N = inst.num_agents
            ref = joint_step(inst, env.positions[b, :N], actions[b, :N])
            assert np.array_equal(out.next_positions[b, :N], ref.next_positions)
            assert np.array_equal(out.agent_costs[b, :N], ref.agent_costs) and not out.agent_costs[b, N:].any()
            assert out.cc[b] == ref.cc and out.rc[b] == ref.rc
            assert np.array_equal(out.invalid[b, :N], ref.invalid) and not out.invalid[b, N:].any()


def test_batched_env_matches_single_envs_step_by_step():
    rng = np.random.default_rng(0)
    options = dict(num_nodes=(2, 8), num_agents=(1, 3), density=["sparse", "moderate", "dense"],
                   support=["endpoints", "any"], support_cost=(0.0, 0.3), common_endpoints=[True, False])
    batched = BatchedTeamCoordEnv(16, seed=42, **options)
    obs, info = batched.reset(seed=42)
    singles = []
    for b in range(batched.num_envs):
        singles.append(TeamCoordEnv(batched.instances[b], "graph"))
        singles[b].reset()
    episodes_done = 0
    for _ in range(120):
        mask = info["action_mask"]
        actions = masked_random_actions(mask, rng, invalid_rate=0.05)
        starting = list(batched.instances)
        obs, reward, terminated, truncated, info = batched.step(actions)
        for b, env in enumerate(singles):
            assert env.instance is starting[b]
            N, n = env.instance.num_agents, env.instance.num_nodes
            s_obs, s_reward, s_term, s_trunc, s_info = env.step(actions[b, :N])
            assert s_reward == reward[b] and s_term == terminated[b] and s_trunc == truncated[b]
            for key in ("team_cost", "cc", "rc", "invalid", "r_g", "r_m", "r_c"):
                assert s_info[key] == info[key][b], key
            if s_term or s_trunc:
                episodes_done += 1
                assert s_info["episode_team_cost"] == info["episode_team_cost"][b]
                assert s_info["episode_return"] == info["episode_return"][b]
                assert s_info["episode_steps"] == info["episode_steps"][b]
                singles[b] = env = TeamCoordEnv(batched.instances[b], "graph")  # the slot's fresh instance
                s_obs, s_info = env.reset()
                N, n = env.instance.num_agents, env.instance.num_nodes
            else:
                assert np.isnan(info["episode_team_cost"][b])
            assert np.array_equal(info["action_mask"][b, :N, : n + 1], s_info["action_mask"])
            assert not info["action_mask"][b, N:].any() and not info["action_mask"][b, :, n + 1:].any()
            lo, hi = obs["ptr"][b], obs["ptr"][b + 1]
            assert np.array_equal(obs["x"][lo:hi], s_obs["x"])
            assert np.array_equal(obs["agent_node"][obs["agent_batch"] == b] - lo, s_obs["agent_node"])
    assert episodes_done >= 16


def test_batched_graph_obs_equals_pyg_batching_of_single_obs():
    torch_geometric = pytest.importorskip("torch_geometric")
    batched = BatchedTeamCoordEnv(5, num_nodes=(3, 7), num_agents=(1, 3), support="neighbors", seed=9)
    obs, info = batched.reset()
    obs, *_ = batched.step(masked_random_actions(info["action_mask"], np.random.default_rng(1)))
    singles = []
    for b, inst in enumerate(batched.instances):
        env = TeamCoordEnv(inst, "graph")
        env.reset()
        env.positions = obs["positions"][b, : inst.num_agents].copy()
        singles.append(to_pyg(env._observation()))
    reference = torch_geometric.data.Batch.from_data_list(singles)
    data = to_pyg(obs)
    for key in ("x", "edge_index", "edge_attr", "support_index", "agent_node", "goal_node", "batch", "ptr"):
        assert (data[key] == reference[key]).all(), key


def test_batched_env_auto_resets_and_reports_episodes():
    batched = BatchedTeamCoordEnv(8, instance=line_instance(), max_steps=5, seed=0)
    obs, info = batched.reset()
    for _ in range(5):
        obs, reward, terminated, truncated, info = batched.step(np.zeros((8, 2), dtype=np.int64))
    assert truncated.all() and not terminated.any()
    assert (info["episode_steps"] == 5).all() and (info["episode_team_cost"] == 0).all()
    assert (obs["positions"] == 0).all() and (batched.steps == 0).all()
    assert obs["edge_index"].flags.writeable is False and obs["x"].flags.writeable


# ---------------------------------------------------------------------- interoperability
def test_maskable_ppo_learns_a_few_hundred_steps():
    sb3_contrib = pytest.importorskip("sb3_contrib")
    env = gym.make("gnncoord/TeamCoord-v0", instance=line_instance(), observation="positions")
    model = sb3_contrib.MaskablePPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=2, seed=0,
                                    policy_kwargs={"net_arch": [32]}, device="cpu")
    model.learn(total_timesteps=256)
    obs, _ = env.reset(seed=0)
    mask = env.unwrapped.action_masks()
    action, _ = model.predict(obs, action_masks=mask, deterministic=True)
    assert mask[np.arange(2), action].all()


def test_render_rgb_array():
    env = TeamCoordEnv(line_instance(), render_mode="rgb_array")
    env.reset()
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert TeamCoordEnv(line_instance()).render() is None


def test_batched_env_grows_its_padding_without_disturbing_running_episodes():
    batched = BatchedTeamCoordEnv(2, instance=line_instance(), seed=0)
    batched.reset()
    batched.step(np.array([[1, 1], [1, 1]]))
    big = generate(None, 4, num_nodes=9, num_agents=3, density="dense")
    batched._write_slot(0, big)  # what an auto-reset does when a larger instance is drawn
    batched._static = None
    assert batched.A == 3 and batched.V == 9 and batched.positions[1].tolist() == [1, 1, 0]
    actions = np.array([[big.num_nodes, 0, 0], [4, 2, 0]])
    _, reward, _, _, info = batched.step(actions)
    ref = joint_step(line_instance(), np.array([1, 1]), np.array([4, 2]))
    assert info["team_cost"][1] == ref.team_cost and info["cc"][1] == 1 and batched.positions[1, :2].tolist() == [1, 2]
    assert info["team_cost"][0] == big.support_cost  # only agent 0 acts: it supports


def test_instances_list_is_sampled_at_each_reset():
    pool = [generate(None, s, num_nodes=6, num_agents=2) for s in range(3)]
    env = TeamCoordEnv(instances=pool, observation="full")
    seen = set()
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        assert obs in env.observation_space
        seen.add(pool.index(env.instance))
    assert seen == {0, 1, 2}
    with pytest.raises(ValueError, match="fixed instances"):
        TeamCoordEnv(instances=pool, num_nodes=5)


def test_reset_can_play_a_given_instance():
    env = TeamCoordEnv(observation="graph", num_nodes=5, num_agents=2)
    big = generate(None, 1, num_nodes=8, num_agents=3)
    obs, _ = env.reset(seed=0, options={"instance": big})
    assert env.instance is big and obs["x"].shape == (8, 3)
    assert env.action_space == gym.spaces.MultiDiscrete([9] * 3) and env.max_steps == 32
    obs, _ = env.reset(seed=0)
    assert obs["x"].shape == (5, 3) and env.action_space == gym.spaces.MultiDiscrete([6] * 2)
    with pytest.raises(ValueError, match="needs 5 and 2"):
        TeamCoordEnv(observation="positions", num_nodes=5, num_agents=2).reset(options={"instance": big})


def test_reset_can_start_the_team_elsewhere():
    inst = generate(num_nodes=6, num_agents=2, density="dense", seed=3)
    env = TeamCoordEnv(inst, "positions")
    goals = list(inst.goals)
    obs, info = env.reset(options={"positions": goals})
    assert env.positions.tolist() == goals and info["at_goal"]
    assert obs.reshape(2, 6).argmax(1).tolist() == goals
    assert np.array_equal(info["action_mask"], action_mask(inst, np.array(goals)))
    stay = np.array(goals)
    _, reward, terminated, _, step_info = env.step(stay)
    assert terminated and step_info["is_success"] and step_info["episode_steps"] == 1
    assert env.reset()[1]["at_goal"] == (tuple(inst.starts) == tuple(inst.goals))  # next reset: the starts again
    assert env.positions.tolist() == list(inst.starts)
    for bad in ([0], [0, 6], [-1, 0]):
        with pytest.raises(ValueError, match="options\\['positions'\\]"):
            env.reset(options={"positions": bad})


def test_a_mixture_draws_each_component_by_weight_and_repeats_for_a_seed():
    from gnncoord.envs import MixtureSampler

    small = {"num_nodes": (5, 8), "num_agents": 2}
    large = {"num_nodes": (40, 50), "num_agents": (6, 8), "family": "roadmap"}
    sampler = MixtureSampler([(0.25, small), (0.75, large)])
    sizes = [sampler.sample(np.random.default_rng(seed)).num_nodes for seed in range(400)]
    drawn_large = sum(n >= 40 for n in sizes)
    assert all(5 <= n <= 8 or 40 <= n <= 50 for n in sizes)
    assert 0.65 * 400 < drawn_large < 0.85 * 400
    assert (sampler.max_nodes, sampler.max_agents, sampler.fixed_size) == (50, 8, False)
    again = MixtureSampler([(1, small), (3, large)])  # weights need not sum to 1
    assert [again.sample(np.random.default_rng(seed)).num_nodes for seed in range(400)] == sizes


def test_the_batched_env_takes_a_mixture_and_refuses_one_beside_other_options():
    env = BatchedTeamCoordEnv(16, seed=3, mixture=[(0.5, {"num_nodes": 6, "num_agents": 2}),
                                                   (0.5, {"num_nodes": 30, "num_agents": 5})])
    env.reset()
    assert {inst.num_nodes for inst in env.instances} == {6, 30}
    assert env.num_agents.max() == 5
    with pytest.raises(ValueError, match="mixture"):
        BatchedTeamCoordEnv(4, mixture=[(1.0, {"num_nodes": 6})], num_agents=2)
    with pytest.raises(ValueError, match="weight"):
        BatchedTeamCoordEnv(4, mixture=[(0.0, {"num_nodes": 6})])
