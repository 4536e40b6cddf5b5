"""Lower bounds on the optimal team cost (SPEC section 7): proofs, never estimates.

The baseline bound relaxes coordination away: every agent walks alone, and every risky edge it
crosses costs ``w_e = min(c_e, c~_e + c' / (N - 1))`` (``c_e`` when ``N = 1``), as if a teammate
were always there to support it and the support cost were shared by the most movers one supporter
can ever cover (``N - 1``). *Proof that it is a bound:* in any joint step, an unsupported mover
pays ``c_e >= w_e``; a step with ``|S| >= 1`` supporters has at most ``N - |S| <= N - 1`` movers,
so its supporters pay ``c' |S| >= (movers) c' / (N - 1)`` and every covered mover pays at least
``c~_e``; so the step costs at least the sum of ``w_e`` over its movers. Summed over a plan, each
agent's ``w``-length of its walk is at least its ``w``-shortest-path distance ``d_w(s_k, g_k)``.
``astar``'s heuristic is the same quantity from any joint position.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ..instance import Instance
from .clock import NO_DEADLINE, BudgetExceeded, Deadline
from .tables import (
    SCIPY_FROM_NODES,
    cost_graph,
    distances_to,
    heuristic_weight_array,
    heuristic_weights,
    nominal_shortest_paths,
    source_chunks,
)


def agent_heuristics(inst: Instance, cache: dict | None = None, deadline: Deadline | None = None) -> list[list[float]]:
    """``H[k][v]``: the baseline bound on agent ``k``'s cost-to-go from node ``v``.

    ``cache`` (a dict kept by the caller) shares distance tables between sub-teams of one
    instance: a table depends only on the goal and the team size (through ``c' / (N - 1)``).
    Many goals at once go through scipy in chunks (hundreds of goals of a big team would take the
    Python loop seconds each). ``deadline.check()`` runs between goals and chunks.
    """
    cache = {} if cache is None else cache
    missing = sorted({g for g in inst.goals if (g, inst.num_agents) not in cache})
    if missing:
        weights = heuristic_weights(inst)
        if len(missing) * inst.num_nodes > SCIPY_FROM_NODES:
            graph = cost_graph(inst, heuristic_weight_array(inst, weights))
            for _, chunk in source_chunks(inst.num_nodes, missing, deadline):
                for g, row in zip(chunk, dijkstra(graph, directed=True, indices=chunk)):
                    cache[(g, inst.num_agents)] = row.tolist()
        else:
            for g in missing:
                if deadline is not None:
                    deadline.check()
                cache[(g, inst.num_agents)] = distances_to(inst, g, weights)
    return [cache[(g, inst.num_agents)] for g in inst.goals]


def joint_heuristic(inst: Instance, positions) -> float:
    """The baseline bound from a joint position (agent order): ``sum_k d_w(v_k, g_k)``."""
    table = agent_heuristics(inst)
    return float(sum(table[k][v] for k, v in enumerate(positions)))


def baseline_lower_bound(inst: Instance, deadline: Deadline | None = None) -> float:
    """SPEC section 7's baseline bound: ``sum_k d_w(s_k, g_k)``, from one Dijkstra row per distinct goal.

    When ``deadline`` passes first, the sum over the agents whose goals were reached by then: still a
    proof, as every term is ``>= 0`` (a big team's thousands of rows can take longer than its budget).
    """
    goals = sorted(set(inst.goals))
    agents_of: dict[int, list[int]] = {}
    for k, g in enumerate(inst.goals):
        agents_of.setdefault(g, []).append(k)
    graph = cost_graph(inst, heuristic_weight_array(inst))
    total = 0.0
    try:
        for _, chunk in source_chunks(inst.num_nodes, goals, deadline):
            rows = dijkstra(graph, directed=True, indices=chunk)
            for g, row in zip(chunk, rows):
                total += float(row[[inst.starts[k] for k in agents_of[g]]].sum())
    except BudgetExceeded:
        pass
    return total


def proved_gap(cost: float | None, lower_bound: float | None) -> float | None:
    """``cost / lower_bound`` (1 when both are 0), None without a cost or a bound."""
    if cost is None or lower_bound is None:
        return None
    if lower_bound <= 0:  # nothing proved beyond "cost >= 0"; JSON has no infinity
        return 1.0 if cost <= 0 else None
    return max(1.0, cost / lower_bound)


#: Most agents :func:`separation_bound` considers (it scans every ordered pair of agents).
SEPARATION_MAX_AGENTS = 8


def separation_bound(inst: Instance) -> tuple[float, float, list[list[int]]] | None:
    """``(naive cost, meeting bound M, naive paths)``: when ``M >= naive cost`` the naive plan is optimal.

    *Proof.* A plan in which no crossing is supported with ``c~_e < c_e`` costs at least every
    agent's nominal shortest-path distance, i.e. the naive cost (support steps only add ``c' >= 0``).
    Any other plan has a step where an agent ``i`` crosses such an edge ``e`` from ``x`` to ``y``
    while an agent ``j != i`` stands on ``z`` in ``Z_e``. By the baseline bound's argument (module
    docstring) the plan costs at least the ``w``-lengths of the agents' walks, and ``i``'s walk
    passes ``x`` then ``y``, ``j``'s passes ``z``, so it costs at least
    ``M = min [d_w(s_i, x) + w_e + d_w(y, g_i)] + [d_w(s_j, z) + d_w(z, g_j)] + sum_{k != i, j} d_w(s_k, g_k)``
    over all such ``(i, j, e, x, y, z)``. So the optimum is at least ``min(naive, M)``. Agents whose
    walks can never come near each other (two agents on a big graph, far apart) give
    ``M >= naive``. Cost: Dijkstra from every start and goal and O(N^2) passes over the support
    entries; None for one agent or more than :data:`SEPARATION_MAX_AGENTS`.
    """
    N = inst.num_agents
    if N < 2 or N > SEPARATION_MAX_AGENTS:
        return None
    weights = heuristic_weights(inst)
    w = np.array([weights[(u, v)] for u, v, _ in inst.edges], dtype=np.float64)
    sources = sorted(set(inst.starts) | set(inst.goals))
    index = {v: i for i, v in enumerate(sources)}
    nominal, pred = nominal_shortest_paths(inst, sources=sources)
    d_w, _ = nominal_shortest_paths(inst, w, sources=sources)
    naive = float(sum(nominal[index[s], g] for s, g in zip(inst.starts, inst.goals)))
    paths = []
    for s, g in zip(inst.starts, inst.goals):
        path = [g]
        while path[-1] != s:
            path.append(int(pred[index[s], path[-1]]))
        paths.append(path[::-1])
    e, z = inst.support_index
    helps = inst.edge_reduced_cost[e] < inst.edge_cost[e]
    e, z = e[helps], z[helps]
    if not len(e):
        return naive, math.inf, paths
    u, v, we = inst.edge_u[e], inst.edge_v[e], w[e]
    from_s = [d_w[index[s]] for s in inst.starts]
    to_g = [d_w[index[g]] for g in inst.goals]
    alone = [float(from_s[k][g]) for k, g in enumerate(inst.goals)]
    total = sum(alone)
    best = math.inf
    for i in range(N):
        cross = np.minimum(from_s[i][u] + we + to_g[i][v], from_s[i][v] + we + to_g[i][u])
        for j in range(N):
            if i != j:
                here = cross + from_s[j][z] + to_g[j][z]
                best = min(best, float(here.min()) + total - alone[i] - alone[j])
    return naive, best, paths


#: Thresholds of :func:`detour_bound`'s scan between 0 and the naive cost's excess over the baseline bound.
DETOUR_THRESHOLDS = 32
#: Share of a method's time limit that proving :func:`detour_bound` may take (past it, the baseline bound
#: stands: on large teams the detour bound's Dijkstra rows take a third of a second).
DETOUR_SHARE = 0.05


#: Agents per chunk of :func:`nearest_supporters`, with a clock check between chunks.
SUPPORTER_CHUNK = 256


def nearest_supporters(d_w: np.ndarray, starts: np.ndarray, goals: np.ndarray, own: np.ndarray, node: np.ndarray,
                       first: np.ndarray, deadline: Deadline | None = None):
    """Per edge (support entries ``node``, grouped from ``first``): the agent with the least detour to one of its
    support nodes, that detour, and the least detour of any other agent (a chunk of agents at a time)."""
    E = len(first)
    best = np.full(E, np.inf)
    second = np.full(E, np.inf)
    who = np.zeros(E, dtype=np.int64)
    columns = np.arange(E)
    for lo in range(0, len(starts), SUPPORTER_CHUNK):
        if deadline is not None:
            deadline.check()
        hi = min(len(starts), lo + SUPPORTER_CHUNK)
        # agent j's detour to each support entry's node, then per edge the least over its nodes
        detour = d_w[starts[lo:hi]][:, node] + d_w[goals[lo:hi]][:, node] - own[lo:hi, None]
        per_edge = np.minimum.reduceat(detour, first, axis=1)  # (chunk, E)
        if hi - lo > 1:
            two = np.argpartition(per_edge, 1, axis=0)[:2]
            one = np.where(per_edge[two[0], columns] <= per_edge[two[1], columns], two[0], two[1])
            other = np.where(one == two[0], two[1], two[0])
            chunk_best, chunk_second = per_edge[one, columns], per_edge[other, columns]
        else:
            one, chunk_best, chunk_second = np.zeros(E, dtype=np.int64), per_edge[0], np.full(E, np.inf)
        better = chunk_best < best
        second = np.where(better, np.minimum(best, chunk_second), np.minimum(second, chunk_best))
        who = np.where(better, one + lo, who)
        best = np.where(better, chunk_best, best)
    return who, best, second


def detour_bound(inst: Instance, deadline: Deadline | None = None) -> float:
    """A lower bound that prices what support costs the supporter: its detour to a support node.

    *Proof.* For a risky edge ``e`` and a mover ``k``, let ``D(e, k)`` be the least detour any other agent
    ``j`` makes to stand on a support node ``z`` of ``e``:
    ``min_{j != k, z in Z_e} d_w(s_j, z) + d_w(z, g_j) - d_w(s_j, g_j)``. In any plan, let ``tau`` be the
    largest ``D(e, k)`` over its supported crossings (0 if none). (a) The supporter of that crossing walks
    through ``z``, so its walk's ``w``-length exceeds ``d_w(s_j, g_j)`` by at least ``tau``; with the
    baseline bound's argument (module docstring) the plan costs at least ``LB + tau``, ``LB`` the baseline
    bound. (b) No crossing with ``D(e, k) > tau`` is supported, so by the same argument, with such an edge
    weighted ``c_e`` for agent ``k`` instead of ``w_e``, the plan costs at least
    ``L(tau) = sum_k d_{w^tau_k}(s_k, g_k)``, which does not grow with ``tau``. So for ``tau`` in
    ``[a, b)``, the plan costs at least ``max(LB + a, L(b))``; the optimum is at least the least of these
    over a partition of ``[0, U - LB)`` (:data:`DETOUR_THRESHOLDS` pieces), and of the naive cost ``U``,
    which a plan with ``tau >= U - LB`` cannot beat.

    Cost: Dijkstra from every start and goal, then per threshold one Dijkstra per distinct goal and one
    per agent that is the nearest supporter of some edge; the scan stops at the first piece whose
    ``L(b)`` is at most ``LB + a`` (on large teams with shared corridors the first). ``deadline.check()``
    between Dijkstra chunks and thresholds: a bound cut short is 0 (nothing proved; the caller keeps the
    bound it holds).
    """
    N = inst.num_agents
    w = heuristic_weight_array(inst)
    cost = inst.edge_cost
    edge, node = inst.support_index
    helps = w[edge] < cost[edge]
    edge, node = edge[helps], node[helps]
    sources = sorted(set(inst.starts) | set(inst.goals))
    row = {v: i for i, v in enumerate(sources)}
    try:
        d_w, _ = nominal_shortest_paths(inst, w, sources=sources, deadline=deadline or NO_DEADLINE)
        d_c, _ = nominal_shortest_paths(inst, sources=sources, deadline=deadline or NO_DEADLINE)
    except BudgetExceeded:
        return 0.0
    starts = np.array([row[s] for s in inst.starts])
    goals = np.array([row[g] for g in inst.goals])
    own = d_w[starts, list(inst.goals)]
    baseline, naive = float(own.sum()), float(d_c[starts, list(inst.goals)].sum())
    if N < 2 or not len(edge) or naive <= baseline:
        return baseline
    edges, first = np.unique(edge, return_index=True)
    try:
        nearest, nearest_detour, second_detour = nearest_supporters(d_w, starts, goals, own, node, first, deadline)
    except BudgetExceeded:
        return 0.0
    graph_weights = cost.copy()

    def weights(detours: np.ndarray, tau: float) -> np.ndarray:
        out = graph_weights.copy()
        supportable = edges[detours <= tau]
        out[supportable] = w[supportable]
        return out

    goal_list = list(inst.goals)

    def least_cost(tau: float) -> float:
        """``L(tau)``: agents that are no edge's nearest supporter share one weighting (one row per goal)."""
        common = weights(nearest_detour, tau)
        special = set(nearest[(nearest_detour <= tau) & (second_detour > tau)].tolist())
        plain = [k for k in range(N) if k not in special]
        total = 0.0
        if plain:
            distinct = sorted({goal_list[k] for k in plain})
            at = {g: i for i, g in enumerate(distinct)}
            rows, _ = nominal_shortest_paths(inst, common, sources=distinct)
            total += float(sum(rows[at[goal_list[k]], inst.starts[k]] for k in plain))
        for k in sorted(special):
            mine = np.where(nearest == k, second_detour, nearest_detour)
            total += float(nominal_shortest_paths(inst, weights(mine, tau), sources=[goal_list[k]])[0][0, inst.starts[k]])
        return total

    gap = naive - baseline
    cuts = [gap * i / DETOUR_THRESHOLDS for i in range(DETOUR_THRESHOLDS + 1)]
    best = naive
    try:
        for a, b in zip(cuts, cuts[1:]):
            if deadline is not None:
                deadline.check()
            least = least_cost(b)
            best = min(best, max(baseline + a, least))
            if least <= baseline + a:  # every later piece costs at least baseline + its (larger) start
                break
    except BudgetExceeded:
        return 0.0
    return max(baseline, best)
