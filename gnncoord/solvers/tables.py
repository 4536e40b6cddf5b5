"""Distance tables at the bottom of the solvers, shared by planners, bounds, heuristics and the policy.

The EG as a scipy graph, shortest paths from chosen sources in deadline-checked chunks, the
supported edge weights ``w_e`` of the baseline bound (:mod:`gnncoord.solvers.bounds` proves it), each
instance's nominal goal trees (:func:`goal_trees`, computed once and shared by the naive completion, the
policy's features and defaults, the decentralised compass and the CP-SAT model), and :class:`CostTables`:
per-agent bound and nominal distances to the goals of one instance.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..instance import Instance
from .clock import NO_DEADLINE, Deadline

#: Above this many distance entries (goals x nodes), distances come from scipy's C Dijkstra instead
#: of the Python loop.
SCIPY_FROM_NODES = 2_000


#: Dijkstra rows computed per call between two deadline checks (~50 ms on 5,000 nodes).
ROWS_PER_CHECK = 2**18


def goal_classes(inst: Instance, symmetry: bool = True) -> list[list[int]]:
    """Agents grouped by goal (first-appearance order): agents with one goal are interchangeable and share
    one distance table; singletons without ``symmetry``."""
    if not symmetry:
        return [[k] for k in range(inst.num_agents)]
    groups: dict[int, list[int]] = {}
    for k, g in enumerate(inst.goals):
        groups.setdefault(g, []).append(k)
    return list(groups.values())


def cost_graph(inst: Instance, costs: np.ndarray | None = None) -> csr_matrix:
    """The EG as a scipy CSR matrix, both directions of every edge weighted by ``costs`` (default nominal).

    scipy's csgraph keeps explicitly stored zeros as zero-cost edges (reduced costs may be 0). Built from the
    instance's adjacency arrays (the same matrix as from coordinates, a third of the time: several are built per
    training episode).
    """
    w = np.asarray(inst.edge_cost if costs is None else costs, dtype=np.float64)
    indptr, neighbour, edge = inst.csr
    return csr_matrix((w[edge], neighbour, indptr), shape=(inst.num_nodes, inst.num_nodes))


def nominal_shortest_paths(inst: Instance, costs: np.ndarray | None = None, sources: list[int] | None = None,
                           deadline: Deadline = NO_DEADLINE):
    """Shortest paths over the EG with per-edge ``costs`` (default: nominal), from every node or
    only from ``sources``.

    Returns ``(dist, predecessors)`` as scipy's ``dijkstra`` gives them: ``(n, n)`` each, or one row
    per source in ``sources`` order. Computed in chunks of sources with ``deadline.check()`` between
    them (thousands of sources on thousands of nodes take seconds).
    """
    graph = cost_graph(inst, costs)
    n = inst.num_nodes
    sources = list(range(n)) if sources is None else list(sources)
    dist = np.empty((len(sources), n))
    pred = np.empty((len(sources), n), dtype=np.int32)
    for lo, chunk in source_chunks(n, sources, deadline):
        dist[lo:lo + len(chunk)], pred[lo:lo + len(chunk)] = dijkstra(graph, directed=True, indices=chunk,
                                                                      return_predecessors=True)
    return dist, pred


def source_chunks(n: int, sources: list[int], deadline: Deadline | None = None):
    """``(offset, sources)`` chunks for batched Dijkstra calls on ``n`` nodes, ``deadline.check()`` before each."""
    step = max(1, ROWS_PER_CHECK // max(n, 1))
    for lo in range(0, len(sources), step):
        if deadline is not None:
            deadline.check()
        yield lo, sources[lo:lo + step]


def path_from_row(pred_row: np.ndarray, source: int, target: int) -> list[int]:
    """Node sequence ``source .. target`` from the predecessor row of ``source``."""
    path = [target]
    while path[-1] != source:
        p = int(pred_row[path[-1]])
        if p < 0:
            raise ValueError(f"node {target} is unreachable from {source}")
        path.append(p)
    return path[::-1]


def heuristic_weights(inst: Instance) -> dict[tuple[int, int], float]:
    """``w_e`` of the baseline bound for every edge ``(u, v)``, ``u < v`` (module docstring)."""
    n_agents = inst.num_agents
    share = inst.support_cost / (n_agents - 1) if n_agents > 1 else math.inf
    weights = {(u, v): c for u, v, c in inst.edges}
    for r in inst.risky_edges:
        weights[(r.u, r.v)] = min(weights[(r.u, r.v)], r.reduced_cost + share)
    return weights


def heuristic_weight_array(inst: Instance, weights: dict[tuple[int, int], float] | None = None) -> np.ndarray:
    """:func:`heuristic_weights` as an array per edge id (``inst.edges`` order), for scipy's graph routines."""
    weights = heuristic_weights(inst) if weights is None else weights
    return np.array([weights[(u, v)] for u, v, _ in inst.edges], dtype=np.float64)


def distances_to(inst: Instance, goal: int, weights: dict[tuple[int, int], float]) -> list[float]:
    """Single-source Dijkstra on the (undirected) EG with per-edge ``weights``.

    In plain Python on graphs of up to a few thousand nodes (tens of microseconds at tens of
    nodes, well under scipy's sparse-matrix set-up); scipy's C implementation beyond.
    """
    n = inst.num_nodes
    if n > SCIPY_FROM_NODES:
        return nominal_shortest_paths(inst, heuristic_weight_array(inst, weights), sources=[goal])[0][0].tolist()
    adjacency: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    for (u, v), w in weights.items():
        adjacency[u].append((v, w))
        adjacency[v].append((u, w))
    dist = [math.inf] * n
    dist[goal] = 0.0
    heap = [(0.0, goal)]
    while heap:
        d, x = heapq.heappop(heap)
        if d > dist[x]:
            continue
        for y, w in adjacency[x]:
            nd = d + w
            if nd < dist[y]:
                dist[y] = nd
                heapq.heappush(heap, (nd, y))
    return dist


