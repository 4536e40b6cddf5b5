"""Graph features for the GNN policy: one shared encoding of the team's graph, agents attached to nodes.

Every state is one graph of ``n`` nodes (not one copy per agent), so the encoder's work is
O(n + m + S) per joint step whatever the team size. Per-agent knowledge (my goal, my progress)
lives in the *agent* and *candidate* rows, read out at the agent's node after message passing.
All costs and distances are divided by the instance's mean edge cost, so scaling every cost by one
factor changes no feature (``c'`` included), and distances are clipped at :data:`CLIP` mean edges
so that large graphs look like small ones locally.

Nodes (``NODE_DIM``): any agent here / log(1 + agents here) / log(1 + unfinished agents here) /
log(1 + unfinished agents whose goal is here) / supports some risky edge / distance of the nearest
unfinished agent (clipped) / team of more than one / ``c'`` / log(1 + distance to the nearest goal
of an unfinished agent), nominal and reduced (a team with one goal sees its whole route; with
several goals, the field towards the nearest); then (columns 11-12, read by policies with
``node_features`` 12) log(1 + the crossings of risky edges on unfinished agents' reduced-cost routes
that this node supports) and log(1 + distance to the nearest such node, up to ``DEMAND_REACH``).

Edges (``EDGE_DIM``): both directions of every EG edge (row ``e`` is ``u -> v``, row ``e + m`` is
``v -> u``), then *support edges* between every support node ``z`` of a risky edge ``{u, v}`` and
both of its ends, both ways (so ``z`` learns that an agent at ``u`` may need it, and ``u`` that a
helper could stand at ``z``). Per row: cost, reduced cost, risky, is a support edge, an agent stands
on a support node of this edge.

Candidates: every agent's options, agent after agent: a move along each incident edge (ascending
neighbour), stay, support. Static per row (``CAND_DIM``): kind (move / stay / support), cost,
reduced cost, risky, progress to my goal ``d(p, g) - d(v, g)`` nominal and reduced, a teammate
stands on a support node of this edge, I am at my goal, how many teammates could use my support on
a reduced-cost shortest path. Three more columns are *dynamic* (set by the decoder, see
:mod:`gnncoord.policy.network`): an earlier teammate's support covers this move / an earlier
teammate crosses an edge my node supports / an earlier teammate at my node takes this same move.

An agent is *coupled* when its decision can depend on a teammate's: a teammate stands on a support
node of one of its risky moves, it stands on one of a teammate's, or it shares its node. Agents
decide in *layers*: an agent's layer is 1 + the latest layer of the lower-rank teammates it
interacts with (0 without any), so uncoupled agents and independent chains decide in parallel,
exactly as if all decided one by one in team order, in as many rounds as the longest chain.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..arrays import ragged_range
from ..instance import Instance
from ..solvers.clock import BudgetExceeded, Deadline
from ..solvers.tables import cost_graph, goal_trees, nominal_shortest_paths

if TYPE_CHECKING:  # annotations only: featurising needs no torch
    import torch

#: Node columns: the first NODE_DIM_BASE, then the two support-demand fields (:func:`_support_demand`); a policy
#: reads the first ``PolicyConfig.node_features`` of them (those trained before the fields existed read 10).
NODE_DIM = 12
NODE_DIM_BASE = 10
#: Mean edges beyond which the distance to the nearest demanded support node reads as "far or none".
DEMAND_REACH = 30.0
EDGE_DIM = 5
AGENT_DIM = 8
CAND_DIM = 12
DYNAMIC_DIM = 3
CLIP = 3.0
MOVE, STAY, SUPPORT = 0, 1, 2
#: Rank above every agent's: "no teammate" in the dynamic inputs' per-node minimum ranks (both engines).
NO_RANK = 1 << 30
#: Edge rows from which a single-graph decode keeps its edge embeddings between steps (both engines, see
#: :meth:`gnncoord.policy.network.GNNPolicy.edge_embedding`); below it the MLP costs less than the key.
EDGE_CACHE_MIN_ROWS = 2_000


_SERIALS = itertools.count()


@dataclass
class StaticGraph:
    """Per-instance arrays that never change during an episode (cached per instance)."""

    n: int
    m: int
    scale: float  # mean nominal edge cost
    src: np.ndarray  # (2m + 4S,) rows: EG edges both ways, then support edges
    dst: np.ndarray
    base_attr: np.ndarray  # (2m + 4S, 4) cost, reduced cost, risky, is support edge (scaled)
    row_support: np.ndarray  # (2, R) pairs (edge row, support node) for every row that has a Z_e
    indptr: np.ndarray  # CSR of the EG
    nbr: np.ndarray
    nbr_edge: np.ndarray
    nbr_row: np.ndarray  # edge row of the move from the CSR entry's node to its neighbour
    sup_ptr: np.ndarray  # (m + 1,) Z_e of edge e is sup_node[sup_ptr[e]:sup_ptr[e + 1]]
    sup_node: np.ndarray
    is_support_node: np.ndarray  # (n,) f32
    goals: np.ndarray  # (N,)
    goal_row: np.ndarray  # (N,) row of the agent's goal in the distance tables
    dist_nominal: np.ndarray  # (G, n) d(v, goal) / scale, G distinct goals
    dist_reduced: np.ndarray
    next_hop: np.ndarray  # (G, n) next node of a nominal shortest path from v to the goal (< 0 at the goal)
    graph: csr_matrix  # nominal costs / scale, for the nearest-agent distances
    support_cost: float  # c' / scale
    message_twin: np.ndarray  # (2m + 4S,) per edge row, the row whose message it always equals (itself for most)
    reduced_next_hop: np.ndarray  # (G, n) next node of a reduced-cost shortest path from v to the goal (< 0 at it)
    attr_twin: np.ndarray  # (2m + 4S,) per edge row, the first row whose attributes it always equals
    serial: int = field(default_factory=lambda: next(_SERIALS))  # unique in this process: a cache key
    #: (G, n) the edge of each reduced_next_hop step (-1 where there is none); built on first use
    #: (:func:`_reduced_step_edges`), since only policies reading the support-demand columns need it.
    reduced_next_edge: np.ndarray | None = None


def static_graph(inst: Instance, deadline: float | None = None) -> StaticGraph:
    """The :class:`StaticGraph` of ``inst``, built once and kept on the instance (so it lives exactly as long
    as the instance: training's stream of episode instances holds no memory); its distance tables are built
    under ``deadline`` (a ``time.perf_counter()`` value; :class:`~gnncoord.solvers.base.BudgetExceeded` once
    it has passed), and a build stopped by it keeps nothing."""
    cached = inst.__dict__.get("_static_graph")
    if cached is not None:
        return cached
    n, m = inst.num_nodes, inst.num_edges
    scale = float(inst.edge_cost.mean()) if m else 1.0
    e_sup, z_sup = inst.support_index
    u_sup, v_sup = inst.edge_u[e_sup], inst.edge_v[e_sup]
    src = np.concatenate([inst.edge_u, inst.edge_v, z_sup, z_sup, u_sup, v_sup])
    dst = np.concatenate([inst.edge_v, inst.edge_u, u_sup, v_sup, z_sup, z_sup])
    per_edge = np.stack([inst.edge_cost / scale, inst.edge_reduced_cost / scale, inst.edge_risky.astype(float),
                         np.zeros(m)], axis=1)
    sup_rows = np.tile(np.stack([per_edge[e_sup, 0], per_edge[e_sup, 1], np.ones(len(e_sup)), np.ones(len(e_sup))],
                                axis=1), (4, 1))
    # "an agent stands on a support node of this edge": graph rows e and e + m, and the support rows
    row_support = np.stack([np.concatenate([e_sup, e_sup + m] + [2 * m + k * len(e_sup) + np.arange(len(e_sup))
                                                                 for k in range(4)]),
                            np.tile(z_sup, 6)])
    goals = np.asarray(inst.goals, dtype=np.int64)
    clock = Deadline(None, "policy features", end=deadline)
    trees = goal_trees(inst, clock)
    distinct, goal_row, dn, next_hop = trees.goals, trees.row_of_agent, trees.dist, trees.pred
    # undirected: v's predecessor in the goal's reduced-cost tree is v's next step towards the goal
    dr, reduced_next = nominal_shortest_paths(inst, inst.edge_reduced_cost, sources=distinct.tolist(), deadline=clock)
    indptr, nbr, nbr_edge = inst.csr
    graph = cost_graph(inst, inst.edge_cost / scale)
    # support rows z -> u and z -> v of one (edge, z) pair share source, attributes and support column
    S = len(e_sup)
    message_twin = np.arange(2 * m + 4 * S, dtype=np.int64)
    message_twin[2 * m + S: 2 * m + 2 * S] = np.arange(2 * m, 2 * m + S)
    # both directions of an EG edge share attributes and support column, and so do all four rows of a
    # support pair (z -> u, z -> v, u -> z, v -> z)
    attr_twin = np.arange(2 * m + 4 * S, dtype=np.int64)
    attr_twin[m: 2 * m] = np.arange(m)
    attr_twin[2 * m + S:] = np.tile(np.arange(2 * m, 2 * m + S), 3)
    sg = StaticGraph(
        n=n, m=m, scale=scale, src=src.astype(np.int64), dst=dst.astype(np.int64),
        base_attr=np.concatenate([per_edge, per_edge, sup_rows]).astype(np.float32), row_support=row_support,
        indptr=indptr, nbr=nbr, nbr_edge=nbr_edge,
        nbr_row=np.where(inst.edge_u[nbr_edge] == np.repeat(np.arange(n), np.diff(indptr)), nbr_edge, nbr_edge + m),
        sup_ptr=inst.support_indptr, sup_node=z_sup,
        is_support_node=inst.is_support_node.astype(np.float32), goals=goals, goal_row=goal_row.astype(np.int64),
        dist_nominal=dn / scale, dist_reduced=dr / scale, next_hop=next_hop, graph=graph,
        support_cost=inst.support_cost / scale, message_twin=message_twin,
        reduced_next_hop=reduced_next.astype(np.int64), attr_twin=attr_twin)
    inst.__dict__["_static_graph"] = sg
    return sg


#: Fields of a :class:`StateBatch` and the count each one's values are offsets into ("" = plain
#: values), so that :func:`concat_batches` can shift them like PyG's ``Batch``.
INDEX_OF = {
    "x": "", "node_graph": "graphs", "edge_index": "nodes", "edge_attr": "", "edge_twin": "edges", "agent_x": "",
    "agent_node": "nodes",
    "agent_graph": "graphs", "rank": "", "last": "", "coupled": "", "layer": "", "cand_agent": "agents",
    "cand_node": "nodes",
    "cand_edge": "edges", "cand_kind": "", "cand_x": "", "cand_action": "", "slots": "cands", "pair_cand": "cands",
    "pair_node": "nodes",
}


@dataclass
class StateBatch:
    """Arrays of one batch of team states (see the module docstring); indices are batch-global.

    :func:`build_batch` fills it with torch tensors (training, sampling, search); :func:`build_state_arrays`
    with the same values as numpy arrays (the torch-free greedy engine, :mod:`gnncoord.policy.numpy_policy`).
    """

    x: torch.Tensor  # (P, NODE_DIM)
    node_graph: torch.Tensor  # (P,) graph of each node
    edge_index: torch.Tensor  # (2, E)
    edge_attr: torch.Tensor  # (E, EDGE_DIM)
    edge_twin: torch.Tensor  # (E,) the first edge row whose attributes this row's always equal
    agent_x: torch.Tensor  # (K, AGENT_DIM)
    agent_node: torch.Tensor  # (K,)
    agent_graph: torch.Tensor  # (K,)
    rank: torch.Tensor  # (K,) index in the team: the decision order
    last: torch.Tensor  # (K,) bool: the team's last agent
    coupled: torch.Tensor  # (K,) bool
    layer: torch.Tensor  # (K,) decision round: 1 + the latest round of a lower-rank agent it interacts with
    cand_agent: torch.Tensor  # (C,)
    cand_node: torch.Tensor  # (C,) destination of a move; the agent's node for stay / support
    cand_edge: torch.Tensor  # (C,) edge row of a move, -1 for stay / support
    cand_kind: torch.Tensor  # (C,) MOVE / STAY / SUPPORT
    cand_x: torch.Tensor  # (C, CAND_DIM)
    cand_action: torch.Tensor  # (C,) the SPEC action (local destination node, or n for support)
    slots: torch.Tensor  # (K, D) candidate rows of each agent, -1 padded
    pair_cand: torch.Tensor  # (Q,) a risky move ...
    pair_node: torch.Tensor  # (Q,) ... and one support node of its edge
    num_graphs: int
    counts: dict  # nodes / edges / agents / cands / graphs in this batch
    graph_key: int | None = None  # a one-graph batch: its StaticGraph's serial (what an engine may cache by)
    message_twin: torch.Tensor | None = None  # a one-graph batch: StaticGraph.message_twin

    def to(self, device) -> StateBatch:
        import torch  # imported on use: a numpy batch never needs it
        return StateBatch(**{k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in vars(self).items()})


def _log1p(a) -> np.ndarray:
    return np.log1p(np.asarray(a, dtype=np.float32))


def _offsets(sizes) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)


def _cat(parts) -> np.ndarray:
    return np.concatenate(parts) if len(parts) > 1 else np.asarray(parts[0])


def _joined_csr(parts, offsets, total):
    """``indptr``s of consecutive blocks joined: block ``b``'s pointers shifted by ``offsets[b]``."""
    return np.concatenate([p[:-1] + o for p, o in zip(parts, offsets)] + [[total]]).astype(np.int64)


@dataclass
class _Layout:
    """A batch's graphs laid out one after another: sizes, offsets, and the batch-global positions and goals
    of its agents, with the flattened (goals x nodes) distance tables of every graph."""

    sgs: list
    n_b: np.ndarray  # nodes per graph
    N_b: np.ndarray  # agents per graph
    node_off: np.ndarray
    agent_off: np.ndarray
    row_off: np.ndarray
    P: int  # nodes
    K: int  # agents
    E: int  # edge rows
    graph_of_agent: np.ndarray
    graph_of_node: np.ndarray
    pos: np.ndarray
    goals: np.ndarray
    support_cost: np.ndarray  # per graph
    unfinished: np.ndarray  # per agent
    here: np.ndarray  # agents per node
    table_off: np.ndarray
    flat_nom: np.ndarray
    flat_red: np.ndarray
    goal_row: np.ndarray  # per agent: its goal's row in its graph's table
    base: np.ndarray  # per agent: where its goal's row starts in the flat tables, less its node offset
    my_nom: np.ndarray  # per agent: nominal distance to its goal
    my_red: np.ndarray  # per agent: reduced-cost distance to its goal
    instances: list  # the graphs' instances, in order


def _layout(instances: list[Instance], positions: list, deadline: float | None) -> _Layout:
    sgs = [static_graph(inst, deadline) for inst in instances]
    B = len(sgs)
    n_b = np.array([sg.n for sg in sgs], dtype=np.int64)
    N_b = np.array([len(p) for p in positions], dtype=np.int64)
    rows_b = np.array([len(sg.src) for sg in sgs], dtype=np.int64)
    node_off = _offsets(n_b)
    graph_of_agent = np.repeat(np.arange(B), N_b)
    pos = _cat([np.asarray(p, dtype=np.int64) for p in positions]) + node_off[graph_of_agent]
    goals = _cat([sg.goals for sg in sgs]) + node_off[graph_of_agent]
    P = int(n_b.sum())
    table_off = _offsets([sg.dist_nominal.size for sg in sgs])
    flat_nom = _cat([sg.dist_nominal.ravel() for sg in sgs])
    flat_red = _cat([sg.dist_reduced.ravel() for sg in sgs])
    goal_row = _cat([sg.goal_row for sg in sgs])
    base = table_off[graph_of_agent] + goal_row * n_b[graph_of_agent] - node_off[graph_of_agent]
    return _Layout(sgs, n_b, N_b, node_off, _offsets(N_b), _offsets(rows_b), P, int(N_b.sum()), int(rows_b.sum()),
                   graph_of_agent, np.repeat(np.arange(B), n_b), pos, goals,
                   np.array([sg.support_cost for sg in sgs]), pos != goals, np.bincount(pos, minlength=P),
                   table_off, flat_nom, flat_red, goal_row, base, flat_nom[base + pos], flat_red[base + pos],
                   list(instances))


def _reduced_step_edges(sg: StaticGraph, inst: Instance) -> np.ndarray:
    """``sg.reduced_next_edge``, built (and kept) on first use."""
    if sg.reduced_next_edge is None:
        out = np.full(sg.reduced_next_hop.shape, -1, dtype=np.int64)
        g, v = np.nonzero(sg.reduced_next_hop >= 0)
        out[g, v] = inst.edge_between(v, sg.reduced_next_hop[g, v])
        sg.reduced_next_edge = out
    return sg.reduced_next_edge


def _shifted(tables, offsets) -> np.ndarray:
    """Index tables of consecutive graphs (< 0: none) flattened into one, each entry moved by its graph's offset."""
    return _cat([t.ravel() if o == 0 else np.where(t >= 0, t + o, -1).ravel() for t, o in zip(tables, offsets)])


def _joined_support(lay: _Layout) -> tuple[np.ndarray, np.ndarray]:
    """``(sup_ptr, sup_node)`` of the batch: edge ``e``'s support nodes are ``sup_node[sup_ptr[e]:sup_ptr[e + 1]]``."""
    sgs = lay.sgs
    sup_ptr = _joined_csr([sg.sup_ptr for sg in sgs], _offsets([len(sg.sup_node) for sg in sgs]),
                          int(sum(len(sg.sup_node) for sg in sgs)))
    return sup_ptr, _cat([sg.sup_node + o for sg, o in zip(sgs, lay.node_off)])


def _support_demand(lay: _Layout, graph: csr_matrix | None) -> tuple[np.ndarray, np.ndarray]:
    """Per node: how many (unfinished agent, risky edge) pairs on the agents' reduced-cost shortest routes to their
    goals it supports (the crossings a helper there would make cheap), and the distance to the nearest such node
    (``DEMAND_REACH`` when it is farther or there is none): a field a helper can follow however far the crossing is."""
    sgs, P = lay.sgs, lay.P
    demand = np.zeros(P)
    agents = np.flatnonzero(lay.unfinished)
    if len(agents):
        hop = _shifted([sg.reduced_next_hop for sg in sgs], lay.node_off)
        step_edge = _shifted([_reduced_step_edges(sg, inst) for sg, inst in zip(sgs, lay.instances)],
                             _offsets([sg.m for sg in sgs]))
        risky = _cat([sg.base_attr[: sg.m, 2] > 0.5 for sg in sgs])
        sup_ptr, sup_node = _joined_support(lay)
        base, here = lay.base[agents], lay.pos[agents]
        crossed = []
        for _ in range(int(lay.n_b.max())):  # a shortest route has fewer steps than its graph has nodes
            edge = step_edge[base + here]
            on = edge >= 0
            if not on.any():
                break
            base, here, edge = base[on], here[on], edge[on]
            crossed.append(edge[risky[edge]])
            here = hop[base + here]
        crossed = np.concatenate(crossed) if crossed else np.zeros(0, dtype=np.int64)
        count = sup_ptr[crossed + 1] - sup_ptr[crossed]
        demand = np.bincount(sup_node[ragged_range(sup_ptr[crossed], count)], minlength=P).astype(float)
    near = np.full(P, DEMAND_REACH)
    if graph is not None and demand.any():
        near = np.minimum(dijkstra(graph, directed=True, indices=np.flatnonzero(demand), min_only=True,
                                   limit=DEMAND_REACH * 1.000001), DEMAND_REACH)
    return demand, near


def _node_features(lay: _Layout, columns: int = NODE_DIM) -> np.ndarray:
    """``x``: occupancy, unfinished agents and goals, support nodes, distance to the nearest unfinished
    agent, team and support cost, distance to the nearest unfinished goal (nominal and reduced), then the
    support demand (:func:`_support_demand`), computed only when ``columns`` asks for it."""
    sgs, P, pos, unfinished = lay.sgs, lay.P, lay.pos, lay.unfinished
    here_unfinished = np.bincount(pos[unfinished], minlength=P)
    goal_unfinished = np.bincount(lay.goals[unfinished], minlength=P)
    if unfinished.any():
        indices = _cat([sg.graph.indices + o for sg, o in zip(sgs, lay.node_off)])
        graph = csr_matrix((_cat([sg.graph.data for sg in sgs]), indices,
                            _joined_csr([sg.graph.indptr for sg in sgs], _offsets([sg.graph.nnz for sg in sgs]),
                                        sum(sg.graph.nnz for sg in sgs))), shape=(P, P))
        nearest = dijkstra(graph, directed=True, indices=np.unique(pos[unfinished]), min_only=True, limit=CLIP * 1.000001)
        nearest = np.minimum(nearest, CLIP)
    else:
        graph, nearest = None, np.full(P, CLIP)
    to_goal_nom, to_goal_red = _goal_fields(unfinished, lay.graph_of_agent, lay.goal_row, lay.n_b, lay.node_off,
                                            lay.table_off, lay.flat_nom, lay.flat_red, P)
    g = lay.graph_of_node
    base = [lay.here > 0, _log1p(lay.here), _log1p(here_unfinished), _log1p(goal_unfinished),
            _cat([sg.is_support_node for sg in sgs]), nearest, (lay.N_b > 1)[g],
            lay.support_cost[g], _log1p(to_goal_nom), _log1p(to_goal_red)]
    if columns > NODE_DIM_BASE:
        demand, to_demand = _support_demand(lay, graph)
        base += [_log1p(demand), _log1p(to_demand)]
    return np.stack(base, axis=1).astype(np.float32)


def _edge_rows(lay: _Layout) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(src, dst, edge_attr, base_attr)`` of every directed edge row; ``edge_attr`` adds whether a
    teammate stands on one of the edge's support nodes."""
    sgs = lay.sgs
    src = _cat([sg.src + o for sg, o in zip(sgs, lay.node_off)])
    dst = _cat([sg.dst + o for sg, o in zip(sgs, lay.node_off)])
    rs_row = _cat([sg.row_support[0] + o for sg, o in zip(sgs, lay.row_off)])
    rs_node = _cat([sg.row_support[1] + o for sg, o in zip(sgs, lay.node_off)])
    on_support = np.bincount(rs_row, weights=lay.here[rs_node] > 0, minlength=lay.E) > 0
    base_attr = _cat([sg.base_attr for sg in sgs])
    return src, dst, np.concatenate([base_attr, on_support[:, None]], axis=1).astype(np.float32), base_attr


def _agent_features(lay: _Layout) -> tuple[np.ndarray, np.ndarray]:
    """``(agent_x, rank)``: arrived, distances to one's own goal, company on one's node (and the rank
    among agents with one's node and goal), team and support cost; ``rank`` is the index within the team."""
    K, P, pos, goals, g = lay.K, lay.P, lay.pos, lay.goals, lay.graph_of_agent
    order = np.lexsort((np.arange(K), goals, pos))  # same node and goal: lower index first
    same_before = _rank_in_runs(order, pos[order] * max(P, 1) + goals[order])
    lower_here = _rank_in_runs(np.argsort(pos, kind="stable"), np.sort(pos, kind="stable"))
    agent_x = np.stack([~lay.unfinished, _log1p(np.minimum(lay.my_nom, 1e6)), _log1p(np.minimum(lay.my_red, 1e6)),
                        _log1p(lay.here[pos] - 1), _log1p(lower_here), _log1p(same_before), lay.N_b[g] > 1,
                        lay.support_cost[g]], axis=1).astype(np.float32)
    return agent_x, np.arange(K) - lay.agent_off[g]


@dataclass
class _Moves:
    """Every agent's moves along its incident edges (CSR order), with the (move, support node) pairs."""

    deg: np.ndarray  # moves per agent
    dst: np.ndarray
    row: np.ndarray  # edge row of each move
    features: np.ndarray  # (moves, 6): cost, reduced cost, risky, progress (nominal, reduced), mates on support
    pair_move: np.ndarray
    pair_z: np.ndarray
    demand: np.ndarray  # per agent: teammates whose useful supported move my support would cover
    lo: np.ndarray  # coupled agent pairs (see _partners)
    hi: np.ndarray


def _moves(lay: _Layout, base_attr: np.ndarray) -> _Moves:
    sgs, K, P, pos = lay.sgs, lay.K, lay.P, lay.pos
    edge_off = _offsets([sg.m for sg in sgs])
    indptr = _joined_csr([sg.indptr for sg in sgs], _offsets([len(sg.nbr) for sg in sgs]),
                         sum(len(sg.nbr) for sg in sgs))
    nbr = _cat([sg.nbr + o for sg, o in zip(sgs, lay.node_off)])
    nbr_row = _cat([sg.nbr_row + o for sg, o in zip(sgs, lay.row_off)])
    nbr_edge = _cat([sg.nbr_edge + o for sg, o in zip(sgs, edge_off)])
    sup_ptr, sup_node = _joined_support(lay)
    deg = indptr[pos + 1] - indptr[pos]
    nb_idx = ragged_range(indptr[pos], deg)
    move_agent = np.repeat(np.arange(K), deg)
    move_dst, move_row, move_e = nbr[nb_idx], nbr_row[nb_idx], nbr_edge[nb_idx]
    cost, reduced, risky = base_attr[move_row, 0], base_attr[move_row, 1], base_attr[move_row, 2]
    dst_nom = lay.flat_nom[lay.base[move_agent] + move_dst]
    dst_red = lay.flat_red[lay.base[move_agent] + move_dst]
    prog_nom = np.clip(lay.my_nom[move_agent] - dst_nom, -CLIP, CLIP)
    prog_red = np.clip(lay.my_red[move_agent] - dst_red, -CLIP, CLIP)
    zlen = sup_ptr[move_e + 1] - sup_ptr[move_e]
    pair_move = np.repeat(np.arange(len(move_e)), zlen)
    pair_z = sup_node[ragged_range(sup_ptr[move_e], zlen)]
    mover = move_agent[pair_move]
    others_at_z = lay.here[pair_z] - (pos[mover] == pair_z)
    mate_on_support = np.bincount(pair_move, weights=others_at_z, minlength=len(move_e))
    # support demand: teammates whose move lies on a reduced-cost shortest path to their goal, at my node
    useful = (np.abs(reduced[pair_move] - (lay.my_red[mover] - dst_red[pair_move])) < 1e-6) & lay.unfinished[mover]
    demand = np.bincount(pair_z[useful], minlength=P)[pos] - \
        np.bincount(mover[useful & (pair_z == pos[mover])], minlength=K)
    lo, hi = _partners(K, pos, pair_z, mover, lay.here)
    features = np.stack([cost, reduced, risky, prog_nom, prog_red, _log1p(mate_on_support)], axis=1)
    return _Moves(deg, move_dst, move_row, features, pair_move, pair_z, demand, lo, hi)


def _options(lay: _Layout, moves: _Moves) -> dict[str, np.ndarray]:
    """Each agent's options in order: its moves, stay, support; their kinds, nodes, edges, features,
    env actions, the per-agent slot table, and each (move, support node) pair's option."""
    K, g = lay.K, lay.graph_of_agent
    deg = moves.deg
    per_agent = deg + 2
    first = np.cumsum(per_agent) - per_agent
    C = int(per_agent.sum())
    move_slot = ragged_range(first, deg)
    stay_slot, support_slot = first + deg, first + deg + 1
    cand_agent = np.repeat(np.arange(K), per_agent)
    cand_node = lay.pos[cand_agent]
    cand_node[move_slot] = moves.dst
    cand_edge = np.full(C, -1, dtype=np.int64)
    cand_edge[move_slot] = moves.row
    cand_kind = np.full(C, SUPPORT, dtype=np.int64)
    cand_kind[move_slot] = MOVE
    cand_kind[stay_slot] = STAY
    cand_action = cand_node - lay.node_off[g[cand_agent]]
    cand_action[support_slot] = lay.n_b[g]
    cand_x = np.zeros((C, CAND_DIM), dtype=np.float32)
    cand_x[np.arange(C), cand_kind] = 1.0
    cand_x[move_slot, 3:9] = moves.features
    cand_x[:, 9] = (~lay.unfinished)[cand_agent]
    cand_x[support_slot, 10] = _log1p(moves.demand)
    cand_x[stay_slot, 11] = ~lay.unfinished  # staying at one's goal
    width = int(per_agent.max()) if K else 0
    slots = np.full((K, width), -1, dtype=np.int64)
    slots[cand_agent, np.arange(C) - first[cand_agent]] = np.arange(C)
    return {"cand_agent": cand_agent, "cand_node": cand_node, "cand_edge": cand_edge, "cand_kind": cand_kind,
            "cand_x": cand_x, "cand_action": cand_action, "slots": slots, "pair_cand": move_slot[moves.pair_move]}


def build_batch(instances: list[Instance], positions: list, deadline: float | None = None,
                node_features: int = NODE_DIM) -> StateBatch:
    """:func:`build_state_arrays` as torch tensors (sharing their memory)."""
    import torch  # imported on use: the numpy engine featurises without it
    arrays = build_state_arrays(instances, positions, deadline, node_features)
    return StateBatch(**{k: (torch.from_numpy(v) if isinstance(v, np.ndarray) else v) for k, v in vars(arrays).items()})


def build_state_arrays(instances: list[Instance], positions: list, deadline: float | None = None,
                       node_features: int = NODE_DIM) -> StateBatch:
    """Featurise the team of ``instances[b]`` at ``positions[b]`` for every ``b``, vectorised over the batch.

    Graphs are laid out one after another (node, edge-row, agent and option indices are batch-global),
    so every feature is a handful of array operations over the whole batch. Once ``deadline`` (a
    ``time.perf_counter()`` value) has passed, :class:`~gnncoord.solvers.clock.BudgetExceeded` between
    the passes of :func:`_layers` (hundreds on a team of thousands). ``x`` has the first ``node_features``
    node columns (a policy's ``PolicyConfig.node_features``: the support demand costs a route trace per agent).
    """
    lay = _layout(instances, positions, deadline)
    x = _node_features(lay, node_features)
    src, dst, edge_attr, base_attr = _edge_rows(lay)
    agent_x, rank = _agent_features(lay)
    moves = _moves(lay, base_attr)
    options = _options(lay, moves)
    coupled = np.bincount(np.concatenate([moves.lo, moves.hi]), minlength=lay.K) > 0
    team = lay.N_b[lay.graph_of_agent]
    return StateBatch(
        x=x, node_graph=lay.graph_of_node, edge_index=np.stack([src, dst]), edge_attr=edge_attr,
        edge_twin=_cat([sg.attr_twin + o for sg, o in zip(lay.sgs, lay.row_off)]),
        agent_x=agent_x, agent_node=lay.pos, agent_graph=lay.graph_of_agent, rank=rank,
        last=rank == team - 1, coupled=coupled, layer=_layers(lay.K, moves.lo, moves.hi, deadline),
        **options, pair_node=moves.pair_z, num_graphs=len(lay.sgs),
        counts={"nodes": lay.P, "edges": lay.E, "agents": lay.K, "cands": len(options["cand_agent"]),
                "graphs": len(lay.sgs)}, graph_key=lay.sgs[0].serial if len(lay.sgs) == 1 else None,
        message_twin=lay.sgs[0].message_twin if len(lay.sgs) == 1 else None)


def _goal_fields(unfinished, graph_of_agent, goal_row, n_b, node_off, table_off, flat_nom, flat_red, P):
    """Per node: distance (nominal, reduced) to the nearest goal of an unfinished agent of its team; 0 if none."""
    nom, red = np.full(P, np.inf), np.full(P, np.inf)
    if unfinished.any():
        pairs = np.unique(np.stack([graph_of_agent[unfinished], goal_row[unfinished]], axis=1), axis=0)
        g, row = pairs[:, 0], pairs[:, 1]
        sizes = n_b[g]
        cells = ragged_range(table_off[g] + row * sizes, sizes)
        nodes = ragged_range(node_off[g], sizes)
        np.minimum.at(nom, nodes, flat_nom[cells])
        np.minimum.at(red, nodes, flat_red[cells])
    return np.where(np.isfinite(nom), nom, 0.0), np.where(np.isfinite(red), red, 0.0)


def _partners(K: int, pos: np.ndarray, pair_z: np.ndarray, mover: np.ndarray, here: np.ndarray):
    """Pairs ``(lo, hi)`` (``lo < hi``) of agents that can affect each other's dynamic inputs: one
    stands on a support node of the other's risky move, or they share a node (repeats allowed)."""
    if K == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = np.argsort(pos, kind="stable")
    first = np.searchsorted(pos[order], pos)  # where each agent's node starts in `order`
    # (mover, every agent at a support node of its move) and (agent, every agent at its node)
    a = np.concatenate([np.repeat(mover, here[pair_z]), np.repeat(np.arange(K), here[pos])])
    starts = np.concatenate([np.searchsorted(pos[order], pair_z), first])
    b = order[ragged_range(starts, np.concatenate([here[pair_z], here[pos]]))]
    keep = a != b
    return np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])


