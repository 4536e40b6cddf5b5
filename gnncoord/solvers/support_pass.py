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

import numpy as np

from ..dynamics import plan_positions
from ..instance import Instance
from .clock import Deadline


def improve_support(inst: Instance, plan: list[list[int]], deadline: Deadline | None = None) -> list[list[int]]:
    """``plan`` with the support switches of the module docstring (a new list; the input is kept).

    Each step's switches change nobody's position, so the pass may stop after any step: once
    ``deadline`` has passed, the remaining steps are kept as they are (valid, never worse). The risky
    crossings of every step are found at once (arrays); only the steps with one (or, with ``c' > 0``,
    with a supporter) are visited, and there only the idle agents on the support nodes that matter.
    """
    n, cs = inst.num_nodes, inst.support_cost
    out = [list(step) for step in plan]
    T, N = len(plan), inst.num_agents
    if not T or not N:
        return out
    actions = np.asarray(plan, dtype=np.int64).reshape(T, N)
    supporting = actions == n
    before = plan_positions(inst, actions)[:-1]  # the switches move nobody: the input's positions hold
    steps, movers = np.nonzero(~supporting & (actions != before))  # by step, then agent (the pass's order)
    edges = inst.edge_between(before[steps, movers], actions[steps, movers])
    cheaper = inst.edge_reduced_cost < inst.edge_cost
    risky = (edges >= 0) & cheaper[np.maximum(edges, 0)]
    steps, edges = steps[risky], edges[risky]
    indptr, nodes = inst.support_indptr, inst.support_index[1]
    crossing_of: dict[int, tuple[float, frozenset]] = {}  # edge -> (saving, support nodes), for the edges crossed
    visit = np.zeros(T, dtype=bool)
    visit[steps] = True
    if cs > 0:
        visit |= supporting.any(axis=1)
    first = np.searchsorted(steps, np.arange(T + 1))
    for t in np.flatnonzero(visit).tolist():
        if deadline is not None and deadline.expired():
            break
        joint, at = out[t], before[t]
        crossings = []  # (saving, support nodes) of risky moves this step (a mover never supports itself)
        for e in edges[first[t]:first[t + 1]].tolist():
            if e not in crossing_of:
                crossing_of[e] = (float(inst.edge_cost[e] - inst.edge_reduced_cost[e]),
                                  frozenset(nodes[indptr[e]:indptr[e + 1]].tolist()))
            crossings.append(crossing_of[e])
        supporters = np.flatnonzero(supporting[t]).tolist()
        if cs > 0:  # drop paid supporters that cover nobody
            wanted = frozenset().union(*(z for _, z in crossings))
            for k in supporters:
                if int(at[k]) not in wanted:
                    joint[k] = int(at[k])
            supporters = [k for k in supporters if joint[k] == n]
        supported_at = {int(at[k]) for k in supporters}
        uncovered = [c for c in crossings if c[1].isdisjoint(supported_at)]
        if uncovered:
            _add_supporters(joint, at, uncovered, cs, n)
    return out


def _add_supporters(joint: list[int], at: np.ndarray, uncovered: list, cs: float, n: int) -> None:
    """Greedily turn idle agents into supporters while one saves more than ``c'`` (in ``joint``).

    Each round takes the idle agent whose node covers the largest saving of the uncovered crossings,
    the lowest-numbered one on a tie. Agents on one node gain the same, so gains are kept per node
    (a large team has thousands of idle agents): only the nodes of newly covered crossings change.
    Only the idle agents on those crossings' support nodes are looked at (``at``: everyone's node).
    """
    wanted = np.fromiter(frozenset().union(*(z for _, z in uncovered)), dtype=np.int64)
    idle = np.flatnonzero((np.asarray(joint, dtype=np.int64) == at) & np.isin(at, wanted))
    idle_at: dict[int, list[int]] = {}  # node -> idle agents there, in agent order
    for k, a in zip(idle.tolist(), at[idle].tolist()):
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