@dataclass(frozen=True)
class GoalTrees:
    """Nominal shortest paths to every distinct goal of one instance (read-only arrays)."""

    goals: np.ndarray  # (G,) the distinct goal nodes, ascending
    row_of_agent: np.ndarray  # (N,) agent k's row
    dist: np.ndarray  # (G, n) nominal d(v, goal)
    pred: np.ndarray  # (G, n) v's predecessor in the goal's tree: v's next step towards it (< 0 at the goal)


def goal_trees(inst: Instance, deadline: Deadline = NO_DEADLINE) -> GoalTrees:
    """The instance's :class:`GoalTrees`, computed on first use under ``deadline`` and kept on the instance.

    The EG is undirected, so one Dijkstra from each goal gives every node's distance to it and, through the
    predecessors, its next hop. A build stopped by ``deadline`` keeps nothing."""
    trees = inst.__dict__.get("_goal_trees")
    if trees is None:
        distinct, row = np.unique(np.asarray(inst.goals, dtype=np.int64), return_inverse=True)
        dist, pred = nominal_shortest_paths(inst, sources=distinct.tolist(), deadline=deadline)
        for table in (distinct, dist, pred):
            table.setflags(write=False)
        trees = inst.__dict__["_goal_trees"] = GoalTrees(distinct, row.astype(np.int64), dist, pred)
    return trees


#: A move's cost above the way it brings its agent home counts as a detour beyond this (float noise below it).
DETOUR_TOLERANCE = 1e-9


def detour_costs(inst: Instance, positions: np.ndarray, actions: np.ndarray, paid: np.ndarray) -> np.ndarray:
    """Per agent of one joint step, what its move cost (``paid``, as the dynamics charged it) beyond the way it
    brings the agent home: ``paid + d(u, g) - d(v, g)`` with nominal distances; 0 for a wait or a support. Above
    :data:`DETOUR_TOLERANCE` the move is a detour (the policy's risky guard, the evaluation's loss accounting)."""
    trees = goal_trees(inst)
    extra = np.zeros(inst.num_agents)
    k = np.flatnonzero((actions != inst.num_nodes) & (actions != positions))
    row = trees.row_of_agent[k]
    extra[k] = paid[k] + trees.dist[row, actions[k]] - trees.dist[row, positions[k]]
    return extra


class CostTables:
    """Per-agent distances to the goals of one instance, in cost units: the baseline bound's and the
    nominal ones, with each goal's nominal shortest-path tree (two Dijkstra runs per distinct goal).

    ``lower_bound`` / ``naive_to_go`` take joint positions ``(..., N)`` and return ``(...)``. The Dijkstra
    rows are computed under ``deadline`` (a big team's thousands of goals take seconds).
    """

    def __init__(self, inst: Instance, deadline: Deadline = NO_DEADLINE):
        self.inst = inst
        self.scale = float(inst.edge_cost.mean()) if inst.num_edges else 1.0  # mean nominal edge cost
        trees = goal_trees(inst, deadline)
        row = trees.row_of_agent
        self._agents = np.arange(inst.num_agents)
        self._tree_of_agent = row
        bound, _ = nominal_shortest_paths(inst, heuristic_weight_array(inst), sources=trees.goals.tolist(),
                                          deadline=deadline)
        self._pred = trees.pred
        self.bound = bound[row]  # (N, n) d_w(v, g_k)
        self.naive = trees.dist[row]  # (N, n) d_c(v, g_k)

    def of_agents(self, sub: Instance, agents) -> CostTables:
        """The tables of ``sub``, the sub-team ``agents`` of this instance (their starts and goals in that order,
        the same graph): this one's rows, with no Dijkstra run."""
        rows = np.asarray(agents, dtype=np.int64)
        if sub.num_agents != len(rows) or sub.num_nodes != self.inst.num_nodes or \
                list(sub.goals) != [self.inst.goals[k] for k in rows]:
            raise ValueError("of_agents: sub must be the sub-team of these agents on the same graph")
        out = object.__new__(CostTables)
        out.inst, out.scale, out._pred = sub, self.scale, self._pred
        out._agents, out._tree_of_agent = np.arange(len(rows)), self._tree_of_agent[rows]
        out.bound, out.naive = self.bound[rows], self.naive[rows]
        return out

    def lower_bound(self, positions: np.ndarray):
        """Baseline bound of joint positions: the sum of ``d_w`` to the goals."""
        return self.bound[self._agents, positions].sum(axis=-1)

    def naive_to_go(self, positions: np.ndarray):
        """Cost of finishing naively from joint positions: the sum of nominal distances to the goals."""
        return self.naive[self._agents, positions].sum(axis=-1)

    def path_home(self, k: int, v: int) -> list[int]:
        """Agent ``k``'s nominal shortest path ``v .. g_k`` (graphs are undirected: the goal's tree reversed)."""
        g = self.inst.goals[k]
        return path_from_row(self._pred[self._tree_of_agent[k]], g, int(v))[::-1]
