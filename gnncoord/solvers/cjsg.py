"""The critical joint state graph (CJSG) for two agents: Dijkstra over a few critical joint states.

Critical states are the start pair, the goal pair, and every pair ``(x, z)`` / ``(z, x)`` where ``x``
is an endpoint of a risky edge ``e`` and ``z`` one of its support nodes ``Z_e``. Macro edges:

* *walk* between any two critical states ``A -> B``: both agents follow nominal shortest paths at
  once, cost ``d(a1, b1) + d(a2, b2)``;
* *supported crossing* ``(x, z) -> (y, z)``: agent 1 crosses ``e = {x, y}`` while agent 2 supports
  from ``z``, cost ``c~_e + c'`` (and the mirror image for agent 2).

Exactness (for 2 agents, any costs, support sets, support cost and per-agent goals). With two agents
at most one traversal per step can be supported, since the supporter does not move. Cut an optimal
plan at its supported traversals: the step before each one is a critical state ``(x, z)``, the step
after it ``(y, z)`` is critical too (``y`` is also an endpoint of ``e``), and costs ``c~_e + c'``
(plus nothing else: the supporter pays ``c'`` and nobody else moves). Between two cuts every move is
unsupported and so costs at least its nominal cost, support steps only add ``c' >= 0``, and each
agent covers its part at least at its shortest-path distance: each segment costs at least its
*walk* edge. So the optimum is at least the CJSG distance, and every CJSG path is a realisable plan
of exactly its length: the CJSG is exact. ``tests/test_solvers.py`` checks this against ``jsg``.
"""

from __future__ import annotations

import time

import numpy as np

from ..instance import Instance
from .base import SolveResult, SolverInputError, finish, walk_plan
from .tables import nominal_shortest_paths, path_from_row


def critical_states(inst: Instance) -> list[tuple[int, int]]:
    states = {tuple(inst.starts), tuple(inst.goals)}
    for r in inst.risky_edges:
        for x in (r.u, r.v):
            for z in r.support_nodes:
                states.add((x, z))
                states.add((z, x))
    return sorted(states)


def solve_cjsg(inst: Instance, **_ignored) -> SolveResult:
    if inst.num_agents != 2:
        raise SolverInputError(f"cjsg is defined for exactly 2 agents, the instance has {inst.num_agents}")
    started = time.perf_counter()
    n = inst.num_nodes
    states = critical_states(inst)
    index = {s: i for i, s in enumerate(states)}
    arr = np.array(states)
    # Distances only from the nodes that appear in critical states: k x n, not n x n.
    sources = np.unique(arr)
    dist, pred = nominal_shortest_paths(inst, sources=sources.tolist())
    row = np.searchsorted(sources, arr)
    macro = dist[row[:, None, 0], arr[None, :, 0]] + dist[row[:, None, 1], arr[None, :, 1]]  # walk edges
    crossing: dict[tuple[int, int], list[int]] = {}
    for r in inst.risky_edges:
        c = r.reduced_cost + inst.support_cost
        for x, y in ((r.u, r.v), (r.v, r.u)):
            for z in r.support_nodes:
                for a, b, action in (((x, z), (y, z), [y, n]), ((z, x), (z, y), [n, y])):
                    i, j = index[a], index[b]
                    if c < macro[i, j]:
                        macro[i, j] = c
                        crossing[(i, j)] = action
    source, goal = index[tuple(inst.starts)], index[tuple(inst.goals)]
    chain = dense_dijkstra_path(macro, source, goal)

    plan: list[list[int]] = []
    claimed = 0.0
    for i, j in zip(chain, chain[1:]):
        claimed += macro[i, j]
        if (i, j) in crossing:
            plan.append(crossing[(i, j)])
        else:
            plan += walk_plan([path_from_row(pred[row[i, k]], states[i][k], states[j][k]) for k in range(2)])
    stats = {"critical_states": len(states)}
    return finish(inst, "cjsg", plan, optimal=True, started=started, claimed_cost=claimed, stats=stats)


def dense_dijkstra_path(weights: np.ndarray, source: int, goal: int) -> list[int]:
    """Shortest path on a small dense digraph (``inf`` = no edge; zero weights are real edges)."""
    k = len(weights)
    dist = np.full(k, np.inf)
    pred = np.full(k, -1)
    done = np.zeros(k, dtype=bool)
    dist[source] = 0.0
    while True:
        u = int(np.argmin(np.where(done, np.inf, dist)))
        if done[u] or dist[u] == np.inf:
            raise AssertionError("cjsg: goal pair unreachable although every goal is reachable")
        done[u] = True
        if u == goal:
            break
        cand = dist[u] + weights[u]
        better = ~done & (cand < dist)
        dist[better] = cand[better]
        pred[better] = u
    chain = [goal]
    while chain[-1] != source:
        chain.append(int(pred[chain[-1]]))
    return chain[::-1]
