"""SPEC's one-step rule and plan replay: the single source of truth for every cost in the project.

Action encoding (SPEC section 2): for an agent at ``v``, action ``j < n`` means "end the step at
``j``" (``j == v`` is stay, a neighbour is a move) and ``j == n`` is support.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arrays import ragged_range
from .instance import Instance

#: Default episode length per node. Optimal (jsg) plans measured on the seed's paper graphs and on
#: 300 random instances up to 30 nodes used at most 1.8 n steps (tests/test_envs.py re-checks it).
STEPS_PER_NODE = 4


def default_max_steps(inst: Instance) -> int:
    """The default truncation horizon of an episode on ``inst``: ``4 * num_nodes``."""
    return STEPS_PER_NODE * inst.num_nodes


class InvalidActionError(ValueError):
    """An action that is neither stay, support nor a move to a neighbour."""


@dataclass(frozen=True)
class StepOutcome:
    """Result of :func:`joint_step`; leading dimensions are those of the inputs' batch shape."""

    next_positions: np.ndarray  # (..., N) int
    agent_costs: np.ndarray  # (..., N) float
    cc: np.ndarray  # (...) int: supported risky traversals
    rc: np.ndarray  # (...) int: unsupported risky traversals
    invalid: np.ndarray  # (..., N) bool: actions that were not allowed (agent stayed, paid 0)
    supported: np.ndarray  # (..., N) bool: risky moves some teammate supported (they paid the reduced cost)

    @property
    def team_cost(self) -> np.ndarray:
        return self.agent_costs.sum(axis=-1)


