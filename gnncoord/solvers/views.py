"""Decentralised views (SPEC section 9): an agent's r-hop subgraph, the teammates in it, and its local problem.

An agent's *view* at radius ``r`` is the subgraph induced by the nodes within ``r`` hops of its node: those
nodes, the EG edges between them, the risky edges between them with the support nodes that lie in the view,
and the teammates standing in it. ``r = 0`` means the whole graph. The subgraph of a hop ball is connected
(every node's breadth-first parent lies in the ball), so the view is always a valid instance graph.

What an agent knows of its goal beyond the view is its *compass*: the next hop of a nominal shortest path
towards its goal from every node (a static map of its own goal, as decentralised path finding gives each
agent its goal direction). Followed from the agent's node until it would leave the view, the compass gives
the agent's *waypoint*: its goal when the goal is in view, else the last node of its shortest route inside
the view. A :class:`LocalProblem` is the agent's view as an :class:`~gnncoord.instance.Instance` whose team
is the teammates standing in it (in team order), each heading to the waypoint it told the agent (a teammate
out of message range has told nothing, so it is placed at its own node as its goal). The local instance is
built from the view and the messages only: nothing else of the team state reaches the agent's decision.
Besides them an agent remembers one thing of its own past (its observation history, as a Dec-POMDP agent
does): how many joint steps it has stood still.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..instance import Instance
from .tables import cost_graph, goal_trees

#: Radius or message range meaning "no limit" (SPEC section 9).
UNLIMITED = 0


def hop_graph(inst: Instance) -> csr_matrix:
    """The EG with every edge of length 1, both directions (kept on the instance)."""
    graph = inst.__dict__.get("_hop_graph")
    if graph is None:
        graph = inst.__dict__["_hop_graph"] = cost_graph(inst, np.ones(inst.num_edges))
    return graph


def hop_distances(inst: Instance, sources, limit: int = UNLIMITED) -> np.ndarray:
    """``(len(sources), n)`` hop counts from each source node; ``inf`` beyond ``limit`` hops (0: no limit)."""
    sources = np.asarray(sources, dtype=np.int64).reshape(-1)
    if limit < 0:
        raise ValueError(f"limit must be >= 0, got {limit}")
    return dijkstra(hop_graph(inst), indices=sources, unweighted=True, limit=np.inf if limit == UNLIMITED else limit)


def within(hops: np.ndarray, radius: int) -> np.ndarray:
    """``hops <= radius`` where ``radius`` 0 means everything reachable."""
    return np.isfinite(hops) if radius == UNLIMITED else hops <= radius


@dataclass(frozen=True)
class Compass:
    """Every agent's compass: ``next_hop[goal_row[a], v]`` is the next node from ``v`` towards agent ``a``'s
    goal (``< 0`` at the goal)."""

    next_hop: np.ndarray
    goal_row: np.ndarray
    goals: np.ndarray

    @classmethod
    def of(cls, inst: Instance) -> Compass:
        compass = inst.__dict__.get("_compass")
        if compass is None:
            trees = goal_trees(inst)
            compass = cls(trees.pred, trees.row_of_agent, np.asarray(inst.goals, dtype=np.int64))
            inst.__dict__["_compass"] = compass
        return compass

    def waypoint(self, agent: int, node: int, in_view: np.ndarray) -> int:
        """Agent ``agent``'s waypoint from ``node``: the last node of its shortest route inside ``in_view``
        (an ``(n,)`` mask); its goal when the route reaches it first."""
        row = self.next_hop[self.goal_row[agent]]
        here = int(node)
        while True:
            step = int(row[here])
            if step < 0 or not in_view[step]:
                return here
            here = step


@dataclass(frozen=True)
class LocalProblem:
    """One agent's local problem at one joint step (see the module docstring)."""

    agent: int  # the deciding agent (team index)
    instance: Instance  # the view; its team: ``team``, heading to their waypoints
    nodes: np.ndarray  # (n_local,) the EG node of every local node, ascending
    team: np.ndarray  # (k_local,) the team index of every local agent, ascending
    me: int  # ``agent``'s local index
    positions: np.ndarray  # (k_local,) local nodes
    informed: np.ndarray  # (k_local,) bool: the agent is in message range (it told its waypoint and intentions)
    idle: int = 0  # the agent's own memory: joint steps since it last moved

    def to_global(self, action: int, num_nodes: int) -> int:
        """A local SPEC action (a local node, or ``n_local`` = support) in the encoding of the EG of ``num_nodes``."""
        action = int(action)
        return int(self.nodes[action]) if action < len(self.nodes) else num_nodes

    def to_local(self, action: int, num_nodes: int) -> int | None:
        """An EG action in the local encoding; None when it leaves the view (the agent cannot represent it)."""
        if action == num_nodes:
            return len(self.nodes)
        at = int(np.searchsorted(self.nodes, action))
        return at if at < len(self.nodes) and self.nodes[at] == action else None


