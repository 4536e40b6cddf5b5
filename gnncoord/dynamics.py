"""SPEC's one-step rule and plan replay: the single source of truth for every cost in the project.

Action encoding (SPEC section 2): for an agent at ``v``, action ``j < n`` means "end the step at
``j``" (``j == v`` is stay, a neighbour is a move) and ``j == n`` is support.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .instance import Instance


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

    @property
    def team_cost(self) -> np.ndarray:
        return self.agent_costs.sum(axis=-1)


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
    # One rule for the whole project: every row is the same instance, seen by joint_step_batched.
    shape = positions.shape
    flat_pos = positions.reshape(-1, shape[-1])
    rows = flat_pos.shape[0]
    n = inst.num_nodes
    edges = (inst.edge_cost, inst.edge_reduced_cost, inst.edge_risky, inst.edge_support)
    if inst.num_edges == 0:  # a graph of isolated nodes: one dummy edge that no move can use
        edges = (np.ones(1), np.ones(1), np.zeros(1, dtype=bool), np.zeros((1, n), dtype=bool))
    out = joint_step_batched(
        flat_pos, actions.reshape(-1, shape[-1]), num_nodes=np.full(rows, n),
        edge_id=np.broadcast_to(inst.edge_id, (rows, n, n)), edge_cost=edges[0],
        edge_reduced_cost=edges[1], edge_risky=edges[2], edge_support=edges[3],
        support_cost=np.full(rows, inst.support_cost), agent_valid=np.ones(flat_pos.shape, dtype=bool))
    return StepOutcome(
        next_positions=out.next_positions.reshape(shape), agent_costs=out.agent_costs.reshape(shape),
        cc=out.cc.reshape(shape[:-1]), rc=out.rc.reshape(shape[:-1]), invalid=out.invalid.reshape(shape))


def joint_step_batched(positions: np.ndarray, actions: np.ndarray, *, num_nodes: np.ndarray,
                       edge_id: np.ndarray, edge_cost: np.ndarray, edge_reduced_cost: np.ndarray,
                       edge_risky: np.ndarray, edge_support: np.ndarray, support_cost: np.ndarray,
                       agent_valid: np.ndarray) -> StepOutcome:
    """:func:`joint_step` for ``B`` different instances at once, packed into padded arrays.

    Row ``b`` holds one instance: ``positions`` / ``actions`` / ``agent_valid`` are ``(B, A)``
    (agents past the row's team size have ``agent_valid`` False and do nothing); ``num_nodes`` and
    ``support_cost`` are ``(B,)``; ``edge_id`` is ``(B, V, V)`` with *global* edge ids (-1 = no
    edge) into the flat ``(E,)`` arrays ``edge_cost``, ``edge_reduced_cost``, ``edge_risky`` and
    the ``(E, V)`` bool ``edge_support`` (row-local node ids). A mover is supported when some
    supporter of its row stands on a support node of its edge; a mover never supports in the same
    step, so the supporter is always *another* agent. This is the project's only implementation of
    the rule: :func:`joint_step` calls it.
    """
    B, A = positions.shape
    n = num_nodes[:, None]
    support = (actions == n) & agent_valid
    in_range = (actions >= 0) & (actions < n)
    target = np.where(in_range, actions, positions)
    stay = in_range & (target == positions)
    rows = np.arange(B)[:, None]
    edge = np.where(in_range, edge_id[rows, positions, target], -1)
    move = in_range & ~stay & (edge >= 0) & agent_valid
    invalid = ~(support | stay | move) & agent_valid

    safe_edge = np.where(move, edge, 0)
    risky_move = move & edge_risky[safe_edge]
    supporter_nodes = np.zeros((B, edge_support.shape[1]), dtype=bool)
    who = np.nonzero(support)
    supporter_nodes[who[0], positions[who]] = True
    supported = risky_move & (edge_support[safe_edge] & supporter_nodes[:, None, :]).any(axis=-1)

    move_cost = np.where(supported, edge_reduced_cost[safe_edge], edge_cost[safe_edge])
    agent_costs = np.where(move, move_cost, 0.0) + np.where(support, support_cost[:, None], 0.0)
    return StepOutcome(
        next_positions=np.where(move, target, positions),
        agent_costs=agent_costs,
        cc=supported.sum(axis=-1),
        rc=(risky_move & ~supported).sum(axis=-1),
        invalid=invalid,
    )


def action_mask(inst: Instance, positions: np.ndarray) -> np.ndarray:
    """``(..., N, n + 1)`` bool, True = allowed: neighbours, own node (stay) and support."""
    positions = np.asarray(positions, dtype=np.int64)
    n = inst.num_nodes
    mask = np.zeros(positions.shape + (n + 1,), dtype=bool)
    mask[..., :n] = inst.edge_id[positions] >= 0
    np.put_along_axis(mask, positions[..., None], True, axis=-1)
    mask[..., n] = True
    return mask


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


def replay(inst: Instance, plan, *, strict: bool = True) -> Replay:
    """Replay ``plan`` (a list of joint actions) through :func:`joint_step`.

    With ``strict`` (the default) an invalid action raises :class:`InvalidActionError` naming the
    step and agent; otherwise it is counted and the agent stays, as in the environment.
    """
    plan = np.asarray(plan, dtype=np.int64).reshape(-1, inst.num_agents) if len(plan) else np.zeros(
        (0, inst.num_agents), dtype=np.int64)
    pos = np.array(inst.starts, dtype=np.int64)
    trajectory = [pos]
    cost, cc, rc, invalid = 0.0, 0, 0, 0
    for t, actions in enumerate(plan):
        out = joint_step(inst, pos, actions)
        if strict and out.invalid.any():
            k = int(np.flatnonzero(out.invalid)[0])
            raise InvalidActionError(
                f"plan step {t}: agent {k} at node {pos[k]} cannot take action {actions[k]} "
                f"(not a neighbour, its own node, or {inst.num_nodes} = support)")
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
