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
from .clock import Deadline


def improve_support(inst: Instance, plan: list[list[int]], deadline: Deadline | None = None) -> list[list[int]]:
    """``plan`` with the support switches of the module docstring (a new list; the input is kept).

    Each step's switches change nobody's position, so the pass may stop after any step: once
    ``deadline`` has passed, the remaining steps are kept as they are (valid, never worse).
    """
    n, cs = inst.num_nodes, inst.support_cost
    risky = {}
    cost_of = {(u, v): c for u, v, c in inst.edges}
    for r in inst.risky_edges:
        if r.reduced_cost < cost_of[(r.u, r.v)]:
            risky[(r.u, r.v)] = (cost_of[(r.u, r.v)] - r.reduced_cost, frozenset(r.support_nodes))
    positions = list(inst.starts)
    out = []
    for t, joint in enumerate(plan):
        if deadline is not None and deadline.expired():
            out += [list(step) for step in plan[t:]]
            break
        joint = list(joint)
        crossings = []  # (saving, support nodes) of risky moves this step (a mover never supports itself)
        for v, a in zip(positions, joint):
            if a != n and a != v:
                edge = risky.get((min(v, a), max(v, a)))
                if edge is not None:
                    crossings.append(edge)
        supporters = [k for k, a in enumerate(joint) if a == n]
        if cs > 0:  # drop paid supporters that cover nobody
            wanted = frozenset().union(*(nodes for _, nodes in crossings))
            for k in supporters:
                if positions[k] not in wanted:
                    joint[k] = positions[k]
            supporters = [k for k in supporters if joint[k] == n]
        supported_at = {positions[k] for k in supporters}
        uncovered = [c for c in crossings if c[1].isdisjoint(supported_at)]
        if uncovered:
            _add_supporters(joint, positions, uncovered, cs, n)
        out.append(joint)
        positions = [p if a == n else a for p, a in zip(positions, joint)]
    return out


def _add_supporters(joint: list[int], positions: list[int], uncovered: list, cs: float, n: int) -> None:
    """Greedily turn idle agents into supporters while one saves more than ``c'`` (in ``joint``).

    Each round takes the idle agent whose node covers the largest saving of the uncovered crossings,
    the lowest-numbered one on a tie. Agents on one node gain the same, so gains are kept per node
    (a large team has thousands of idle agents): only the nodes of newly covered crossings change.
    """
    idle_at: dict[int, list[int]] = {}  # node -> idle agents there, in agent order
    for k, a in enumerate(joint):
        if a == positions[k]:
            idle_at.setdefault(a, []).append(k)
    crossings_at: dict[int, list[int]] = {}  # node -> uncovered crossings it could support, in order
    for i, (_, nodes) in enumerate(uncovered):
        for z in nodes:
            if z in idle_at:
                crossings_at.setdefault(z, []).append(i)
    covered = [False] * len(uncovered)

    def gain(z: int) -> float:
        return sum(uncovered[i][0] for i in crossings_at[z] if not covered[i])

    gains = {z: gain(z) for z in crossings_at}
    while gains:
        best = min(gains, key=lambda z: (-gains[z], idle_at[z][0]))
        if not gains[best] > cs:
            break
        k = idle_at[best].pop(0)
        joint[k] = n
        changed = set()
        for i in crossings_at[best]:
            if not covered[i]:
                covered[i] = True
                changed |= uncovered[i][1]
        for z in changed & gains.keys():
            gains[z] = gain(z)
        for z in [z for z in gains if not idle_at[z] or gains[z] <= 0]:
            del gains[z]
