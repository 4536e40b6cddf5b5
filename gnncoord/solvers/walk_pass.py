"""A plan post-pass: an agent whose walk helps nobody after some step goes home from there by its shortest path.

A greedy policy sometimes walks a helper away from home and never supports anyone on the way back, or supports
once and then wanders (``experiments/naive_losses.py`` counts these walks on ``data/shifted/``). For each agent
``k`` the pass tries a few *cuts*: keep ``k``'s plan up to step ``t``, then walk it home along its nominal
shortest path and let it wait there; everyone else's actions stand. The cut steps tried are 0 (the agent's naive
path) and the step after each support of ``k`` that covers a risky crossing, so a support that saved someone is
never cut away. A cut is kept only when it lowers the team's cost, the cheapest of an agent's cuts. With
``c' > 0``, supports that cover no crossing (the policy's, or those of a cut crosser's helper) become waits, and a
cut is judged with them gone. Agents are visited by their excess over their shortest path (largest first), pass
after pass, until a pass keeps nothing. So the pass never raises a plan's cost and never breaks its validity.

It loses nothing: the plan only changes when the replayed cost falls. What it does not find: a better
walk that is not a shortest path home (a later support, a supported crossing); that is a search's job
(:func:`~gnncoord.solvers.timeline.best_response`).
"""

from __future__ import annotations

import numpy as np

from ..dynamics import replay
from ..instance import Instance
from .clock import NO_DEADLINE, BudgetExceeded, Deadline
from .naive import AgentPaths, agent_paths
from .tables import CostTables
from .timeline import Geometry, Timeline

#: Relative slack under which a cut's cost counts as no better.
CUT_TOLERANCE = 1e-9


def cut_unpaid_walks(inst: Instance, plan, deadline: Deadline | None = None, *, paths: AgentPaths | None = None,
                     tables: CostTables | None = None) -> list[list[int]]:
    """``plan`` with the cuts of the module docstring (a new list; the input is kept). A plan that does not
    bring every agent home, a team of one, or an empty plan comes back unchanged. Once ``deadline`` has
    passed no further cut is tried: the plan so far is valid and no dearer than the input. ``paths`` (the naive
    plan's) and ``tables``: the caller's, where it has built them already; otherwise built here, on the clock.

    A cut is judged on the plan's :class:`~.timeline.Timeline` (:meth:`~.timeline.Timeline.replacement_change`
    reads only the cut agent's table entries); the result is replayed, and the input comes back should the replay
    not confirm the saving."""
    N = inst.num_agents
    actions = np.asarray(plan, dtype=np.int64).reshape(-1, N) if len(plan) else np.zeros((0, N), dtype=np.int64)
    unchanged = [list(map(int, step)) for step in actions]
    if not len(actions) or N < 2:
        return unchanged
    current = replay(inst, actions)
    if not current.reached:
        return unchanged
    clock = deadline or NO_DEADLINE
    try:  # a team of thousands: the tables alone may outlast the clock
        paths = paths or agent_paths(inst, clock)
        tables = tables or CostTables(inst, clock)
    except BudgetExceeded:
        return unchanged
    if clock.expired():  # the timeline of a team of thousands takes a while too
        return unchanged
    timeline = Timeline.from_plan(Geometry.of(inst, tables, paths.dist, paths.row), actions)
    saved = _drop_supports(timeline, *_idle_supports(timeline))
    changed = True
    while changed:
        changed = False
        for k in _by_excess(timeline, paths.costs):
            best, kept = -CUT_TOLERANCE * max(1.0, abs(current.cost)), None
            for t in _cut_steps(timeline, k):
                if deadline is not None and deadline.expired():
                    break
                candidate = _cut(timeline, k, t)
                if candidate is None:
                    continue
                change = _judge(timeline, k, candidate)
                if change < best:
                    best, kept = change, candidate
            if kept is not None:
                crossed = timeline.crossings([k])[0]
                _replace(timeline, k, *kept)
                saved += best
                _drop_supports(timeline, *_idle_supports(timeline, crossed))
                changed = True
            if deadline is not None and deadline.expired():
                changed = False
                break
    if saved == 0.0:
        return unchanged
    timeline.compact()  # the steps in which nobody moves: the cut agents' old wanders left some
    out = timeline.plan()
    rep = replay(inst, out)
    if not rep.reached or rep.cost >= current.cost - CUT_TOLERANCE * max(1.0, abs(current.cost)):
        return unchanged
    return out


