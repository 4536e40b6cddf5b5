"""``B`` independent episodes stepped at once with numpy, for training: mixed sizes, auto-reset.

Every slot holds one instance, packed into padded per-slot arrays (``V`` = most nodes, ``A`` =
largest team, edges in flat arrays with global ids) that :func:`gnncoord.dynamics.joint_step_batched`
steps without a Python loop over slots. Semantics are :class:`TeamCoordEnv`'s, slot by slot
(same reward, ``max_steps`` rule, invalid-action handling and termination).

Actions are ``(B, A)`` ints in SPEC's encoding *per slot*: ``j < n_b`` is "end at node j",
``n_b`` is support; entries of padding agents (``agent_valid`` False) are ignored. Masks are
``(B, A, V + 1)``: row ``(b, k)`` allows columns ``0..n_b`` as the single env does, padding agents
and columns past ``n_b`` are all False.

A finished slot (terminated or truncated) is reset at once with the next instance drawn from the
sampler with the env's one ``numpy.random.Generator``: the returned observation, mask and
positions are already the new episode's, while ``reward``, the step ``info`` arrays and the
``episode_*`` entries (NaN / -1 where a slot did not finish) describe the step that ended it.

Observations are graph batches (:mod:`gnncoord.envs.graph`'s keys, concatenated as PyG does)
plus ``batch`` (node -> slot), ``agent_batch`` (agent -> slot), ``ptr`` (node offsets, ``B + 1``),
``edge_ptr`` (edge offsets), ``positions`` / ``agent_valid`` (``(B, A)``, slot-local nodes) and
``nodes_per_graph`` / ``agents_per_graph`` (``(B,)``; not ``num_nodes``, which PyG reserves).
Arrays that only change on a reset are shared between calls and read-only;
:func:`gnncoord.envs.to_pyg` converts a batch in one call.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..dynamics import EdgeTables, InvalidActionError, default_max_steps, joint_step_batched, neighbour_mask
from ..generator import GeneratorConfig
from ..instance import Instance
from ..reward import RewardConfig
from .graph import agent_fraction, graph_static
from .team_coord import reward_and_sampler


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


class BatchedTeamCoordEnv:
    """``num_envs`` TeamCoordEnv episodes stepped together; options as :class:`TeamCoordEnv`'s.

    Call :meth:`reset` first. Per-slot state: ``instances`` (list), ``positions`` ``(B, A)``,
    ``steps`` and ``max_steps`` ``(B,)``; ``V`` and ``A`` are the padded node and team sizes.
    """

    def __init__(self, num_envs: int, instance: Instance | None = None, *,
                 instances: Sequence[Instance] | None = None, generator: GeneratorConfig | None = None,
                 max_steps: int | None = None, reward: RewardConfig | None = None, strict: bool = False,
                 seed: int | None = None, **options: Any):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.reward_config, self.sampler = reward_and_sampler(options, reward, instance, instances, generator)
        self.num_envs = num_envs
        self.max_steps_option = max_steps
        self.strict = strict
        self.rng = np.random.default_rng(seed)
        self.instances: list[Instance] = []
        # A fixed pool's instances live as long as the sampler, so their graph arrays can be kept.
        self._graph_cache: dict[int, object] | None = {} if self.sampler.instances is not None else None
        self._allocate(self.sampler.max_nodes, self.sampler.max_agents, edges=1, support_pairs=1, support_entries=1)
        self._mask: np.ndarray | None = None  # set by reset(), which must come first

    # ------------------------------------------------------------------ packing
    def _allocate(self, nodes: int, agents: int, edges: int, support_pairs: int, support_entries: int) -> None:
        """(Re)create the padded per-slot arrays for at most ``nodes``/``agents``/``edges``/
        ``support_pairs`` (graph observation's support columns)/``support_entries`` (``sum |Z_e|``)
        a slot. Everything is O(B (V + M + P)): slot ``b`` owns edges ``b M .. b M + M - 1`` and
        support entries ``b P ..``, and its edge keys sort after every key of slot ``b - 1``."""
        B = self.num_envs
        self.V, self.A, self.M, self.S, self.P = nodes, agents, edges, support_pairs, support_entries
        self.num_nodes = np.zeros(B, dtype=np.int64)
        self.num_agents = np.zeros(B, dtype=np.int64)
        self.support_cost = np.zeros(B)
        self.max_steps = np.zeros(B, dtype=np.int64)
        # Dynamics tables (joint_step_batched's inputs): padding keys are (slot, V-1, V-1), never an edge.
        pad = (np.arange(B, dtype=np.int64) * nodes + nodes - 1) * nodes + nodes - 1
        self.edge_tables = EdgeTables(
            stride=nodes, keys=np.repeat(pad, edges), ids=np.full(B * edges, -1, dtype=np.int64),
            cost=np.zeros(B * edges), reduced_cost=np.zeros(B * edges), risky=np.zeros(B * edges, dtype=bool),
            support_start=np.zeros(B * edges, dtype=np.int64), support_count=np.zeros(B * edges, dtype=np.int64),
            support_node=np.zeros(B * support_entries, dtype=np.int64))
        self.slot_rows = np.arange(B, dtype=np.int64)
        # Per-slot CSR (neighbours ascending) for the action masks.
        self.csr_indptr = np.zeros((B, nodes + 1), dtype=np.int64)
        self.csr_neighbour = np.zeros((B, 2 * edges), dtype=np.int64)
        self.agent_valid = np.zeros((B, agents), dtype=bool)
        self.starts = np.zeros((B, agents), dtype=np.int64)
        self.goals = np.zeros((B, agents), dtype=np.int64)
        self.positions = np.zeros((B, agents), dtype=np.int64)
        # Graph observation parts, slot-local and padded; _static_batch() compacts them.
        self.g_node_valid = np.zeros((B, nodes), dtype=bool)
        self.g_goals_here = np.zeros((B, nodes), dtype=np.float32)
        self.g_support_node = np.zeros((B, nodes), dtype=np.float32)
        self.g_edge_valid = np.zeros((B, 2 * edges), dtype=bool)
        self.g_edge_index = np.zeros((2, B, 2 * edges), dtype=np.int64)
        self.g_edge_attr = np.zeros((B, 2 * edges, 3), dtype=np.float32)
        self.g_support_valid = np.zeros((B, support_pairs), dtype=bool)
        self.g_support_index = np.zeros((2, B, support_pairs), dtype=np.int64)
        self.g_support_cost = np.zeros(B, dtype=np.float32)

    def _write_slot(self, b: int, inst: Instance) -> None:
        """Pack ``inst`` into slot ``b`` (growing the padded arrays if it does not fit)."""
        n, N, m = inst.num_nodes, inst.num_agents, inst.num_edges
        graph = self._graph_cache.get(id(inst)) if self._graph_cache is not None else None
        if graph is None:
            graph = graph_static(inst)
            if self._graph_cache is not None:
                self._graph_cache[id(inst)] = graph
        S = graph.support_index.shape[1]
        P = inst.support_index.shape[1]
        if n > self.V or N > self.A or m > self.M or S > self.S or P > self.P:
            # Rare (a bigger instance than any before): repack every slot, keeping the episodes.
            positions, A = self.positions, self.A
            self._allocate(max(n, self.V), max(N, self.A), max(m, 2 * self.M), max(S, 2 * self.S),
                           max(P, 2 * self.P))
            for slot, old in enumerate(list(self.instances)):
                if slot != b:
                    self._write_slot(slot, old)
                    self.positions[slot, :A] = positions[slot]
        M, P, V = self.M, self.P, self.V
        self.num_nodes[b], self.num_agents[b] = n, N
        self.support_cost[b] = inst.support_cost
        self.max_steps[b] = default_max_steps(inst) if self.max_steps_option is None else self.max_steps_option
        t = self.edge_tables
        lo = b * M
        order = inst._edge_keys[1]  # local edge ids by (u, v): the slot's keys ascending
        t.keys[lo:lo + M] = (b * V + V - 1) * V + V - 1
        t.keys[lo:lo + m] = (b * V + inst.edge_u[order]) * V + inst.edge_v[order]
        t.ids[lo:lo + M] = -1
        t.ids[lo:lo + m] = lo + order
        t.cost[lo:lo + m] = inst.edge_cost
        t.reduced_cost[lo:lo + m] = inst.edge_reduced_cost
        t.risky[lo:lo + M] = False
        t.risky[lo:lo + m] = inst.edge_risky
        ptr = inst.support_indptr
        t.support_count[lo:lo + M] = 0
        t.support_count[lo:lo + m] = np.diff(ptr)
        t.support_start[lo:lo + m] = b * P + ptr[:-1]
        t.support_node[b * P:b * P + ptr[-1]] = inst.support_index[1]
        indptr, neighbour, _ = inst.csr
        self.csr_indptr[b, :n + 1] = indptr
        self.csr_indptr[b, n + 1:] = indptr[-1]
        self.csr_neighbour[b, :2 * m] = neighbour
        self.agent_valid[b] = False
        self.agent_valid[b, :N] = True
        self.starts[b] = 0
        self.starts[b, :N] = inst.starts
        self.goals[b] = 0
        self.goals[b, :N] = inst.goals
        self.positions[b] = self.starts[b]

        self.g_node_valid[b] = False
        self.g_node_valid[b, :n] = True
        self.g_goals_here[b, :n] = graph.goals_here
        self.g_support_node[b, :n] = graph.support_node
        self.g_edge_valid[b] = False
        self.g_edge_valid[b, :2 * m] = True
        self.g_edge_index[:, b, :2 * m] = graph.edge_index
        self.g_edge_attr[b, :2 * m] = graph.edge_attr
        self.g_support_valid[b] = False
        self.g_support_valid[b, :S] = True
        self.g_support_index[:, b, :S] = graph.support_index
        self.g_support_cost[b] = inst.support_cost
        if b < len(self.instances):
            self.instances[b] = inst
        else:
            self.instances.append(inst)

    def _start_episodes(self, slots: np.ndarray) -> None:
        for b in slots.tolist():
            self._write_slot(b, self.sampler.sample(self.rng))
        self.steps[slots] = 0
        self.episode_team_cost[slots] = 0.0
        self.episode_return[slots] = 0.0
        self._static = None

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None):
        """Start a fresh episode in every slot; ``seed`` reseeds the env's generator."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        B = self.num_envs
        drawn = [self.sampler.sample(self.rng) for _ in range(B)]
        self._allocate(max(self.V, *(i.num_nodes for i in drawn)), max(self.A, *(i.num_agents for i in drawn)),
                       max(self.M, *(i.num_edges for i in drawn)),
                       max(self.S, *(2 * i.support_index.shape[1] for i in drawn)),
                       max(self.P, *(i.support_index.shape[1] for i in drawn)))
        self.instances = []
        for b, inst in enumerate(drawn):
            self._write_slot(b, inst)
        self.steps = np.zeros(B, dtype=np.int64)
        self.episode_team_cost = np.zeros(B)
        self.episode_return = np.zeros(B)
        self._static = None
        self._mask = self._masks()
        return self._observation(), {"action_mask": self._mask}

    def step(self, actions: np.ndarray):
        """One joint step in every slot; returns ``obs, reward, terminated, truncated, info``."""
        if self._mask is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, dtype=np.int64)
        if actions.shape != self.positions.shape:
            raise ValueError(f"actions must have shape {self.positions.shape}, got {actions.shape}")
        out = joint_step_batched(
            self.positions, actions, num_nodes=self.num_nodes, tables=self.edge_tables, graph_of_row=self.slot_rows,
            support_cost=self.support_cost, agent_valid=self.agent_valid)
        invalid = out.invalid.sum(axis=1)
        if self.strict and invalid.any():
            b, k = (int(i[0]) for i in np.nonzero(out.invalid))
            raise InvalidActionError(f"slot {b}: agent {k} at node {self.positions[b, k]} cannot take "
                                     f"action {actions[b, k]}")
        self.positions = out.next_positions
        self.steps += 1
        team_cost = out.team_cost
        at_goal = (self.positions == self.goals).all(axis=1)
        cfg = self.reward_config
        r_g, r_m, r_c = cfg.components(team_cost, out.cc, out.rc, at_goal)
        reward = cfg.reward(team_cost, out.cc, out.rc, at_goal, invalid)
        self.episode_team_cost += team_cost
        self.episode_return += reward
        truncated = ~at_goal & (self.steps >= self.max_steps)
        done = at_goal | truncated
        info = {"team_cost": team_cost, "cc": out.cc, "rc": out.rc, "invalid": invalid,
                "r_g": r_g, "r_m": r_m, "r_c": r_c, "at_goal": at_goal,
                "episode_team_cost": np.where(done, self.episode_team_cost, np.nan),
                "episode_return": np.where(done, self.episode_return, np.nan),
                "episode_steps": np.where(done, self.steps, -1),
                "is_success": at_goal.copy(), "final_positions": self.positions.copy()}
        finished = np.flatnonzero(done)
        if len(finished):
            self._start_episodes(finished)
        self._mask = self._masks()
        info["action_mask"] = self._mask
        return self._observation(), reward, at_goal, truncated, info

    def action_masks(self) -> np.ndarray:
        """``(B, A, V + 1)`` bool masks of the current states (True = allowed)."""
        if self._mask is None:
            raise RuntimeError("call reset() before action_masks()")
        return self._mask.copy()

    # ------------------------------------------------------------------ observations
    def _masks(self) -> np.ndarray:
        B, A = self.positions.shape
        rows = np.repeat(np.arange(B), A)
        pos = self.positions.ravel()
        base = rows * self.csr_neighbour.shape[1]
        mask = neighbour_mask(self.csr_indptr[rows, pos] + base, self.csr_indptr[rows, pos + 1] + base,
                              self.csr_neighbour.ravel(), self.V + 1)
        mask[np.arange(B * A), pos] = True
        mask[np.arange(B * A), self.num_nodes[rows]] = True
        mask = mask.reshape(B, A, self.V + 1)
        mask &= self.agent_valid[:, :, None]
        return mask

    def _static_batch(self) -> dict[str, np.ndarray]:
        """The reset-only parts of the graph batch, rebuilt (vectorised) after any slot reset."""
        if self._static is not None:
            return self._static
        B = self.num_envs
        ptr = np.zeros(B + 1, dtype=np.int64)
        np.cumsum(self.num_nodes, out=ptr[1:])
        edge_ptr = np.zeros(B + 1, dtype=np.int64)
        np.cumsum(self.g_edge_valid.sum(axis=1), out=edge_ptr[1:])
        # Flat positions + take(): far faster than boolean indexing of a middle axis.
        edges = np.flatnonzero(self.g_edge_valid)
        pairs = np.flatnonzero(self.g_support_valid)
        nodes = np.flatnonzero(self.g_node_valid)
        edge_index = (self.g_edge_index + ptr[None, :-1, None]).reshape(2, -1).take(edges, axis=1)
        offsets = np.stack([ptr[:-1], edge_ptr[:-1]])[:, :, None]
        support_index = (self.g_support_index + offsets).reshape(2, -1).take(pairs, axis=1)
        rows, cols = np.nonzero(self.agent_valid)
        self._static = {
            "edge_index": _frozen(edge_index),
            "edge_attr": _frozen(self.g_edge_attr.reshape(-1, 3).take(edges, axis=0)),
            "support_index": _frozen(support_index),
            "goal_node": _frozen(self.goals[rows, cols] + ptr[rows]),
            "support_cost": _frozen(self.g_support_cost.copy()),
            "batch": _frozen(np.repeat(np.arange(B), self.num_nodes)),
            "agent_batch": _frozen(rows),
            "ptr": _frozen(ptr),
            "edge_ptr": _frozen(edge_ptr),
            "nodes_per_graph": _frozen(self.num_nodes.copy()),
            "agents_per_graph": _frozen(self.num_agents.copy()),
            "agent_valid": _frozen(self.agent_valid.copy()),
            "_goals_here": self.g_goals_here.reshape(-1).take(nodes),
            "_support_node": self.g_support_node.reshape(-1).take(nodes),
            "_agent_rows": rows, "_agent_cols": cols,
            "_team_size_per_node": np.repeat(self.num_agents, self.num_nodes),
        }
        return self._static

    def _observation(self) -> dict[str, np.ndarray]:
        static = self._static_batch()
        ptr = static["ptr"]
        agent_node = self.positions[static["_agent_rows"], static["_agent_cols"]] + ptr[static["_agent_rows"]]
        counts = np.bincount(agent_node, minlength=int(ptr[-1]))
        here = agent_fraction(counts, static["_team_size_per_node"])
        obs = {k: v for k, v in static.items() if not k.startswith("_")}
        obs["x"] = np.stack([here, static["_goals_here"], static["_support_node"]], axis=1)
        obs["agent_node"] = agent_node
        obs["positions"] = self.positions.copy()
        return obs
