"""A sub-team's local instance: the graph within a few hops of its shortest routes, so a decode's cost follows the team.

A policy repair inside ``alns`` decodes a handful of agents; encoding the whole graph for them made every
call cost as much as the graph (36 ms at 1,000 nodes). Here the agents get the subgraph induced on the nodes
within ``hops`` hops of their nominal and reduced-cost shortest paths. Every agent keeps a shortest path, a
risky edge keeps the support nodes that lie in the region (one with none left becomes a plain edge at its
nominal cost), and costs are unchanged, so every plan of the local instance, mapped back, is a plan of the
full one that costs at most as much there (support outside the region is only left unused).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ..arrays import ragged_range
from ..instance import Instance, RiskyEdge
from ..solvers.tables import cost_graph

#: Hops around the agents' shortest paths that a local instance keeps (room for detours and supporters).
REGION_HOPS = 1


@dataclass
class LocalInstance:
    """``instance`` on the region's nodes ``nodes`` (local node ``i`` is global ``nodes[i]``)."""

    instance: Instance
    nodes: np.ndarray

    def global_plan(self, plan, num_nodes: int) -> list[list[int]]:
        """``plan`` (SPEC actions on the local instance) in the full instance's nodes (``num_nodes`` of them)."""
        local_n = self.instance.num_nodes
        lookup = np.append(self.nodes, num_nodes)  # the local "support" action ``local_n`` maps to ``num_nodes``
        return [[int(lookup[a]) if 0 <= a <= local_n else int(a) for a in step] for step in plan]


def route_nodes(inst: Instance) -> np.ndarray:
    """Nodes on some nominal or reduced-cost shortest path from an agent's start to its goal."""
    on = np.zeros(inst.num_nodes, dtype=bool)
    ends = sorted(set(inst.starts) | set(inst.goals))
    row = {v: i for i, v in enumerate(ends)}
    for costs in (inst.edge_cost, inst.edge_reduced_cost):
        dist = dijkstra(cost_graph(inst, costs), directed=False, indices=ends)
        for s, g in zip(inst.starts, inst.goals):
            through = dist[row[s]] + dist[row[g]]
            on |= through <= dist[row[s], g] * (1 + 1e-9) + 1e-12
    return np.flatnonzero(on)


def within_hops(inst: Instance, seeds: np.ndarray, hops: int) -> np.ndarray:
    """The nodes at most ``hops`` edges from ``seeds`` (sorted)."""
    indptr, nbr, _ = inst.csr
    inside = np.zeros(inst.num_nodes, dtype=bool)
    inside[seeds] = True
    frontier = np.asarray(seeds)
    for _ in range(hops):
        if not len(frontier):
            break
        reached = nbr[ragged_range(indptr[frontier], indptr[frontier + 1] - indptr[frontier])]
        frontier = np.unique(reached[~inside[reached]])
        inside[frontier] = True
    return np.flatnonzero(inside)


def local_instance(inst: Instance, hops: int = REGION_HOPS) -> LocalInstance | None:
    """The instance induced on the region within ``hops`` hops of the agents' shortest routes, or None when
    that region is the whole graph (nothing to gain)."""
    nodes = within_hops(inst, route_nodes(inst), hops)
    if len(nodes) >= inst.num_nodes:
        return None
    local = np.full(inst.num_nodes, -1, dtype=np.int64)
    local[nodes] = np.arange(len(nodes))
    edges = [(int(local[u]), int(local[v]), c) for u, v, c in inst.edges if local[u] >= 0 and local[v] >= 0]
    risky = []
    for edge in inst.risky_edges:
        if local[edge.u] < 0 or local[edge.v] < 0:
            continue
        support = tuple(sorted(int(local[z]) for z in edge.support_nodes if local[z] >= 0))
        if support:
            risky.append(RiskyEdge(int(local[edge.u]), int(local[edge.v]), edge.reduced_cost, support))
    sub = Instance(num_nodes=len(nodes), edges=tuple(edges), risky_edges=tuple(risky),
                   support_cost=inst.support_cost, starts=tuple(int(local[s]) for s in inst.starts),
                   goals=tuple(int(local[g]) for g in inst.goals))
    return LocalInstance(sub, nodes)
