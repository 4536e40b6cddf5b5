"""SPEC section 2's MDP as a gymnasium environment: single-EG (fixed instance) or multi-EG.

Observation modes (``observation=``):

- ``"positions"``: ``Box(0, 1, (N * n,), float32)``, agent-major one-hot: entry ``k * n + v`` is 1
  when agent ``k`` stands on node ``v`` (the seed's single-EG state).
- ``"full"``: one flat ``Box(float32)`` of ``2 N n + n^2 + n^3 + 1`` entries, in this order:
  positions one-hot (``N n``), goals one-hot (``N n``), SPEC's ``ADJ`` (``n x n``, row-major,
  :data:`gnncoord.instance.NO_EDGE` = -1 where no edge), ``SUP`` (``n x n x n``, ``SUP[i, j, k]``
  at ``i n^2 + j n + k``, -1 where no edge) and ``support_cost``. SPEC lists positions, ADJ and
  SUP; goals and ``c'`` are added because a multi-EG policy cannot know them otherwise. Needs a
  fixed ``n`` and ``N``; flat rather than a Dict so that off-the-shelf MLP policies take it.
- ``"edges"``: the same information as ``full`` with per-edge support lists instead of the dense
  SUP tensor (issue 18's encoding hypothesis): ``2 N n + P (3 + n) + 1`` entries, ``P = n (n - 1) / 2``
  node pairs ``i < j`` in row-major order. Positions and goals one-hot as in ``full``; per pair,
  ``[edge present (0/1), nominal cost, supported cost]`` (the costs 0 where no edge, the supported
  cost the nominal one on a safe edge), then per pair an ``n``-entry multi-hot of its support nodes;
  last ``support_cost``. An undirected edge appears once, not twice as in ADJ, and each support node
  once, not as a copy of the whole ADJ per supporter as in SUP (``n = 10``: 626 entries against 1,141).
- ``"local"``: ``edges`` followed by an egocentric view, ``4 N n`` more entries: for agent ``k`` and
  node ``j``, ``[edge p_k-j present, its nominal cost, its reduced cost, a teammate stands on one of
  its support nodes now]`` (``j``-major within ``k``). The MLP then need not index ADJ by its own
  one-hot position to see what each of its moves costs, the lookup a GNN gets from its edges.
- ``"graph"``: a dict of arrays described in :mod:`gnncoord.envs.graph`, any ``n`` and ``N``;
  :func:`gnncoord.envs.to_pyg` turns it into a ``torch_geometric`` ``Data``. With size ranges
  (``num_nodes=(5, 10)``...) the action space is rebuilt at every reset, since its size is ``n + 1``.

Episodes: truncated after ``max_steps`` joint steps (default :func:`default_max_steps` =
``4 * n`` of the episode's instance); terminated on the step that ends with every agent on its
goal, which earns ``r_g = +goal_bonus``. An instance whose starts already are its goals is not
ended by ``reset`` (gymnasium cannot end an episode there): its first step that ends on the goals,
staying is enough, terminates with the bonus; ``info["at_goal"]`` at reset flags the case.

Per-step ``info``: ``team_cost``, ``cc``, ``rc``, ``invalid`` (number of invalid actions),
``r_g``, ``r_m``, ``r_c`` (unweighted components), ``action_mask`` (of the new state) and
``at_goal``; on the last step of an episode also ``episode_team_cost``, ``episode_return``
(undiscounted), ``episode_steps`` and ``is_success`` (the team reached its goals).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..dynamics import InvalidActionError, action_mask, default_max_steps, joint_step
from ..generator import GeneratorConfig
from ..instance import MAX_DENSE_NODES, Instance
from ..reward import RewardConfig
from .graph import GraphObservationSpace, graph_observation, graph_static
from .sampling import InstanceSampler, MixtureSampler, is_generator_option, make_sampler

OBSERVATIONS = ("positions", "full", "edges", "local", "graph")
#: Largest ``n`` of the ``full`` observation (``n^3`` SUP entries: 4 MB of float32 at 100 nodes,
#: copied every step); ``positions`` and ``graph`` are O(N n) and O(n + m) and have no such limit.
FULL_MAX_NODES = MAX_DENSE_NODES
DENSE_OBSERVATIONS = ("full", "edges", "local")
_REWARD_FIELDS = {f.name for f in fields(RewardConfig)}


def split_options(options: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split env keywords into ``RewardConfig`` fields and generator options; reject the rest."""
    reward = {k: v for k, v in options.items() if k in _REWARD_FIELDS}
    generator = {k: v for k, v in options.items() if k not in _REWARD_FIELDS}
    unknown = sorted(k for k in generator if not is_generator_option(k) and k != "mixture")
    if unknown:
        raise TypeError(f"unknown option(s) {', '.join(unknown)}: not a reward weight nor a generator option")
    return reward, generator


