"""The graph observation for GNNs: node/edge features and the support structure as plain arrays.

One observation is a dict of numpy arrays (PyG's conventions, so :func:`gnncoord.envs.to_pyg`
only wraps them in tensors):

=================  ==============  ==========================================================
key                shape / dtype   meaning
=================  ==============  ==========================================================
``x``              (n, 3) f32      per node: agents here / N, agents whose goal is here / N,
                                   1 if the node supports some risky edge
``edge_index``     (2, 2m) i64     both directions of every edge: column ``e`` is ``u -> v``,
                                   column ``e + m`` is ``v -> u`` (``e`` = the instance's edge id)
``edge_attr``      (2m, 3) f32     per directed edge: nominal cost ``c``, reduced cost (``c~`` on
                                   a risky edge, ``c`` otherwise), 1 if risky
``support_index``  (2, S) i64      pairs ``(z, d)``: node ``z`` supports directed edge column ``d``
                                   (``z`` in ``Z_e``, both directions listed); this and
                                   ``edge_attr`` carry SPEC's ``SUP``
``agent_node``     (N,) i64        every agent's current node
``goal_node``      (N,) i64        every agent's goal node
``support_cost``   (1,) f32        ``c'``
=================  ==============  ==========================================================

A batch (see :class:`gnncoord.envs.BatchedTeamCoordEnv`) concatenates graphs the way PyG does:
node indices are offset by ``ptr``, ``support_index``'s second row by the edge offsets, and
``batch`` / ``agent_batch`` map nodes / agents to their graph.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from ..instance import Instance

NODE_FEATURES = ("agents_here", "goals_here", "support_node")
EDGE_FEATURES = ("cost", "reduced_cost", "risky")
GRAPH_KEYS = ("x", "edge_index", "edge_attr", "support_index", "agent_node", "goal_node", "support_cost")


@dataclass(frozen=True)
class GraphStatic:
    """The parts of an instance's graph observation that never change during an episode."""

    edge_index: np.ndarray
    edge_attr: np.ndarray
    support_index: np.ndarray
    goal_node: np.ndarray
    goals_here: np.ndarray  # (n,) f32
    support_node: np.ndarray  # (n,) f32
    support_cost: np.ndarray  # (1,) f32


def graph_static(inst: Instance) -> GraphStatic:
    """Precompute the episode-constant arrays of ``inst``'s graph observation."""
    n, m, N = inst.num_nodes, inst.num_edges, inst.num_agents
    edge_index = np.stack([np.concatenate([inst.edge_u, inst.edge_v]),
                           np.concatenate([inst.edge_v, inst.edge_u])])
    per_edge = np.stack([inst.edge_cost, inst.edge_reduced_cost, inst.edge_risky.astype(np.float64)], axis=1)
    edge_attr = np.concatenate([per_edge, per_edge]).astype(np.float32)
    e, z = inst.support_index  # sorted by edge, then node
    support_index = np.stack([np.concatenate([z, z]), np.concatenate([e, e + m])]).astype(np.int64)
    goals = np.asarray(inst.goals, dtype=np.int64)
    return GraphStatic(
        edge_index=edge_index.astype(np.int64),
        edge_attr=edge_attr,
        support_index=support_index,
        goal_node=goals,
        goals_here=agent_fraction(np.bincount(goals, minlength=n), np.full(n, N)),
        support_node=inst.is_support_node.astype(np.float32),
        support_cost=np.array([inst.support_cost], dtype=np.float32),
    )


def agent_fraction(counts: np.ndarray, num_agents: np.ndarray) -> np.ndarray:
    """Per-node count of agents divided by the team size, in float32 (one formula for all envs)."""
    return counts.astype(np.float32) / np.asarray(num_agents, dtype=np.float32)


def graph_observation(static: GraphStatic, positions: np.ndarray, num_nodes: int) -> dict[str, np.ndarray]:
    """The graph observation for agents at ``positions``; every array is a fresh copy."""
    N = len(positions)
    here = agent_fraction(np.bincount(positions, minlength=num_nodes), np.full(num_nodes, N))
    return {
        "x": np.stack([here, static.goals_here, static.support_node], axis=1),
        "edge_index": static.edge_index.copy(),
        "edge_attr": static.edge_attr.copy(),
        "support_index": static.support_index.copy(),
        "agent_node": np.array(positions, dtype=np.int64),
        "goal_node": static.goal_node.copy(),
        "support_cost": static.support_cost.copy(),
    }


class GraphObservationSpace(spaces.Space):
    """Graph observations of any size (like gymnasium's ``Graph`` space, which cannot carry the
    support structure and the agents): ``contains`` checks keys, dtypes, shapes and indices."""

    def __init__(self, sampler, max_cost: float, seed=None):
        super().__init__(shape=None, dtype=None, seed=seed)
        self.sampler = sampler
        self.max_cost = float(max_cost)

    @property
    def is_np_flattenable(self) -> bool:
        return False

    def sample(self, mask=None, probability=None) -> dict[str, np.ndarray]:
        """A random instance from the env's sampler with agents on random nodes."""
        inst = self.sampler.sample(self.np_random)
        positions = self.np_random.integers(0, inst.num_nodes, size=inst.num_agents)
        return graph_observation(graph_static(inst), positions, inst.num_nodes)

    def contains(self, x) -> bool:
        if not isinstance(x, dict) or set(x) != set(GRAPH_KEYS):
            return False
        try:
            feats, ei, ea, si = x["x"], x["edge_index"], x["edge_attr"], x["support_index"]
            agents, goals, c = x["agent_node"], x["goal_node"], x["support_cost"]
            n = feats.shape[0]
            ok_types = (feats.dtype == np.float32 and ea.dtype == np.float32 and c.dtype == np.float32
                        and all(a.dtype == np.int64 for a in (ei, si, agents, goals)))
            ok_shapes = (feats.shape == (n, len(NODE_FEATURES)) and ei.ndim == 2 and ei.shape[0] == 2
                         and ea.shape == (ei.shape[1], len(EDGE_FEATURES)) and si.ndim == 2
                         and si.shape[0] == 2 and agents.ndim == 1 and agents.shape == goals.shape
                         and len(agents) >= 1 and c.shape == (1,) and n >= 2)
            if not (ok_types and ok_shapes):
                return False
            in_range = lambda a, hi: a.size == 0 or (a.min() >= 0 and a.max() < hi)
            return bool(in_range(ei, n) and in_range(agents, n) and in_range(goals, n)
                        and in_range(si[0], n) and in_range(si[1], ei.shape[1])
                        and np.all((feats >= 0) & (feats <= 1))
                        and np.all((ea >= 0) & (ea <= self.max_cost)) and 0 <= c[0] <= self.max_cost)
        except (AttributeError, TypeError, IndexError, KeyError):
            return False

    def __repr__(self) -> str:
        return f"GraphObservationSpace(keys={GRAPH_KEYS})"

    def __eq__(self, other) -> bool:
        return isinstance(other, GraphObservationSpace) and other.max_cost == self.max_cost \
            and other.sampler is self.sampler