def _judge(timeline: Timeline, k: int, candidate: tuple[np.ndarray, np.ndarray]) -> float:
    """What the team cost changes by were agent ``k``'s plan ``candidate``, with the supports that then cover
    nothing turned into waits (they cost ``c'`` for nothing): those can only be at the steps ``k`` used to cross."""
    change = timeline.replacement_change(k, *candidate)
    if timeline.inst.support_cost <= 0 or not timeline.supporting.any():
        return change
    crossed = timeline.crossings([k])[0]
    if not len(crossed):
        return change
    old = timeline.positions[:, k].copy(), timeline.supporting[:, k].copy()
    _replace(timeline, k, *candidate)
    idle = len(_idle_supports(timeline, crossed)[0])
    _replace(timeline, k, *old)
    return change - timeline.inst.support_cost * idle


def _replace(timeline: Timeline, k: int, positions: np.ndarray, supporting: np.ndarray) -> None:
    timeline.remove(k)
    timeline.insert(k, positions, supporting)


def _idle_supports(timeline: Timeline, steps: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Steps and agents of the supports (at ``steps``; default every step) that cover no risky crossing of their
    step. With ``c' > 0`` each costs ``c'`` for nothing; with ``c' = 0`` none is worth dropping (none is returned)."""
    if timeline.inst.support_cost <= 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if steps is None:
        at_step, agents = np.nonzero(timeline.supporting)
    else:
        steps = np.unique(steps[steps < timeline.steps])
        rows, agents = np.nonzero(timeline.supporting[steps])
        at_step = steps[rows]
    if not len(at_step):
        return at_step, agents
    which, columns = timeline.geo.columns_at(timeline.positions[at_step, agents])
    useful = np.zeros(len(at_step), dtype=bool)
    np.logical_or.at(useful, which, timeline.crossing[at_step[which], columns] > 0)
    return at_step[~useful], agents[~useful]


def _drop_supports(timeline: Timeline, steps: np.ndarray, agents: np.ndarray) -> float:
    """Turn these supports into waits (a supporter stands still, so nobody's position changes); returns the
    ``c'`` this saves."""
    for k in np.unique(agents).tolist():
        supporting = timeline.supporting[:, k].copy()
        supporting[steps[agents == k]] = False
        _replace(timeline, k, timeline.positions[:, k].copy(), supporting)
    return -timeline.inst.support_cost * len(steps)


def _by_excess(timeline: Timeline, shortest: np.ndarray) -> list[int]:
    """Agents by what their moves and supports cost above their shortest path's cost, largest first."""
    excess = timeline.costs() - shortest
    return [int(k) for k in np.lexsort((np.arange(len(excess)), -excess))]


def _cut_steps(timeline: Timeline, k: int) -> list[int]:
    """Agent ``k``'s cut steps, latest first: after each of its supports that covers some risky crossing, and 0."""
    steps, columns = timeline.covered([k])
    useful = np.unique(steps[timeline.crossing[steps, columns] > 0])
    return [int(t) + 1 for t in useful[::-1]] + [0]


def _cut(timeline: Timeline, k: int, t: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Agent ``k``'s plan that keeps its first ``t`` steps and then walks its shortest path home: its positions
    from its start and support flags; None when that is the plan it already has."""
    home = timeline.geo.tables.path_home(k, int(timeline.positions[t, k]))
    positions = np.concatenate([timeline.positions[:t + 1, k], np.asarray(home[1:], dtype=np.int64)])
    supporting = np.concatenate([timeline.supporting[:t, k], np.zeros(len(home) - 1, dtype=bool)])
    if _settled(positions, supporting) == _settled(timeline.positions[:, k], timeline.supporting[:, k]):
        return None
    return positions, supporting


def _settled(positions: np.ndarray, supporting: np.ndarray) -> tuple:
    """An agent's plan without the steps at its end in which it stands still and supports nobody (comparable)."""
    acting = np.flatnonzero((positions[1:] != positions[:-1]) | supporting)
    end = int(acting[-1]) + 1 if len(acting) else 0
    return tuple(positions[:end + 1].tolist()), tuple(supporting[:end].tolist())
