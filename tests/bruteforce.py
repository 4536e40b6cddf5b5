"""An independent brute-force optimum for tiny instances, sharing no code with gnncoord's dynamics.

The one-step rule is re-implemented here from SPEC section 1 in plain Python, and the optimum is
found by Bellman-Ford value iteration over every joint state and every joint action.
"""

from __future__ import annotations

import itertools
import math


def step_cost(inst, positions, actions):
    """Team cost of one joint step, straight from SPEC section 1 (``None`` if an action is invalid)."""
    n = inst.num_nodes
    cost_of = {}
    for u, v, c in inst.edges:
        cost_of[(u, v)] = cost_of[(v, u)] = c
    risky = {}
    for r in inst.risky_edges:
        risky[(r.u, r.v)] = risky[(r.v, r.u)] = r
    total = 0.0
    for k, (v, a) in enumerate(zip(positions, actions)):
        if a == n:
            total += inst.support_cost
        elif a == v:
            pass
        elif (v, a) in cost_of:
            r = risky.get((v, a))
            helped = r is not None and any(
                other != k and actions[other] == n and positions[other] in r.support_nodes
                for other in range(len(positions)))
            total += r.reduced_cost if helped else cost_of[(v, a)]
        else:
            return None
    return total


def next_positions(inst, positions, actions):
    n = inst.num_nodes
    return tuple(v if a == n else a for v, a in zip(positions, actions))


def brute_force_optimum(inst) -> float:
    n, N = inst.num_nodes, inst.num_agents
    options = {v: [*inst.neighbors[v].tolist(), v, n] for v in range(n)}
    states = list(itertools.product(range(n), repeat=N))
    value = {s: math.inf for s in states}
    value[tuple(inst.goals)] = 0.0
    transitions = {}
    for s in states:
        best = {}
        for acts in itertools.product(*(options[v] for v in s)):
            c = step_cost(inst, s, acts)
            t = next_positions(inst, s, acts)
            if t != s and c < best.get(t, math.inf):
                best[t] = c
        transitions[s] = best
    for _ in range(len(states)):
        changed = False
        for s in states:
            for t, c in transitions[s].items():
                if c + value[t] < value[s] - 1e-12:
                    value[s] = c + value[t]
                    changed = True
        if not changed:
            break
    return value[tuple(inst.starts)]
