"""The classical exact method: an explicit joint state graph searched with binary-heap Dijkstra.

Faithful to the literature: every joint position is a vertex and every joint action an edge, for any
team size, all built before the search starts. Construction is vectorised with numpy (states are
expanded in chunks, agent by agent, so only real joint actions are enumerated) and the graph is stored
in CSR form; the search pops states from a ``heapq`` binary heap and relaxes a state's out-edges in one
numpy operation. Its size is known before building, so it refuses up front when it would not fit.
"""

from __future__ import annotations

import heapq
import time

import numpy as np

from ..dynamics import decode_states, encode_states, joint_step
from ..instance import Instance
from .base import SolveResult, finish
from .clock import BudgetExceeded, Deadline

#: Bytes per stored transition: int64 target + float64 cost (build temporaries are per chunk).
BYTES_PER_TRANSITION = 16
DEFAULT_MEMORY_BUDGET = 4 * 2**30
_CHUNK_TRANSITIONS = 1 << 20


def option_table(inst: Instance) -> tuple[np.ndarray, np.ndarray]:
    """``(n, D)`` padded per-node action lists (neighbours, stay, support) and their lengths."""
    n = inst.num_nodes
    counts = inst.degrees + 2
    table = np.full((n, int(counts.max())), -1, dtype=np.int64)
    for v in range(n):
        opts = [*inst.neighbors[v].tolist(), v, n]
        table[v, : len(opts)] = opts
    return table, counts


def jsg_size(inst: Instance) -> tuple[int, int]:
    """``(joint states, joint transitions)`` of the explicit JSG, computed without building it."""
    n, N = inst.num_nodes, inst.num_agents
    per_agent = int((inst.degrees + 2).sum())
    return n**N, per_agent**N


def expand(inst: Instance, states: np.ndarray, table: np.ndarray, counts: np.ndarray):
    """Every ``(source state, joint action)`` pair of ``states``, grouped by source in order."""
    N = inst.num_agents
    positions = decode_states(states, inst.num_nodes, N)
    source = np.arange(len(states))
    actions = np.zeros((len(states), 0), dtype=np.int64)
    for k in range(N):
        cnt = counts[positions[:, k]]
        rows = np.repeat(np.arange(len(source)), cnt)
        within = np.arange(len(rows)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        chosen = table[positions[rows, k], within]
        positions, source = positions[rows], source[rows]
        actions = np.concatenate([actions[rows], chosen[:, None]], axis=1)
    return source, positions, actions


def solve_jsg(inst: Instance, *, time_limit: float | None = None,
              memory_budget: int = DEFAULT_MEMORY_BUDGET, **_ignored) -> SolveResult:
    started = time.perf_counter()
    deadline = Deadline(time_limit, "jsg")
    n, N = inst.num_nodes, inst.num_agents
    num_states, num_transitions = jsg_size(inst)
    # Stored CSR arrays, plus per-state bookkeeping, plus one chunk's temporaries (~40 B/row/agent).
    need = num_transitions * BYTES_PER_TRANSITION + num_states * (8 * N + 40) + _CHUNK_TRANSITIONS * 40 * N
    if need > memory_budget or num_states >= 2**62:
        raise BudgetExceeded(
            f"jsg: the joint state graph has {num_states:,} states and {num_transitions:,} transitions "
            f"(~{need / 2**30:.1f} GiB), over the memory budget of {memory_budget / 2**30:.1f} GiB")

    table, counts = option_table(inst)
    # Build: CSR rows are joint states in index order.
    per_state = np.ones(num_states, dtype=np.int64)
    all_positions = decode_states(np.arange(num_states), n, N)
    for k in range(N):
        per_state *= counts[all_positions[:, k]]
    del all_positions
    indptr = np.concatenate([[0], np.cumsum(per_state)])
    target = np.empty(num_transitions, dtype=np.int64)
    weight = np.empty(num_transitions, dtype=np.float64)
    lo = 0
    while lo < num_states:
        deadline.check()
        hi = int(np.searchsorted(indptr, indptr[lo] + _CHUNK_TRANSITIONS, side="right")) - 1
        hi = min(max(hi, lo + 1), num_states)
        source, positions, actions = expand(inst, np.arange(lo, hi), table, counts)
        out = joint_step(inst, positions, actions)
        target[indptr[lo] : indptr[hi]] = encode_states(out.next_positions, n)
        weight[indptr[lo] : indptr[hi]] = out.team_cost
        lo = hi
    build_s = time.perf_counter() - started

    start = int(encode_states(np.array(inst.starts), n))
    goal = int(encode_states(np.array(inst.goals), n))
    dist = np.full(num_states, np.inf)
    pred = np.full(num_states, -1, dtype=np.int64)
    done = np.zeros(num_states, dtype=bool)
    dist[start] = 0.0
    heap = [(0.0, start)]
    pops = 0
    while heap:
        d, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        pops += 1
        if u == goal:
            break
        if pops % 1024 == 0:
            deadline.check()
        nbr = target[indptr[u] : indptr[u + 1]]
        cand = d + weight[indptr[u] : indptr[u + 1]]
        before = dist[nbr]
        np.minimum.at(dist, nbr, cand)
        improved = np.unique(nbr[dist[nbr] < before])
        pred[improved] = u
        for v in improved.tolist():
            heapq.heappush(heap, (float(dist[v]), v))
    if not done[goal]:
        raise AssertionError("jsg: goal state unreachable although every goal is reachable")

    chain = [goal]
    while chain[-1] != start:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()
    plan = [cheapest_action(inst, a, b, table, counts) for a, b in zip(chain, chain[1:])]
    stats = {"states": num_states, "transitions": num_transitions, "expanded": pops,
             "build_s": build_s, "search_s": time.perf_counter() - started - build_s}
    return finish(inst, "jsg", plan, optimal=True, started=started, claimed_cost=float(dist[goal]),
                  stats=stats)


def cheapest_action(inst: Instance, a: int, b: int, table: np.ndarray, counts: np.ndarray) -> list[int]:
    """A joint action taking joint state ``a`` to ``b`` at the least team cost."""
    _, positions, actions = expand(inst, np.array([a]), table, counts)
    out = joint_step(inst, positions, actions)
    hits = np.flatnonzero(encode_states(out.next_positions, inst.num_nodes) == b)
    return actions[hits[np.argmin(out.team_cost[hits])]].tolist()