def risky_ends(inst: Instance) -> tuple[np.ndarray, np.ndarray]:
    """The ends ``(u, v)`` of every risky edge, in ``risky_edges`` order (kept on the instance)."""
    ends = inst.__dict__.get("_risky_ends")
    if ends is None:
        ends = inst.__dict__["_risky_ends"] = (np.array([r.u for r in inst.risky_edges], dtype=np.int64),
                                               np.array([r.v for r in inst.risky_edges], dtype=np.int64))
    return ends


def local_problem(inst: Instance, positions: np.ndarray, agent: int, radius: int, hops_to: np.ndarray,
                  message_hops: int, compass: Compass | None = None, idle: int = 0) -> LocalProblem:
    """Agent ``agent``'s :class:`LocalProblem` with the team at ``positions``.

    ``hops_to``: ``(n,)`` hop counts from the agent's node (:func:`hop_distances`, at least ``max(radius,
    message_hops)`` deep, or unlimited). Teammates within ``message_hops`` of the agent are informed. ``idle``:
    joint steps since the agent last moved (what it remembers of its own past).
    """
    compass = compass or Compass.of(inst)
    positions = np.asarray(positions, dtype=np.int64)
    in_view = within(hops_to, radius)
    nodes = np.flatnonzero(in_view)
    local = np.full(inst.num_nodes, -1, dtype=np.int64)
    local[nodes] = np.arange(len(nodes))
    team = np.flatnonzero(in_view[positions])
    informed = within(hops_to[positions[team]], message_hops)
    goals = [compass.waypoint(int(j), int(positions[j]), in_view) if told else int(positions[j])
             for j, told in zip(team, informed)]
    # only the edges in view are visited: a view is small, the graph may not be
    kept = np.flatnonzero(in_view[inst.edge_u] & in_view[inst.edge_v])
    edges = [{"u": a, "v": b, "cost": c} for a, b, c in zip(local[inst.edge_u[kept]].tolist(),
                                                            local[inst.edge_v[kept]].tolist(),
                                                            inst.edge_cost[kept].tolist())]
    risky = []
    ru, rv = risky_ends(inst)
    for k in np.flatnonzero(in_view[ru] & in_view[rv]).tolist():
        r = inst.risky_edges[k]
        support = [int(local[z]) for z in r.support_nodes if in_view[z]]
        if support:  # a risky edge none of whose support nodes is in view is, to the agent, a plain edge
            risky.append({"u": int(local[r.u]), "v": int(local[r.v]), "reduced_cost": r.reduced_cost,
                          "support_nodes": support})
    view = Instance.from_dict({
        "num_nodes": len(nodes), "edges": edges, "risky_edges": risky, "support_cost": inst.support_cost,
        "starts": local[positions[team]].tolist(), "goals": local[np.asarray(goals, dtype=np.int64)].tolist(),
        "name": "view"})
    me = int(np.searchsorted(team, agent))
    return LocalProblem(agent, view, nodes, team, me, local[positions[team]], informed, int(idle))
