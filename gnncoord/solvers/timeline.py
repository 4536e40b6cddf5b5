"""One time-indexed team plan with its per-step tables of risky crossings and supporters, and an agent's best response to it.

:class:`Timeline` holds a plan as positions ``(T + 1, N)`` and support flags ``(T, N)``, with, per step
and per risky edge (one whose support saves something), how many *active* agents cross it and how
many active supporters stand on its support nodes. An agent taken out (:meth:`Timeline.remove`) no
longer counts; :func:`best_response` then plans it against everyone else's fixed plan over time
(*concurrent repair*): a dynamic programme over the time-expanded graph of the agent's corridor,
where a move costs ``c~_e`` at the steps some active teammate supports ``e`` and ``c_e`` otherwise, and
supporting at node ``v`` in step ``t`` earns what it saves the crossings of that step that nobody else
supports, less ``c'``. The agent may wait for a supporter, support a teammate and then walk on;
after the last step everyone else stands still, so the agent walks its nominal shortest path home.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.sparse import csr_matrix

from ..arrays import ragged_range
from ..dynamics import joint_step, plan_positions
from ..instance import Instance
from .tables import CostTables

#: Relative slack under which two costs count as equal (the DP's choices, a kept improvement).
COST_TOLERANCE = 1e-9


@dataclasses.dataclass
class Geometry:
    """The instance's tables the timeline and the best responses share: risky columns, support sets, distances."""

    inst: Instance
    column_of_edge: np.ndarray  # (m,) risky column of an edge id, -1 for the edges support cannot cheapen
    saving: np.ndarray  # (R,) c_e - c~_e per column
    supports: csr_matrix  # (n, R): node z supports column r
    supported_by: csr_matrix  # the same, by column (R, n)
    tables: CostTables  # nominal distances to each agent's goal, and its path home
    start_dist: np.ndarray  # (N, n): nominal distance from the agent's start

    @classmethod
    def of(cls, inst: Instance, tables: CostTables, start_rows: np.ndarray, start_row: dict[int, int]) -> Geometry:
        """``start_rows``: nominal distance rows of the distinct starts, ``start_row`` a start's row."""
        cheaper = np.flatnonzero(inst.edge_reduced_cost < inst.edge_cost)
        column_of_edge = np.full(inst.num_edges, -1, dtype=np.int64)
        column_of_edge[cheaper] = np.arange(len(cheaper))
        edge, node = inst.support_index
        keep = column_of_edge[edge] >= 0
        supports = csr_matrix((np.ones(int(keep.sum())), (node[keep], column_of_edge[edge[keep]])),
                              shape=(inst.num_nodes, len(cheaper)))
        start_dist = start_rows[[start_row[s] for s in inst.starts]]
        return cls(inst, column_of_edge, inst.edge_cost[cheaper] - inst.edge_reduced_cost[cheaper], supports,
                   supports.T.tocsr(), tables, start_dist)

    def columns_at(self, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(i, r)`` for every column ``r`` that node ``nodes[i]`` supports (plain index arithmetic: scipy's
        fancy indexing costs a millisecond a call)."""
        indptr = self.supports.indptr
        counts = indptr[nodes + 1] - indptr[nodes]
        return np.repeat(np.arange(len(nodes)), counts), self.supports.indices[ragged_range(indptr[nodes], counts)]

    def support_nodes_of(self, columns: np.ndarray) -> np.ndarray:
        """The distinct support nodes of ``columns``."""
        indptr = self.supported_by.indptr
        counts = indptr[columns + 1] - indptr[columns]
        return np.unique(self.supported_by.indices[ragged_range(indptr[columns], counts)])


class Timeline:
    """A team plan over time with the crossing and supporter counts of its active agents (module docstring)."""

    def __init__(self, geometry: Geometry, positions: np.ndarray, supporting: np.ndarray):
        self.geo = geometry
        self.inst = geometry.inst
        self.positions = np.array(positions, dtype=np.int64)  # (T + 1, N)
        self.supporting = np.array(supporting, dtype=bool)  # (T, N)
        T, R = len(self.supporting), len(geometry.saving)
        self.crossing = np.zeros((T, R), dtype=np.int32)  # active agents crossing column r at step t
        self.cover = np.zeros((T, R), dtype=np.int32)  # active supporters on a support node of r at step t
        self.active = np.ones(self.inst.num_agents, dtype=bool)
        # every agent's crossings and supports at once (a team of thousands: no loop over agents)
        steps, _, columns = self.crossings()
        np.add.at(self.crossing, (steps, columns), 1)
        steps, columns = self.covered()
        np.add.at(self.cover, (steps, columns), 1)
        self.unsupported_cost = self.unsupported_costs()  # (N,): each agent's cost were nobody to support it

    @classmethod
    def from_plan(cls, geometry: Geometry, plan) -> Timeline:
        inst = geometry.inst
        actions = np.asarray(plan, dtype=np.int64).reshape(-1, inst.num_agents)
        return cls(geometry, plan_positions(inst, actions), actions == inst.num_nodes)

    def copy(self) -> Timeline:
        other = object.__new__(Timeline)
        other.geo, other.inst = self.geo, self.inst
        for name in ("positions", "supporting", "crossing", "cover", "active", "unsupported_cost"):
            setattr(other, name, getattr(self, name).copy())
        return other

    @property
    def steps(self) -> int:
        return len(self.supporting)

    def plan(self) -> list[list[int]]:
        """The joint actions (SPEC section 2's encoding)."""
        return np.where(self.supporting, self.inst.num_nodes, self.positions[1:]).tolist()

    def costs(self) -> np.ndarray:
        """Every agent's cost over the plan, by the one-step rule (:func:`~gnncoord.dynamics.joint_step`)."""
        if not self.steps:
            return np.zeros(self.inst.num_agents)
        actions = np.where(self.supporting, self.inst.num_nodes, self.positions[1:])
        return joint_step(self.inst, self.positions[:-1], actions).agent_costs.sum(axis=0)

    def team_cost(self) -> float:
        """The team cost by the one-step rule, from the tables (every agent active): each agent's moves at their
        nominal cost and its supports at ``c'``, less what a risky crossing saves at the steps some supporter
        stands on a support node of its edge. The same sum as :meth:`costs` (a test), without replaying the
        plan: O(T R) where the replay is O(T N) edge look-ups, so a search can judge every step by it."""
        supported = (self.crossing * (self.cover > 0)).sum(axis=0)
        return float(self.unsupported_cost.sum() - supported @ self.geo.saving)

    def unsupported_costs(self, agents=None) -> np.ndarray:
        """The cost of ``agents`` (default: all) were nobody to support them: their moves at nominal cost, their
        supports at ``c'``."""
        agents = np.arange(self.inst.num_agents) if agents is None else np.asarray(agents, dtype=np.int64)
        inst = self.inst
        before, after = self.positions[:-1, agents], self.positions[1:, agents]
        moving = (before != after) & ~self.supporting[:, agents]
        steps, which = np.nonzero(moving)
        out = np.bincount(which, weights=inst.edge_cost[inst.edge_between(before[steps, which], after[steps, which])],
                          minlength=len(agents))
        return out + inst.support_cost * self.supporting[:, agents].sum(axis=0)

    # ------------------------------------------------------------------ the tables
    def crossings(self, agents=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Steps, agents and columns of the risky crossings of ``agents`` (default: all, inactive ones too)."""
        agents = np.arange(self.inst.num_agents) if agents is None else np.asarray(agents, dtype=np.int64)
        before, after = self.positions[:-1, agents], self.positions[1:, agents]
        steps, which = np.nonzero((before != after) & ~self.supporting[:, agents])
        columns = self.geo.column_of_edge[self.inst.edge_between(before[steps, which], after[steps, which])]
        risky = columns >= 0
        return steps[risky], agents[which[risky]], columns[risky]

    def covered(self, agents=None) -> tuple[np.ndarray, np.ndarray]:
        """Steps and columns covered by the supports of ``agents`` (default: all; one entry per support node
        a supporter stands on)."""
        agents = np.arange(self.inst.num_agents) if agents is None else np.asarray(agents, dtype=np.int64)
        steps, which = np.nonzero(self.supporting[:, agents])
        at, columns = self.geo.columns_at(self.positions[steps, agents[which]])
        return steps[at], columns

    def add(self, k: int, sign: int = 1) -> None:
        """Count agent ``k``'s crossings and supports (``sign`` -1: stop counting them)."""
        steps, _, columns = self.crossings([k])
        np.add.at(self.crossing, (steps, columns), sign)
        steps, columns = self.covered([k])
        np.add.at(self.cover, (steps, columns), sign)
        self.active[k] = sign > 0

    def remove(self, k: int) -> None:
        self.add(k, -1)

    def insert(self, k: int, positions: np.ndarray, supporting: np.ndarray) -> None:
        """Give the inactive agent ``k`` a plan (``positions`` from its start, one more than ``supporting``),
        lengthening the timeline (everyone else standing still) if it is longer."""
        extra = len(supporting) - self.steps
        if extra > 0:
            self.positions = np.concatenate([self.positions, np.repeat(self.positions[-1:], extra, axis=0)])
            self.supporting = np.concatenate([self.supporting, np.zeros((extra, self.inst.num_agents), dtype=bool)])
            zeros = np.zeros((extra, self.crossing.shape[1]), dtype=np.int32)
            self.crossing = np.concatenate([self.crossing, zeros])
            self.cover = np.concatenate([self.cover, zeros])
        self.positions[:len(positions), k] = positions
        self.positions[len(positions):, k] = positions[-1]
        self.supporting[:, k] = False
        self.supporting[:len(supporting), k] = supporting
        self.unsupported_cost[k] = self.unsupported_costs([k])[0]
        self.add(k)

    def replacement_change(self, k: int, positions: np.ndarray, supporting: np.ndarray) -> float:
        """What the team cost would change by were the active agent ``k``'s plan replaced by ``positions`` (from its
        start, one more than ``supporting``), everyone else's standing; the timeline is left as it was. Only the
        table entries of ``k``'s old and new crossings and supports are read: O(their number), not O(T R). Steps
        past the timeline's end have no other supporter, so a crossing there saves nothing."""
        inst, geo = self.inst, self.geo
        positions = np.asarray(positions, dtype=np.int64)
        supporting = np.asarray(supporting, dtype=bool)
        before, after = positions[:-1], positions[1:]
        steps = np.flatnonzero((before != after) & ~supporting)
        edges = inst.edge_between(before[steps], after[steps])
        new_unsupported = float(inst.edge_cost[edges].sum() + inst.support_cost * supporting.sum())
        columns = geo.column_of_edge[edges]
        inside = (columns >= 0) & (steps < self.steps)
        new_cross = (steps[inside], columns[inside])
        own = np.flatnonzero(supporting[: self.steps])
        at, cols = geo.columns_at(positions[own])
        new_cover = (own[at], cols)
        old_steps, _, old_columns = self.crossings([k])
        old_cross = (old_steps, old_columns)
        old_cover = self.covered([k])
        touched_steps = np.concatenate([old_cross[0], old_cover[0], new_cross[0], new_cover[0]])
        touched_columns = np.concatenate([old_cross[1], old_cover[1], new_cross[1], new_cover[1]])
        flat = np.unique(touched_steps * len(geo.saving) + touched_columns)
        rows, cols = np.divmod(flat, max(len(geo.saving), 1))

        def saved() -> float:
            return float((self.crossing[rows, cols] * (self.cover[rows, cols] > 0)) @ geo.saving[cols])

        was = saved()
        np.add.at(self.crossing, old_cross, -1)
        np.add.at(self.cover, old_cover, -1)
        np.add.at(self.crossing, new_cross, 1)
        np.add.at(self.cover, new_cover, 1)
        now = saved()
        np.add.at(self.crossing, new_cross, -1)
        np.add.at(self.cover, new_cover, -1)
        np.add.at(self.crossing, old_cross, 1)
        np.add.at(self.cover, old_cover, 1)
        return (new_unsupported - float(self.unsupported_cost[k])) - (now - was)

    def compact(self) -> None:
        """Drop the steps in which nobody moves: positions stay as they were and their supports save nothing."""
        moving = (self.positions[1:] != self.positions[:-1]).any(axis=1)
        if moving.all():
            return
        idle_supporters = np.flatnonzero(self.supporting[~moving].any(axis=0))  # their supports there go, and c'
        self.positions = np.concatenate([self.positions[:1], self.positions[1:][moving]])
        self.supporting = self.supporting[moving]
        self.crossing = self.crossing[moving]
        self.cover = self.cover[moving]
        if len(idle_supporters):
            self.unsupported_cost[idle_supporters] = self.unsupported_costs(idle_supporters)

    # ------------------------------------------------------------------ what agents see
    def visited(self, k: int) -> np.ndarray:
        """The nodes agent ``k`` stands on over the plan."""
        return np.unique(self.positions[:, k])

    def support_nodes_needed(self, k: int) -> np.ndarray:
        """The support nodes of the risky edges agent ``k`` crosses."""
        return self.geo.support_nodes_of(np.unique(self.crossings([k])[2]))


@dataclasses.dataclass
class Response:
    """An agent's plan against the others' (its positions and support flags) and what it changes in the team cost."""

    positions: np.ndarray
    supporting: np.ndarray
    value: float  # its own cost less what its supports save the others


def best_response(timeline: Timeline, k: int, slack: float) -> Response:
    """The cheapest plan of the inactive agent ``k`` against the active agents' plans (module docstring),
    within its corridor: the nodes ``v`` with ``d(s_k, v) + d(v, g_k) <= d(s_k, g_k) + slack`` and the
    nodes of its current plan. Its plan is never dearer than the one it had: both walk home at
    nominal cost once support can no longer change anything in the corridor."""
    geo, inst = timeline.geo, timeline.inst
    n, cs = inst.num_nodes, inst.support_cost
    s = inst.starts[k]
    to_goal = geo.tables.naive[k]
    through = geo.start_dist[k] + to_goal
    inside = through <= through[s] + slack + COST_TOLERANCE
    inside[timeline.positions[:, k]] = True
    nodes = np.flatnonzero(inside)
    local = np.full(n, -1, dtype=np.int64)
    local[nodes] = np.arange(len(nodes))
    # the corridor's edges, both directions
    edges = np.flatnonzero(inside[inst.edge_u] & inside[inst.edge_v])
    src = np.concatenate([local[inst.edge_u[edges]], local[inst.edge_v[edges]]])
    dst = np.concatenate([local[inst.edge_v[edges]], local[inst.edge_u[edges]]])
    ids = np.concatenate([edges, edges])
    nominal = inst.edge_cost[ids]
    columns = geo.column_of_edge[ids]
    risky = np.flatnonzero(columns >= 0)
    reduced = inst.edge_reduced_cost[ids[risky]]
    covered = timeline.cover[:, columns[risky]] > 0  # (T, risky corridor moves)
    # what supporting at each corridor node earns per step: the crossings nobody else supports
    unsupported = (timeline.crossing * (timeline.cover == 0)) * geo.saving  # (T, R)
    gain = np.zeros((timeline.steps, len(nodes)))  # (T, corridor)
    if timeline.steps:
        # by index arithmetic over the corridor's (node, column) support pairs: scipy's row slicing of
        # ``supports`` cost over a quarter of a best response at 1,000 x 128 (cProfile)
        at, columns_there = geo.columns_at(nodes)
        wanted = unsupported.any(axis=0)[columns_there]
        np.add.at(gain, (slice(None), at[wanted]), unsupported[:, columns_there[wanted]])
    earn = cs - gain  # the value of supporting (negative where it pays)
    # After the last step at which support changes anything in the corridor, the agent walks home
    # (no dearer than any later walk); and where nothing changes over a stretch, the values settle.
    events = covered.any(axis=1) | (earn < 0).any(axis=1)
    T = int(np.flatnonzero(events)[-1]) + 1 if events.any() else 0
    value = np.empty((T + 1, len(nodes)))
    value[T] = to_goal[nodes]
    weight = nominal.copy()
    settled = False
    for t in range(T - 1, -1, -1):
        after = value[t + 1]
        if settled and not events[t]:
            value[t] = after
            continue
        weight[risky] = np.where(covered[t], reduced, nominal[risky])
        best = np.minimum(after, after + earn[t])
        np.minimum.at(best, src, weight + after[dst])
        value[t] = best
        settled = not events[t] and np.array_equal(best, after)
    # the plan, forward: prefer staying, then moving, then supporting, among equal values
    order = np.argsort(src, kind="stable")
    first = np.searchsorted(src[order], np.arange(len(nodes) + 1))
    positions = [s]
    supporting = []
    v = local[s]
    for t in range(T):
        target = value[t, v]
        tol = COST_TOLERANCE * max(1.0, abs(target))
        after = value[t + 1]
        if after[v] <= target + tol:
            supporting.append(False)
        else:
            chosen = -1
            for i in order[first[v]:first[v + 1]]:
                cost = nominal[i]
                if columns[i] >= 0 and timeline.cover[t, columns[i]] > 0:
                    cost = inst.edge_reduced_cost[ids[i]]
                if cost + after[dst[i]] <= target + tol:
                    chosen = dst[i]
                    break
            if chosen >= 0:
                v = chosen
                supporting.append(False)
            else:
                supporting.append(True)  # only supporting reaches the value
        positions.append(int(nodes[v]))
    home = geo.tables.path_home(k, positions[-1])[1:]
    positions += home
    supporting += [False] * len(home)
    return Response(np.array(positions, dtype=np.int64), np.array(supporting, dtype=bool), float(value[0, local[s]]))


__all__ = ["Geometry", "Timeline", "Response", "best_response", "COST_TOLERANCE"]
