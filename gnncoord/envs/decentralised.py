"""A PettingZoo parallel environment of SPEC section 9: every agent observes its own view, the team shares a reward.

Each agent's observation is its :class:`~gnncoord.solvers.views.LocalProblem` at the current joint step, as the graph
observation of :mod:`gnncoord.envs.graph` (its view as an instance: the teammates standing in it, those in
message range heading to their waypoints) plus ``nodes`` (the EG node of every local node), ``me`` (its own
local index), ``informed`` (which local teammates are in message range) and ``idle`` (the joint steps it has
stood still, its memory). Those are the messages of the first round of :mod:`gnncoord.solvers.decentralised`;
a method that wants further rounds exchanges them itself before it acts.

Actions are SPEC's, in the EG's encoding (node ids, ``n`` = support), one ``Discrete(n + 1)`` per agent,
with ``infos[agent]["action_mask"]`` (int8, 1 = allowed: what ``Discrete.sample(mask=...)`` takes). Every
agent receives the team's SPEC reward (section 2), so a cooperative learner sees the team objective;
``infos`` carry ``team_cost``, ``cc`` and ``rc`` of the step. An episode ends for everyone at once:
terminated when the team is home, truncated at ``max_steps``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..dynamics import action_mask, default_max_steps, joint_step
from ..instance import Instance
from ..reward import RewardConfig
from ..solvers.decentralised import Comms, local_problems
from ..solvers.views import Compass, LocalProblem
from .graph import GRAPH_KEYS, GraphObservationSpace, graph_observation, graph_static

VIEW_KEYS = (*GRAPH_KEYS, "nodes", "me", "informed", "idle")


class ViewObservationSpace(spaces.Space):
    """One agent's view observations (:data:`VIEW_KEYS`): a graph observation of its local instance and how the
    local problem maps to the EG; ``contains`` checks keys, dtypes, shapes and indices."""

    def __init__(self, num_nodes: int, max_cost: float, seed=None):
        super().__init__(shape=None, dtype=None, seed=seed)
        self.num_nodes, self.max_cost = int(num_nodes), float(max_cost)
        self._graph = GraphObservationSpace(None, max_cost)

    @property
    def is_np_flattenable(self) -> bool:
        return False

    def contains(self, x) -> bool:
        if not isinstance(x, dict) or set(x) != set(VIEW_KEYS):
            return False
        graph = {k: x[k] for k in GRAPH_KEYS}
        nodes, me, informed, idle = x["nodes"], x["me"], x["informed"], x["idle"]
        try:
            team = len(graph["agent_node"])
            return bool(self._graph.contains(graph) and nodes.dtype == np.int64
                        and nodes.shape == (len(graph["x"]),) and np.all(np.diff(nodes) > 0)
                        and nodes.min() >= 0 and nodes.max() < self.num_nodes
                        and me.shape == (1,) and 0 <= int(me[0]) < team
                        and informed.dtype == bool and informed.shape == (team,) and idle.shape == (1,)
                        and int(idle[0]) >= 0)
        except (AttributeError, TypeError, IndexError, ValueError):
            return False

    def sample(self, mask=None, probability=None):
        raise NotImplementedError("a view depends on the instance and the team's positions: reset the env")

    def __repr__(self) -> str:
        return f"ViewObservationSpace(num_nodes={self.num_nodes})"

    def __eq__(self, other) -> bool:
        return isinstance(other, ViewObservationSpace) and (other.num_nodes, other.max_cost) == \
            (self.num_nodes, self.max_cost)


class DecentralisedTeamCoordEnv(ParallelEnv):
    """The team of ``instance`` as PettingZoo agents ``agent_0 .. agent_{N-1}``, each seeing its view at
    ``view_radius`` hops, teammates within ``message_hops`` informed (0: no limit; SPEC section 9)."""

    metadata = {"name": "gnncoord_decentralised_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, instance: Instance, *, view_radius: int = 2, message_hops: int = 2,
                 max_steps: int | None = None, reward: RewardConfig | None = None):
        self.comms = Comms(view_radius, message_hops)  # a ValueError (SolverInputError) on a bad value
        isolated = [a for a, s in enumerate(instance.starts) if np.diff(instance.csr[0])[s] == 0]
        if isolated:  # its view would be a single node, which no instance (and no graph observation) can be
            raise ValueError(f"agent_{isolated[0]} stands on isolated node {instance.starts[isolated[0]]}: it has no "
                             "view to observe (it can only stay; leave it out of the team)")
        self.instance = instance
        self.view_radius, self.message_hops = self.comms.radius, self.comms.message_hops
        self.max_steps = default_max_steps(instance) if max_steps is None else int(max_steps)
        self.reward_config = reward or RewardConfig()
        self.possible_agents = [f"agent_{i}" for i in range(instance.num_agents)]
        self.agents: list[str] = []
        n = instance.num_nodes
        max_cost = float(max(instance.edge_cost.max(initial=0.0), instance.support_cost, 1.0))
        self._observation_space = ViewObservationSpace(n, max_cost)
        self._action_space = spaces.Discrete(n + 1)
        self._compass = Compass.of(instance)
        self.positions = np.asarray(instance.starts, dtype=np.int64)
        self.idle = np.zeros(instance.num_agents, dtype=np.int64)
        self.steps = 0

    def observation_space(self, agent: str) -> ViewObservationSpace:
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._action_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._action_space.seed(seed)  # the only randomness here: sampled actions
        self.agents = list(self.possible_agents)
        self.positions = np.asarray(self.instance.starts, dtype=np.int64)
        self.idle = np.zeros(self.instance.num_agents, dtype=np.int64)
        self.steps = 0
        return self._observations(), self._infos({})

    def step(self, actions: dict[str, int]):
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions: no action for {', '.join(missing)}")
        joint = np.array([int(actions[a]) for a in self.possible_agents], dtype=np.int64)
        out = joint_step(self.instance, self.positions, joint)
        if out.invalid.any():
            k = int(np.flatnonzero(out.invalid)[0])
            raise ValueError(f"agent_{k} at node {self.positions[k]} cannot take action {joint[k]} "
                             f"(allowed: {np.flatnonzero(action_mask(self.instance, self.positions)[k]).tolist()})")
        self.idle = np.where(out.next_positions == self.positions, self.idle + 1, 0)
        self.positions = out.next_positions
        self.steps += 1
        team_cost, cc, rc = float(out.team_cost), int(out.cc), int(out.rc)
        home = bool(np.array_equal(self.positions, self.instance.goals))
        reward = float(self.reward_config.reward(team_cost, cc, rc, home))
        truncated = not home and self.steps >= self.max_steps
        agents = self.agents
        observations = self._observations()
        infos = self._infos({"team_cost": team_cost, "cc": cc, "rc": rc, "at_goal": home})
        rewards = {a: reward for a in agents}
        terminations = {a: home for a in agents}
        truncations = {a: truncated for a in agents}
        if home or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def local_problems(self) -> list[LocalProblem]:
        """Every agent's :class:`~gnncoord.solvers.views.LocalProblem` at the current joint step."""
        return local_problems(self.instance, self.positions, self.comms, self.idle,
                              list(range(self.instance.num_agents)), self._compass)

    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        out = {}
        for name, p in zip(self.possible_agents, self.local_problems()):
            obs = graph_observation(graph_static(p.instance), p.positions, p.instance.num_nodes)
            obs.update(nodes=p.nodes.astype(np.int64), me=np.array([p.me], dtype=np.int64),
                       informed=p.informed.astype(bool), idle=np.array([p.idle], dtype=np.int64))
            out[name] = obs
        return out

    def _infos(self, shared: dict[str, Any]) -> dict[str, dict[str, Any]]:
        mask = action_mask(self.instance, self.positions)
        # int8 (1 = allowed): the mask gymnasium's Discrete.sample takes, as PettingZoo's environments give it
        return {name: {**shared, "action_mask": mask[i].astype(np.int8)} for i, name in enumerate(self.possible_agents)}
