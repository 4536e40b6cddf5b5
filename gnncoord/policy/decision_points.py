"""Which agents have a decision to make at a joint step; the others walk on along their shortest paths.

In a large team most agents, at most steps, have nothing to decide: their next edge is not risky and
nobody nearby needs them. The rule (``decisions="points"`` of :func:`gnncoord.policy.decoding.run_policy`):

- Every agent has a *default*: an unfinished agent takes the next edge of a nominal shortest path to its
  goal (the goal's shortest-path tree, so ties fall one fixed way); an agent at its goal stays.
- An unfinished agent at ``v`` is a *crosser* when one of its moves ``v -> j`` is risky and worth support:
  the default move is risky, or ``c~_e + d(j, g) < d(v, g)`` (crossing supported beats its shortest path).
- An agent *may help* when it stands within :data:`SUPPORT_REACH` hops of a support node of a crosser's
  worthwhile risky edge, for a crosser other than itself.
- Crossers and agents that may help *decide* (the policy chooses among all their options); everyone else
  takes its default. A joint step in which nobody decides calls no policy at all.
- *Patience*: an unfinished agent that has stayed in place for :data:`PATIENCE` joint steps in a row
  does not decide; it takes its default (the decoder counts, :func:`decision_points` takes ``idle``).

What it can lose: coordination that needs an agent to act before it is near the need, a helper that must
walk further than :data:`SUPPORT_REACH` hops ahead to a support node, or an agent that should turn off its
shortest path before it reaches the risky edge that makes the detour pay (``docs/decision_points.md``
measures the loss against ``astar``'s optima). If every decider took its default, the plan would be the
naive plan exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..arrays import ragged_range
from .features import StaticGraph

#: Hops from a support node within which an agent may still decide to help (it can step there while the
#: crosser waits a step). 0: only agents already on a support node.
SUPPORT_REACH = 1
#: Joint steps an unfinished agent may stay in place (waiting or supporting) before it walks on with its
#: default regardless: a crosser waits for a supporter that may never come.
PATIENCE = 2
_EPS = 1e-9


@dataclass
class DecisionPoints:
    """One team state's defaults and deciders."""

    default: np.ndarray  # (N,) SPEC action each agent takes unless it decides
    deciding: np.ndarray  # (N,) bool
    crossers: np.ndarray  # (N,) bool: unfinished agents with a worthwhile risky move


def default_actions(sg: StaticGraph, positions: np.ndarray) -> np.ndarray:
    """Each agent's next node on a nominal shortest path to its goal; its own node at the goal (stay)."""
    positions = np.asarray(positions, dtype=np.int64)
    step = sg.next_hop[sg.goal_row, positions].astype(np.int64)
    return np.where(step >= 0, step, positions)


def decision_points(sg: StaticGraph, positions: np.ndarray, idle: np.ndarray | None = None,
                    reach: int = SUPPORT_REACH) -> DecisionPoints:
    """The defaults and deciders of the team at ``positions``; ``idle``: joint steps since each agent last
    moved (see the module docstring)."""
    positions = np.asarray(positions, dtype=np.int64)
    N = len(positions)
    default = default_actions(sg, positions)
    unfinished = positions != sg.goals
    deg = sg.indptr[positions + 1] - sg.indptr[positions]
    entry = ragged_range(sg.indptr[positions], deg)
    agent = np.repeat(np.arange(N), deg)
    to, edge = sg.nbr[entry], sg.nbr_edge[entry]
    row = sg.nbr_row[entry]
    risky = sg.base_attr[row, 2] > 0.5
    here_dist = sg.dist_nominal[sg.goal_row[agent], positions[agent]]
    there_dist = sg.dist_nominal[sg.goal_row[agent], to]
    pays = sg.base_attr[row, 1] + there_dist < here_dist - _EPS
    worth = risky & unfinished[agent] & ((to == default[agent]) | pays)
    crossers = np.bincount(agent[worth], minlength=N) > 0
    deciding = crossers.copy()
    if worth.any():
        worth_agent, worth_edge = agent[worth], edge[worth]
        count = sg.sup_ptr[worth_edge + 1] - sg.sup_ptr[worth_edge]
        helped = np.repeat(worth_agent, count)
        nodes = sg.sup_node[ragged_range(sg.sup_ptr[worth_edge], count)]
        for _ in range(reach):  # widen every (crosser, support node) pair by one hop
            hop = sg.indptr[nodes + 1] - sg.indptr[nodes]
            helped = np.concatenate([helped, np.repeat(helped, hop)])
            nodes = np.concatenate([nodes, sg.nbr[ragged_range(sg.indptr[nodes], hop)]])
        pairs = np.unique(nodes * N + helped)  # (node, crosser) once each
        crossers_near = np.bincount(pairs // N, minlength=sg.n)
        # an agent may help when a crosser other than itself needs a support node near it
        own = np.isin(positions * N + np.arange(N), pairs)
        deciding |= crossers_near[positions] - own > 0
    if idle is not None:
        deciding &= ~((np.asarray(idle) >= PATIENCE) & unfinished)
    return DecisionPoints(default, deciding, crossers)