def _layers(K: int, lo: np.ndarray, hi: np.ndarray, deadline: float | None = None) -> np.ndarray:
    """Decision round of every agent: 0 without a lower-rank partner, else 1 + its partners' latest round.

    Agents of a round do not interact, and everyone an agent depends on has decided in an earlier
    round, so deciding round by round is exactly deciding one by one in team order (agents of one
    team are consecutive, so index order is rank order).
    """
    layer = np.zeros(K, dtype=np.int64)
    for _ in range(K):
        if deadline is not None and time.perf_counter() > deadline:
            raise BudgetExceeded("policy features: time budget exceeded while layering the team")
        new = layer.copy()
        np.maximum.at(new, hi, layer[lo] + 1)
        if np.array_equal(new, layer):
            break
        layer = new
    return layer


def _rank_in_runs(order: np.ndarray, sorted_keys: np.ndarray) -> np.ndarray:
    """For items visited in ``order`` with keys ``sorted_keys`` (grouped), each item's index within its group."""
    count = len(order)
    out = np.zeros(count)
    if count == 0:
        return out
    run_start = np.r_[0, np.flatnonzero(np.diff(sorted_keys)) + 1]
    run_id = np.repeat(np.arange(len(run_start)), np.diff(np.r_[run_start, count]))
    out[order] = np.arange(count) - run_start[run_id]
    return out