def reward_and_sampler(options: dict[str, Any], reward: RewardConfig | None, instance, instances,
                       generator) -> tuple[RewardConfig, InstanceSampler | MixtureSampler]:
    """The reward and the instance source of an env from its keywords (shared by both envs)."""
    reward_options, generator_options = split_options(options)
    if reward is not None and reward_options:
        raise ValueError(f"give reward=RewardConfig(...) or reward options {sorted(reward_options)}, not both")
    return reward or RewardConfig(**reward_options), make_sampler(instance, instances, generator,
                                                                  **generator_options)


class EpisodeTables:
    """Per-instance arrays every step needs, built once per episode instance (not per step)."""

    def __init__(self, inst: Instance, max_steps: int | None):
        n, N = inst.num_nodes, inst.num_agents
        self.instance = inst
        self.starts = np.array(inst.starts, dtype=np.int64)
        self.goals = np.array(inst.goals, dtype=np.int64)
        self.max_steps = default_max_steps(inst) if max_steps is None else int(max_steps)
        self.one_hot_offsets = np.arange(N, dtype=np.int64) * n
        self._full_static: np.ndarray | None = None
        self._edges_static: np.ndarray | None = None
        self._pair_tables: tuple[np.ndarray, np.ndarray] | None = None
        self._graph_static = None

    def mask(self, positions: np.ndarray) -> np.ndarray:
        """``(N, n + 1)`` masks of agents at ``positions`` (neighbours from the CSR, stay, support)."""
        return action_mask(self.instance, positions)

    def _flat(self, *graph_parts: np.ndarray) -> np.ndarray:
        """A flat observation with no agent placed: room for the positions, the goals one-hot, the
        graph parts, then ``support_cost``."""
        inst = self.instance
        size = inst.num_agents * inst.num_nodes
        goals = np.zeros(size, dtype=np.float32)
        goals[self.one_hot_offsets + self.goals] = 1.0
        return np.concatenate([np.zeros(size, dtype=np.float32), goals,
                               *(part.ravel().astype(np.float32) for part in graph_parts),
                               np.array([inst.support_cost], dtype=np.float32)])

    @property
    def full_static(self) -> np.ndarray:
        """The ``full`` observation with no agent placed (goals, ADJ, SUP, support cost filled in)."""
        if self._full_static is None:
            inst = self.instance
            self._full_static = self._flat(inst.adjacency_matrix(), inst.support_tensor())
        return self._full_static

    @property
    def edges_static(self) -> np.ndarray:
        """The ``edges`` observation with no agent placed (goals, per-pair costs and support lists)."""
        if self._edges_static is None:
            rows, supports = self.pair_tables
            upper = np.triu_indices(self.instance.num_nodes, 1)  # the pairs i < j, row-major
            self._edges_static = self._flat(rows[upper], supports[upper])
        return self._edges_static

    @property
    def pair_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """``(n, n, 3)`` [present, cost, reduced cost] per node pair (zeros where no edge) and
        ``(n, n, n)`` bool, True at ``[u, v, z]`` where node ``z`` supports edge ``u-v`` (both orders)."""
        if self._pair_tables is None:
            inst = self.instance
            n = inst.num_nodes
            rows = np.zeros((n, n, 3), dtype=np.float32)
            per_edge = np.stack([np.ones(inst.num_edges), inst.edge_cost, inst.edge_reduced_cost], axis=1)
            rows[inst.edge_u, inst.edge_v] = rows[inst.edge_v, inst.edge_u] = per_edge
            supports = np.zeros((n, n, n), dtype=bool)
            e, z = inst.support_index
            supports[inst.edge_u[e], inst.edge_v[e], z] = supports[inst.edge_v[e], inst.edge_u[e], z] = True
            self._pair_tables = (rows, supports)
        return self._pair_tables

    def local_view(self, positions: np.ndarray) -> np.ndarray:
        """The ``local`` observation's egocentric ``(N, n, 4)`` block at ``positions``."""
        rows, supports = self.pair_tables
        # [k, j, m]: agent m stands on a support node of agent k's move to j; an agent never supports itself
        supported = supports[positions][:, :, positions] & ~np.eye(len(positions), dtype=bool)[:, None, :]
        return np.concatenate([rows[positions], supported.any(axis=-1, keepdims=True)], axis=-1, dtype=np.float32)

    @property
    def graph(self):
        if self._graph_static is None:
            self._graph_static = graph_static(self.instance)
        return self._graph_static


