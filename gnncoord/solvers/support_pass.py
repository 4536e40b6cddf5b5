"""A plan post-pass: idle agents that stand on a support node support the risky crossings of that step.

Given any valid plan, at every step an agent that *stays* (its action is its own node) may switch
to ``support`` without moving: nothing else in the plan changes, every agent still ends the step
where it did, so the plan stays valid. It pays ``c'`` and lowers every uncovered risky crossing it
can support from ``c_e`` to ``c~_e``. With ``c' = 0`` every such switch is free, so the pass turns
every idle agent on some uncovered crossing's ``Z_e`` into a supporter; with ``c' > 0`` it adds
supporters greedily while one saves more than ``c'``, and it drops supporters that cover nothing.
So the pass never raises a plan's cost (the caller replays it to get the cost). Plans that run
sub-teams one after another leave many agents idle, so this often helps them.
"""

from __future__ import annotations

from ..instance import Instance


def improve_support(inst: Instance, plan: list[list[int]]) -> list[list[int]]:
    """``plan`` with the support switches of the module docstring (a new list; the input is kept)."""
    n, cs = inst.num_nodes, inst.support_cost
    risky = {}
    cost_of = {(u, v): c for u, v, c in inst.edges}
    for r in inst.risky_edges:
        if r.reduced_cost < cost_of[(r.u, r.v)]:
            risky[(r.u, r.v)] = (cost_of[(r.u, r.v)] - r.reduced_cost, frozenset(r.support_nodes))
    positions = list(inst.starts)
    out = []
    for joint in plan:
        joint = list(joint)
        crossings = []  # (saving, support nodes, mover) of risky moves this step
        for k, (v, a) in enumerate(zip(positions, joint)):
            if a != n and a != v:
                edge = risky.get((min(v, a), max(v, a)))
                if edge is not None:
                    crossings.append((edge[0], edge[1], k))
        supporters = [k for k, a in enumerate(joint) if a == n]
        if cs > 0:  # drop paid supporters that cover nobody
            for k in supporters:
                if not any(positions[k] in nodes and mover != k for _, nodes, mover in crossings):
                    joint[k] = positions[k]
            supporters = [k for k in supporters if joint[k] == n]
        uncovered = [c for c in crossings if not any(positions[s] in c[1] and s != c[2] for s in supporters)]
        idle = [k for k, a in enumerate(joint) if a == positions[k]]
        while uncovered and idle:
            best, best_gain = None, cs
            for k in idle:
                gain = sum(saving for saving, nodes, mover in uncovered if positions[k] in nodes and mover != k)
                if gain > best_gain:
                    best, best_gain = k, gain
            if best is None:
                break
            joint[best] = n
            idle.remove(best)
            uncovered = [c for c in uncovered if not (positions[best] in c[1] and c[2] != best)]
        out.append(joint)
        positions = [p if a == n else a for p, a in zip(positions, joint)]
    return out