@dataclass(frozen=True)
class EdgeTables:
    """The sparse tables :func:`joint_step_batched` reads, for one or several graphs.

    ``stride`` (``V``) bounds every node id. Graph ``g``'s edge ``{lo, hi}`` (``lo < hi``) has the key
    ``(g * V + lo) * V + hi``; ``keys`` is sorted and ``ids`` gives each key's *global* edge id into
    the flat ``(E,)`` arrays (``-1``: a padding key, whose ``lo == hi`` no move can ask for). The
    support nodes of global edge ``e`` are ``support_node[support_start[e]:][:support_count[e]]``
    (graph-local node ids). Memory is O(E + support entries): nothing is ``V x V``.
    """

    stride: int
    keys: np.ndarray  # (K,) int64, sorted
    ids: np.ndarray  # (K,) int64
    cost: np.ndarray  # (E,) float
    reduced_cost: np.ndarray  # (E,) float
    risky: np.ndarray  # (E,) bool
    support_start: np.ndarray  # (E,) int64
    support_count: np.ndarray  # (E,) int64
    support_node: np.ndarray  # (P,) int64

    def edge(self, graph: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Global edge ids of ``{u, v}`` in graph ``graph`` (broadcast), -1 where there is none."""
        V = self.stride
        query = (graph * V + np.minimum(u, v)) * V + np.maximum(u, v)
        at = np.minimum(np.searchsorted(self.keys, query), len(self.keys) - 1)
        return np.where(self.keys[at] == query, self.ids[at], -1)


def edge_tables(inst: Instance) -> EdgeTables:
    """``inst``'s :class:`EdgeTables` (graph 0, stride ``n``), built once and kept on the instance."""
    tables = inst.__dict__.get("_edge_tables")
    if tables is None:
        keys, ids = inst._edge_keys
        cost, reduced, risky = inst.edge_cost, inst.edge_reduced_cost, inst.edge_risky
        ptr = inst.support_indptr
        start, count = ptr[:-1], np.diff(ptr)
        if inst.num_edges == 0:  # a graph of isolated nodes: one dummy edge that no move can find
            keys, ids = np.zeros(1, dtype=np.int64), np.full(1, -1, dtype=np.int64)
            cost, reduced, risky = np.ones(1), np.ones(1), np.zeros(1, dtype=bool)
            start, count = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
        tables = EdgeTables(inst.num_nodes, keys, ids, cost, reduced, risky, start, count, inst.support_index[1])
        inst.__dict__["_edge_tables"] = tables
    return tables


def joint_step(inst: Instance, positions: np.ndarray, actions: np.ndarray) -> StepOutcome:
    """Apply one joint step to a batch of joint states at once.

    ``positions`` and ``actions`` are integer arrays of the same shape ``(..., N)``. A mover along a
    risky edge ``e`` pays ``c~_e`` when some *other* agent takes ``support`` this step from a node of
    ``Z_e``; a mover never supports in the same step, so "other" holds by construction, and one
    supporter covers every traversal it can support.
    """
    positions = np.asarray(positions, dtype=np.int64)
    actions = np.asarray(actions, dtype=np.int64)
    if positions.shape != actions.shape:
        raise ValueError(f"positions {positions.shape} and actions {actions.shape} differ in shape")
    # One rule for the whole project: every row is the same instance (graph 0), seen by joint_step_batched.
    shape = positions.shape
    flat_pos = positions.reshape(-1, shape[-1])
    rows = flat_pos.shape[0]
    out = joint_step_batched(
        flat_pos, actions.reshape(-1, shape[-1]), num_nodes=np.full(rows, inst.num_nodes),
        tables=edge_tables(inst), graph_of_row=np.zeros(rows, dtype=np.int64),
        support_cost=np.full(rows, inst.support_cost), agent_valid=np.ones(flat_pos.shape, dtype=bool))
    return StepOutcome(
        next_positions=out.next_positions.reshape(shape), agent_costs=out.agent_costs.reshape(shape),
        cc=out.cc.reshape(shape[:-1]), rc=out.rc.reshape(shape[:-1]), invalid=out.invalid.reshape(shape),
        supported=out.supported.reshape(shape))


def joint_step_batched(positions: np.ndarray, actions: np.ndarray, *, num_nodes: np.ndarray,
                       tables: EdgeTables, graph_of_row: np.ndarray, support_cost: np.ndarray,
                       agent_valid: np.ndarray) -> StepOutcome:
    """:func:`joint_step` for ``B`` rows, each a state of one of the graphs of ``tables``.

    Row ``b`` is a state of graph ``graph_of_row[b]``: ``positions`` / ``actions`` / ``agent_valid``
    are ``(B, A)`` (agents past the row's team size have ``agent_valid`` False and do nothing);
    ``num_nodes``, ``graph_of_row`` and ``support_cost`` are ``(B,)``; node ids are row-local. A
    mover is supported when some supporter of its row stands on a support node of its edge; a
    mover never supports in the same step, so the supporter is always *another* agent. This is the
    project's only implementation of the rule: :func:`joint_step` calls it. Work and memory are
    O(B A) plus the support entries of the risky edges being crossed.
    """
    B, A = positions.shape
    n = num_nodes[:, None]
    support = (actions == n) & agent_valid
    in_range = (actions >= 0) & (actions < n)
    target = np.where(in_range, actions, positions)
    stay = in_range & (target == positions)
    edge = np.where(in_range & ~stay, tables.edge(graph_of_row[:, None], positions, target), -1)
    move = in_range & ~stay & (edge >= 0) & agent_valid
    invalid = ~(support | stay | move) & agent_valid

    safe_edge = np.where(move, edge, 0)
    risky_move = move & tables.risky[safe_edge]
    supported = np.zeros((B, A), dtype=bool)
    who = np.nonzero(support)
    if len(who[0]):
        V = tables.stride
        supporter_keys = np.unique(who[0] * V + positions[who])  # (row, node) with a supporter
        movers = np.flatnonzero(risky_move)
        e = safe_edge.ravel()[movers]
        count = tables.support_count[e]
        owner = np.repeat(np.arange(len(movers)), count)
        offsets = np.cumsum(count) - count
        entry = np.arange(int(count.sum()), dtype=np.int64) - np.repeat(offsets, count) + np.repeat(
            tables.support_start[e], count)
        cand = (movers // A)[owner] * V + tables.support_node[entry]
        at = np.minimum(np.searchsorted(supporter_keys, cand), len(supporter_keys) - 1)
        hit = supporter_keys[at] == cand
        supported.ravel()[movers] = np.bincount(owner[hit], minlength=len(movers)) > 0

    move_cost = np.where(supported, tables.reduced_cost[safe_edge], tables.cost[safe_edge])
    agent_costs = np.where(move, move_cost, 0.0) + np.where(support, support_cost[:, None], 0.0)
    return StepOutcome(
        next_positions=np.where(move, target, positions),
        agent_costs=agent_costs,
        cc=supported.sum(axis=-1),
        rc=(risky_move & ~supported).sum(axis=-1),
        invalid=invalid,
        supported=supported,
    )


def neighbour_mask(lo: np.ndarray, hi: np.ndarray, neighbour: np.ndarray, width: int) -> np.ndarray:
    """``(K, width)`` bool, row ``i`` True at the nodes ``neighbour[lo[i]:hi[i]]`` (CSR rows):
    O(K width) to allocate, O(sum of the rows' lengths) to fill."""
    lo, hi = np.asarray(lo, dtype=np.int64).ravel(), np.asarray(hi, dtype=np.int64).ravel()
    mask = np.zeros((len(lo), width), dtype=bool)
    deg = hi - lo
    rows = np.repeat(np.arange(len(lo)), deg)
    entry = ragged_range(lo, deg)
    mask[rows, neighbour[entry]] = True
    return mask


def action_mask(inst: Instance, positions: np.ndarray) -> np.ndarray:
    """``(..., N, n + 1)`` bool, True = allowed: neighbours, own node (stay) and support."""
    positions = np.asarray(positions, dtype=np.int64)
    n = inst.num_nodes
    indptr, neighbour, _ = inst.csr
    mask = neighbour_mask(indptr[positions], indptr[positions + 1], neighbour, n + 1)
    mask[np.arange(positions.size), positions.ravel()] = True
    mask[:, n] = True
    return mask.reshape(positions.shape + (n + 1,))


@dataclass(frozen=True)
class Replay:
    """What a plan does when replayed from the instance's starts."""

    cost: float
    steps: int
    cc: int
    rc: int
    invalid: int
    reached: bool  # every agent stands on its goal after the last step
    positions: np.ndarray  # (steps + 1, N) trajectory, starts first


def plan_positions(inst: Instance, actions: np.ndarray) -> np.ndarray:
    """Every agent's node before and after each joint action, ``(T + 1, N)`` from the starts, for ``actions``
    ``(T, N)`` in SPEC's encoding (a supporter stands still). No action is checked: :func:`replay` does that."""
    positions = np.empty((len(actions) + 1, inst.num_agents), dtype=np.int64)
    positions[0] = inst.starts
    for t, step in enumerate(actions):
        positions[t + 1] = np.where(step == inst.num_nodes, positions[t], step)
    return positions


def replay(inst: Instance, plan, *, strict: bool = True) -> Replay:
    """Replay ``plan`` (a list of joint actions) through :func:`joint_step`.

    With ``strict`` (the default) an invalid action raises :class:`InvalidActionError` naming the
    step and agent; otherwise it is counted and the agent stays, as in the environment.
    """
    plan = np.asarray(plan, dtype=np.int64).reshape(-1, inst.num_agents) if len(plan) else np.zeros(
        (0, inst.num_agents), dtype=np.int64)
    start = np.array(inst.starts, dtype=np.int64)
    if len(plan):
        # Fast path, one batched step for the whole plan: if every action is valid, an agent stands
        # where its last non-support action took it (stay and move both name the node).
        n = inst.num_nodes
        named = plan != n
        last = np.where(named, np.arange(len(plan))[:, None], -1)
        np.maximum.accumulate(last, axis=0, out=last)
        after = np.where(last >= 0, np.take_along_axis(plan, np.maximum(last, 0), axis=0), start)
        before = np.concatenate([start[None], after[:-1]])
        out = joint_step(inst, before, plan)
        bad = np.flatnonzero(out.invalid.any(axis=1))
        if not len(bad):
            return Replay(float(np.cumsum(out.team_cost)[-1]), len(plan), int(out.cc.sum()), int(out.rc.sum()), 0,
                          bool(np.array_equal(after[-1], inst.goals)), np.concatenate([start[None], after]))
        if strict:  # the first invalid step: every step before it was valid, so its state is right
            t = int(bad[0])
            k = int(np.flatnonzero(out.invalid[t])[0])
            raise InvalidActionError(
                f"plan step {t}: agent {k} at node {before[t, k]} cannot take action {plan[t, k]} "
                f"(not a neighbour, its own node, or {inst.num_nodes} = support)")
    pos = start
    trajectory = [pos]
    cost, cc, rc, invalid = 0.0, 0, 0, 0
    for actions in plan:  # an invalid action, not strict: the agent stays, so step by step
        out = joint_step(inst, pos, actions)
        cost += float(out.team_cost)
        cc += int(out.cc)
        rc += int(out.rc)
        invalid += int(out.invalid.sum())
        pos = out.next_positions
        trajectory.append(pos)
    return Replay(cost, len(plan), cc, rc, invalid, bool(np.array_equal(pos, inst.goals)),
                  np.stack(trajectory))


def encode_states(positions: np.ndarray, n: int) -> np.ndarray:
    """Mixed-radix index ``sum_k v_k * n**k`` of joint positions ``(..., N)``."""
    positions = np.asarray(positions, dtype=np.int64)
    radix = n ** np.arange(positions.shape[-1], dtype=np.int64)
    return positions @ radix


def decode_states(index: np.ndarray, n: int, num_agents: int) -> np.ndarray:
    """Inverse of :func:`encode_states`."""
    index = np.asarray(index, dtype=np.int64)
    radix = n ** np.arange(num_agents, dtype=np.int64)
    return (index[..., None] // radix) % n