class TeamCoordEnv(gym.Env):
    """Team coordination on a graph with risky edges; see the module docstring for the contract.

    Give ``instance`` (single-EG), ``instances`` (a list sampled at each reset), or generator
    options (``num_nodes``, ``num_agents``, ``density``, ... as values, ``(low, high)`` ranges or
    lists) for a fresh random EG at every reset. Reward options are :class:`RewardConfig`'s
    fields (``w_goal``, ``w_move``, ``w_coord``, ``goal_bonus``, ``step_penalty``, ``alpha``,
    ``beta``, ``invalid_penalty``, ``gamma``), or pass a whole ``reward=RewardConfig(...)``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, instance: Instance | None = None, observation: str = "positions", *,
                 instances: Sequence[Instance] | None = None, generator: GeneratorConfig | None = None,
                 max_steps: int | None = None, reward: RewardConfig | None = None, strict: bool = False,
                 render_mode: str | None = None, **options: Any):
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {', '.join(OBSERVATIONS)}, got {observation!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.reward_config, self.sampler = reward_and_sampler(options, reward, instance, instances, generator)
        if observation != "graph" and not self.sampler.fixed_size:
            raise ValueError(f"observation {observation!r} needs a fixed num_nodes and num_agents; "
                             "use observation='graph' for size ranges")
        if observation in DENSE_OBSERVATIONS and self.sampler.max_nodes > FULL_MAX_NODES:
            raise ValueError(f"observation {observation!r} (dense) is limited to {FULL_MAX_NODES} nodes, "
                             f"got instances of up to {self.sampler.max_nodes}; use observation='graph' (sparse)")
        self.observation_mode = observation
        self.max_steps_option = max_steps
        self.strict = strict
        self.render_mode = render_mode

        self._tables: EpisodeTables | None = None
        self._fixed_tables = EpisodeTables(instance, max_steps) if instance is not None else None
        # A list's instances recur, so their tables are kept; generated ones are new every time.
        self._pool_tables: dict[int, EpisodeTables] | None = {} if instances is not None else None
        # Spaces need a size before the first reset; a throwaway draw gives it without touching np_random.
        first = instance if instance is not None else self.sampler.sample(np.random.default_rng(0))
        self._first_instance = first
        self._set_spaces(first.num_nodes, first.num_agents)
        self.positions = np.array(first.starts, dtype=np.int64)

    # ------------------------------------------------------------------ spaces
    def _set_spaces(self, n: int, N: int) -> None:
        self.action_space = spaces.MultiDiscrete(np.full(N, n + 1, dtype=np.int64))
        if self.observation_mode == "positions":
            self.observation_space = spaces.Box(0.0, 1.0, (N * n,), dtype=np.float32)
        elif self.observation_mode == "full":
            size = 2 * N * n + n * n + n**3 + 1
            high = np.full(size, self.sampler.max_cost, dtype=np.float32)
            high[: 2 * N * n] = 1.0
            low = np.full(size, -1.0, dtype=np.float32)
            low[: 2 * N * n] = 0.0
            low[-1] = 0.0
            self.observation_space = spaces.Box(low, high, dtype=np.float32)
        elif self.observation_mode in ("edges", "local"):
            pairs = n * (n - 1) // 2
            size = 2 * N * n + pairs * (3 + n) + 1
            high = np.full(size, self.sampler.max_cost, dtype=np.float32)
            high[: 2 * N * n] = 1.0
            high[2 * N * n + 3 * pairs: -1] = 1.0
            if self.observation_mode == "local":
                local = np.full((N, n, 4), self.sampler.max_cost, dtype=np.float32)
                local[..., [0, 3]] = 1.0
                high = np.concatenate([high, local.ravel()])
                size = len(high)
            self.observation_space = spaces.Box(np.zeros(size, dtype=np.float32), high, dtype=np.float32)
        elif not hasattr(self, "observation_space") or not isinstance(self.observation_space, GraphObservationSpace):
            self.observation_space = GraphObservationSpace(self.sampler, self.sampler.max_cost)

    # ------------------------------------------------------------------ properties
    @property
    def instance(self) -> Instance:
        """The current episode's instance."""
        return self._tables.instance if self._tables else self._first_instance

    @property
    def max_steps(self) -> int:
        """The current episode's truncation horizon."""
        if self._tables:
            return self._tables.max_steps
        return default_max_steps(self.instance) if self.max_steps_option is None else self.max_steps_option

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``options={"instance": inst}`` plays ``inst`` instead of drawing one
        (for evaluation on a fixed set; outside ``graph`` mode it must have the env's ``n`` and ``N``,
        and its costs should lie within the observation space's bound, set from the env's source).
        ``options={"positions": [v_0, ...]}`` starts the team there instead of on the starts
        (exploring starts; the goals and the step budget are unchanged)."""
        super().reset(seed=seed)
        chosen = (options or {}).get("instance")
        if chosen is not None:
            n, N = self.instance.num_nodes, self.instance.num_agents
            if (chosen.num_nodes, chosen.num_agents) != (n, N) and self.observation_mode != "graph":
                raise ValueError(f"options['instance'] has {chosen.num_nodes} nodes and {chosen.num_agents} "
                                 f"agents; this {self.observation_mode!r} env needs {n} and {N}")
            if self.observation_mode in DENSE_OBSERVATIONS and chosen.num_nodes > FULL_MAX_NODES:
                raise ValueError(f"observation {self.observation_mode!r} is limited to {FULL_MAX_NODES} nodes, "
                                 f"options['instance'] has {chosen.num_nodes}")
            if self._tables is not None and self._tables.instance is chosen:
                tables = self._tables  # replaying the current instance (exploring starts): keep its built views
            else:
                tables = EpisodeTables(chosen, self.max_steps_option)
        elif self._fixed_tables is not None:
            tables = self._fixed_tables
        else:
            inst = self.sampler.sample(self.np_random)
            tables = self._pool_tables.get(id(inst)) if self._pool_tables is not None else None
            if tables is None:
                tables = EpisodeTables(inst, self.max_steps_option)
                if self._pool_tables is not None:
                    self._pool_tables[id(inst)] = tables
        n, N = tables.instance.num_nodes, tables.instance.num_agents
        if self.action_space.shape != (N,) or int(self.action_space.nvec[0]) != n + 1:
            self._set_spaces(n, N)
        self._tables = tables
        self.positions = tables.starts.copy()
        start = (options or {}).get("positions")
        if start is not None:
            start = np.asarray(start, dtype=np.int64)
            if start.shape != self.positions.shape or start.min() < 0 or start.max() >= n:
                raise ValueError(f"options['positions'] must be {N} node indices in 0..{n - 1}, got {start.tolist()}")
            self.positions = start.copy()
        self.steps = 0
        self.episode_team_cost = 0.0
        self.episode_return = 0.0
        self._mask = tables.mask(self.positions)
        return self._observation(), {"action_mask": self._mask.copy(),
                                     "at_goal": bool(np.array_equal(self.positions, tables.goals))}

    def step(self, action):
        tables = self._tables
        if tables is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(action, dtype=np.int64)
        if actions.shape != self.positions.shape:
            raise ValueError(f"action must have shape {self.positions.shape}, got {actions.shape}")
        out = joint_step(tables.instance, self.positions, actions)
        invalid = int(out.invalid.sum())
        if invalid and self.strict:
            k = int(np.flatnonzero(out.invalid)[0])
            raise InvalidActionError(f"agent {k} at node {self.positions[k]} cannot take action {actions[k]} "
                                     f"(allowed: {np.flatnonzero(self._mask[k]).tolist()})")
        self.positions = out.next_positions
        self.steps += 1
        team_cost, cc, rc = float(out.team_cost), int(out.cc), int(out.rc)
        at_goal = bool((self.positions == tables.goals).all())
        cfg = self.reward_config
        r_g, r_m, r_c = cfg.components(team_cost, cc, rc, at_goal)
        reward = float(cfg.reward(team_cost, cc, rc, at_goal, invalid))
        self.episode_team_cost += team_cost
        self.episode_return += reward
        truncated = not at_goal and self.steps >= tables.max_steps
        self._mask = tables.mask(self.positions)
        info = {"team_cost": team_cost, "cc": cc, "rc": rc, "invalid": invalid,
                "r_g": float(r_g), "r_m": float(r_m), "r_c": float(r_c),
                "action_mask": self._mask.copy(), "at_goal": at_goal}
        if at_goal or truncated:
            info.update(episode_team_cost=self.episode_team_cost, episode_return=self.episode_return,
                        episode_steps=self.steps, is_success=at_goal)
        return self._observation(), reward, at_goal, truncated, info

    def action_masks(self) -> np.ndarray:
        """``(N, n + 1)`` bool, True = allowed (sb3-contrib's ``MaskablePPO`` convention)."""
        if self._tables is None:
            raise RuntimeError("call reset() before action_masks()")
        return self._mask.copy()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        # imported on use: matplotlib loads only for figures
        from ..render import render_rgb

        return render_rgb(self.instance, self.positions)

    # ------------------------------------------------------------------ observations
    def _observation(self):
        tables, pos = self._tables, self.positions
        if self.observation_mode == "graph":
            return graph_observation(tables.graph, pos, tables.instance.num_nodes)
        if self.observation_mode == "positions":
            obs = np.zeros(len(tables.one_hot_offsets) * tables.instance.num_nodes, dtype=np.float32)
        else:
            obs = (tables.full_static if self.observation_mode == "full" else tables.edges_static).copy()
        obs[tables.one_hot_offsets + pos] = 1.0
        if self.observation_mode == "local":
            return np.concatenate([obs, tables.local_view(pos).ravel()])
        return obs