def concat_batches(batches: list[StateBatch]) -> StateBatch:
    """One :class:`StateBatch` holding every graph of ``batches`` (indices shifted, as PyG's ``Batch``); torch
    batches give a torch batch, numpy batches a numpy one."""
    if len(batches) == 1:
        return batches[0]
    if isinstance(batches[0].x, np.ndarray):
        where, cat = np.where, np.concatenate

        def pad(value, width):
            return np.pad(value, ((0, 0), (0, width - value.shape[1])), constant_values=-1)
    else:
        import torch  # imported on use, as in build_batch
        where, cat = torch.where, torch.cat

        def pad(value, width):
            return torch.nn.functional.pad(value, (0, width - value.shape[1]), value=-1)
    offsets = {k: 0 for k in batches[0].counts}
    width = max(b.slots.shape[1] for b in batches)
    parts: dict[str, list] = {k: [] for k in INDEX_OF}
    for b in batches:
        for key, kind in INDEX_OF.items():
            value = getattr(b, key)
            if key == "slots":
                value = pad(where(value >= 0, value + offsets["cands"], -1), width)
            elif key == "cand_edge":
                value = where(value >= 0, value + offsets["edges"], -1)
            elif kind:
                value = value + offsets[kind]
            parts[key].append(value)
        for k in offsets:
            offsets[k] += b.counts[k]
    return StateBatch(**{k: cat(v, 1 if k == "edge_index" else 0) for k, v in parts.items()},
                      num_graphs=offsets["graphs"], counts=dict(offsets))
