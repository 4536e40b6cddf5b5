"""A plan post-pass: an agent whose walk helps nobody after some step goes home from there by its shortest path.

A greedy policy sometimes walks a helper away from home and never supports anyone on the way back, or supports
once and then wanders (``experiments/naive_losses.py`` counts these walks on ``data/shifted/``). For each agent
``k`` the pass tries a few *cuts*: keep ``k``'s plan up to step ``t``, then walk it home along its nominal
shortest path and let it wait there; everyone else's actions stand. The cut steps tried are 0 (the agent's naive
path) and the step after each support of ``k`` that covers a risky crossing, so a support that saved someone is
never cut away. The whole team is replayed through the dynamics and a cut is kept only when it lowers the team's
cost, the cheapest of an agent's cuts. Agents are visited by their excess over their shortest path (largest
first), pass after pass, until a pass keeps nothing. So the pass never raises a plan's cost and never breaks its validity.

It loses nothing: the plan only changes when the replayed cost falls. What it does not find: a better
walk that is not a shortest path home (a later support, a supported crossing); that is a search's job
(:func:`~gnncoord.solvers.timeline.best_response`).
"""

from __future__ import annotations

import numpy as np

from ..arrays import ragged_range
from ..dynamics import joint_step, plan_positions, replay
from ..instance import Instance
from .clock import Deadline
from .tables import goal_trees

#: Relative slack under which a cut's cost counts as no better.
CUT_TOLERANCE = 1e-9


def cut_unpaid_walks(inst: Instance, plan, deadline: Deadline | None = None) -> list[list[int]]:
    """``plan`` with the cuts of the module docstring (a new list; the input is kept). A plan that does not
    bring every agent home, a team of one, or an empty plan comes back unchanged. Once ``deadline`` has
    passed no further cut is tried: the plan so far is valid and no dearer than the input."""
    N = inst.num_agents
    actions = np.asarray(plan, dtype=np.int64).reshape(-1, N) if len(plan) else np.zeros((0, N), dtype=np.int64)
    if not len(actions) or N < 2:
        return [list(map(int, step)) for step in actions]
    current = replay(inst, actions)
    if not current.reached:
        return [list(map(int, step)) for step in actions]
    best = current.cost
    trees = goal_trees(inst)
    changed = True
    while changed:
        changed = False
        for k in _by_excess(inst, actions, trees):
            kept = None
            for t in _cut_steps(inst, actions, k):
                if deadline is not None and deadline.expired():
                    break
                candidate = _cut(inst, actions, k, t, trees)
                if candidate is None:
                    continue
                cost = replay(inst, candidate).cost
                if cost < best - CUT_TOLERANCE * max(1.0, abs(best)):
                    kept, best = candidate, cost
            if kept is not None:
                actions, changed = kept, True
            if deadline is not None and deadline.expired():
                return [list(map(int, step)) for step in actions]
    return [list(map(int, step)) for step in actions]


def _by_excess(inst: Instance, actions: np.ndarray, trees) -> list[int]:
    """Agents by what their moves and supports cost above their shortest path's cost, largest first."""
    positions = plan_positions(inst, actions)
    paid = joint_step(inst, positions[:-1], actions).agent_costs.sum(axis=0)
    rows = trees.row_of_agent
    shortest = trees.dist[rows, np.asarray(inst.starts, dtype=np.int64)]
    excess = paid - shortest
    return [int(k) for k in np.lexsort((np.arange(inst.num_agents), -excess))]


def _cut_steps(inst: Instance, actions: np.ndarray, k: int) -> list[int]:
    """Agent ``k``'s cut steps, latest first: after each of its supports that covers some risky crossing, and 0."""
    n = inst.num_nodes
    positions = plan_positions(inst, actions)
    own = np.flatnonzero(actions[:, k] == n)
    if not len(own):
        return [0]
    # the risky moves of the steps at which k supports, and their support nodes
    steps, movers = np.nonzero((actions[own] != n) & (actions[own] != positions[own]))
    steps = own[steps]
    edges = inst.edge_between(positions[steps, movers], actions[steps, movers])
    cheaper = np.zeros(len(edges), dtype=bool)
    found = edges >= 0
    cheaper[found] = inst.edge_reduced_cost[edges[found]] < inst.edge_cost[edges[found]]
    steps, edges = steps[cheaper], edges[cheaper]
    indptr = inst.support_indptr
    counts = indptr[edges + 1] - indptr[edges]
    nodes = inst.support_index[1][ragged_range(indptr[edges], counts)]
    covered = np.unique(np.repeat(steps, counts) * n + nodes)
    useful = own[np.isin(own * n + positions[own, k], covered)]
    return [int(t) + 1 for t in useful[::-1]] + [0]


def _cut(inst: Instance, actions: np.ndarray, k: int, t: int, trees) -> np.ndarray | None:
    """The plan in which agent ``k`` keeps its actions before step ``t`` and then walks its shortest path home;
    None when that is the plan it already has."""
    positions = plan_positions(inst, actions)
    row = trees.row_of_agent[k]
    path = []
    v = int(positions[t, k])
    while True:
        nxt = int(trees.pred[row, v])
        if nxt < 0:
            break
        path.append(nxt)
        v = nxt
    T = len(actions)
    length = max(T, t + len(path))
    out = np.empty((length, inst.num_agents), dtype=np.int64)
    out[:T] = actions
    out[T:] = positions[-1]  # everyone else waits where the plan left them
    out[t:, k] = v  # then k waits on its goal
    out[t: t + len(path), k] = path
    if length == T and np.array_equal(out[:, k], actions[:, k]):
        return None
    # steps at the end where everyone waits cost nothing: drop them
    tail = length
    final = plan_positions(inst, out)
    while tail > 0 and np.array_equal(final[tail - 1], final[tail]) and not (out[tail - 1] == inst.num_nodes).any():
        tail -= 1
    return out[:tail]
