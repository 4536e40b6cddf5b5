"""Graph features for the GNN policy: one shared encoding of the team's graph, agents attached to nodes.

Every state is one graph of ``n`` nodes (not one copy per agent), so the encoder's work is
O(n + m + S) per joint step whatever the team size. Per-agent knowledge (my goal, my progress)
lives in the *agent* and *candidate* rows, read out at the agent's node after message passing.
All costs and distances are divided by the instance's mean edge cost, so scaling every cost by one
factor changes no feature (``c'`` included), and distances are clipped at :data:`CLIP` mean edges
so that large graphs look like small ones locally.

Nodes (``NODE_DIM``): any agent here / log(1 + agents here) / log(1 + unfinished agents here) /
log(1 + unfinished agents whose goal is here) / supports some risky edge / distance of the nearest
unfinished agent (clipped) / team of more than one / ``c'``.

Edges (``EDGE_DIM``): both directions of every EG edge (row ``e`` is ``u -> v``, row ``e + m`` is
``v -> u``), then *support edges* between every support node ``z`` of a risky edge ``{u, v}`` and
both of its ends, both ways (so ``z`` learns that an agent at ``u`` may need it, and ``u`` that a
helper could stand at ``z``). Per row: cost, reduced cost, risky, is a support edge, an agent stands
on a support node of this edge.

Candidates: every agent's options, agent after agent: a move along each incident edge (ascending
neighbour), stay, support. Static per row (``CAND_DIM``): kind (move / stay / support), cost,
reduced cost, risky, progress to my goal ``d(p, g) - d(v, g)`` nominal and reduced, a teammate
stands on a support node of this edge, I am at my goal, how many teammates could use my support on
a reduced-cost shortest path. Two more columns are *dynamic* (set by the decoder, see
:mod:`gnncoord.policy.network`): an earlier teammate's support covers this move / an earlier
teammate crosses an edge my node supports.

An agent is *coupled* when its decision can depend on a teammate's: a teammate stands on a support
node of one of its risky moves, or it stands on one of a teammate's. Uncoupled agents decide in
parallel; coupled ones in team order (exactly the sequential decision, at a fraction of the rounds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..instance import Instance
from ..solvers.base import nominal_shortest_paths

NODE_DIM = 8
EDGE_DIM = 5
AGENT_DIM = 8
CAND_DIM = 12
DYNAMIC_DIM = 2
CLIP = 3.0
MOVE, STAY, SUPPORT = 0, 1, 2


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
    sup_ptr: np.ndarray  # (m + 1,) Z_e of edge e is sup_node[sup_ptr[e]:sup_ptr[e + 1]]
    sup_node: np.ndarray
    is_support_node: np.ndarray  # (n,) f32
    goals: np.ndarray  # (N,)
    goal_row: np.ndarray  # (N,) row of the agent's goal in the distance tables
    dist_nominal: np.ndarray  # (G, n) d(v, goal) / scale, G distinct goals
    dist_reduced: np.ndarray
    graph: csr_matrix  # nominal costs / scale, for the nearest-agent distances
    support_cost: float  # c' / scale


_CACHE: dict[int, tuple[Instance, StaticGraph]] = {}


def static_graph(inst: Instance) -> StaticGraph:
    """The cached :class:`StaticGraph` of ``inst``."""
    hit = _CACHE.get(id(inst))
    if hit is not None and hit[0] is inst:
        return hit[1]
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
    distinct, goal_row = np.unique(goals, return_inverse=True)
    dn, _ = nominal_shortest_paths(inst, sources=distinct.tolist())
    dr, _ = nominal_shortest_paths(inst, inst.edge_reduced_cost, sources=distinct.tolist())
    indptr, nbr, nbr_edge = inst.csr
    sup_ptr = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(np.bincount(e_sup, minlength=m), out=sup_ptr[1:])
    w = inst.edge_cost / scale
    graph = csr_matrix((np.concatenate([w, w]), (np.concatenate([inst.edge_u, inst.edge_v]),
                                                  np.concatenate([inst.edge_v, inst.edge_u]))), shape=(n, n))
    sg = StaticGraph(
        n=n, m=m, scale=scale, src=src.astype(np.int64), dst=dst.astype(np.int64),
        base_attr=np.concatenate([per_edge, per_edge, sup_rows]).astype(np.float32), row_support=row_support,
        indptr=indptr, nbr=nbr, nbr_edge=nbr_edge, sup_ptr=sup_ptr, sup_node=z_sup,
        is_support_node=inst.is_support_node.astype(np.float32), goals=goals, goal_row=goal_row.astype(np.int64),
        dist_nominal=(dn / scale).astype(np.float32), dist_reduced=(dr / scale).astype(np.float32), graph=graph,
        support_cost=inst.support_cost / scale)
    if len(_CACHE) > 20_000:
        _CACHE.clear()
    _CACHE[id(inst)] = (inst, sg)
    return sg


#: Fields of a :class:`StateBatch` and the count each one's values are offsets into ("" = plain
#: values), so that :func:`concat_batches` can shift them like PyG's ``Batch``.
INDEX_OF = {
    "x": "", "node_graph": "graphs", "edge_index": "nodes", "edge_attr": "", "agent_x": "", "agent_node": "nodes",
    "agent_graph": "graphs", "rank": "", "last": "", "coupled": "", "cand_agent": "agents", "cand_node": "nodes",
    "cand_edge": "edges", "cand_kind": "", "cand_x": "", "cand_action": "", "slots": "cands", "pair_cand": "cands",
    "pair_node": "nodes",
}


@dataclass
class StateBatch:
    """Tensors of one batch of team states (see the module docstring); indices are batch-global."""

    x: torch.Tensor  # (P, NODE_DIM)
    node_graph: torch.Tensor  # (P,) graph of each node
    edge_index: torch.Tensor  # (2, E)
    edge_attr: torch.Tensor  # (E, EDGE_DIM)
    agent_x: torch.Tensor  # (K, AGENT_DIM)
    agent_node: torch.Tensor  # (K,)
    agent_graph: torch.Tensor  # (K,)
    rank: torch.Tensor  # (K,) index in the team: the decision order
    last: torch.Tensor  # (K,) bool: the team's last agent
    coupled: torch.Tensor  # (K,) bool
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

    def to(self, device) -> StateBatch:
        return StateBatch(**{k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in vars(self).items()})


def _ragged(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``concat(arange(s, s + l) for s, l)``, vectorised."""
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offsets = np.repeat(np.cumsum(lengths) - lengths, lengths)
    return np.repeat(starts, lengths) + np.arange(total) - offsets


def _log1p(a) -> np.ndarray:
    return np.log1p(np.asarray(a, dtype=np.float32))


def state_arrays(inst: Instance, positions) -> dict[str, np.ndarray]:
    """The numpy arrays of one team state (local indices)."""
    sg = static_graph(inst)
    n, m = sg.n, sg.m
    pos = np.asarray(positions, dtype=np.int64)
    N = len(pos)
    goals = sg.goals
    unfinished = pos != goals
    here = np.bincount(pos, minlength=n)
    here_unfinished = np.bincount(pos[unfinished], minlength=n)
    goal_unfinished = np.bincount(goals[unfinished], minlength=n)
    if unfinished.any():
        nearest = dijkstra(sg.graph, directed=True, indices=np.unique(pos[unfinished]), min_only=True,
                           limit=CLIP * 1.000001)
        nearest = np.minimum(np.nan_to_num(nearest, posinf=CLIP), CLIP)
    else:
        nearest = np.full(n, CLIP)
    x = np.stack([here > 0, _log1p(here), _log1p(here_unfinished), _log1p(goal_unfinished), sg.is_support_node,
                  nearest, np.full(n, float(N > 1)), np.full(n, sg.support_cost)], axis=1).astype(np.float32)

    rs_row, rs_node = sg.row_support
    on_support = np.zeros(len(sg.src), dtype=np.float32)
    np.maximum.at(on_support, rs_row, (here[rs_node] > 0).astype(np.float32))
    edge_attr = np.concatenate([sg.base_attr, on_support[:, None]], axis=1)

    # agents
    gr = sg.goal_row
    my_nom, my_red = sg.dist_nominal[gr, pos], sg.dist_reduced[gr, pos]
    order = np.lexsort((np.arange(N), goals, pos))  # same node and goal: lower index first
    same_before = np.zeros(N)
    sorted_key = pos[order] * max(n, 1) + goals[order]
    run_start = np.r_[0, np.flatnonzero(np.diff(sorted_key)) + 1]
    run_id = np.repeat(np.arange(len(run_start)), np.diff(np.r_[run_start, N]))
    same_before[order] = np.arange(N) - run_start[run_id]
    lower_here = _lower_here(pos)
    agent_x = np.stack([~unfinished, _log1p(np.minimum(my_nom, 1e6)), _log1p(np.minimum(my_red, 1e6)),
                        _log1p(here[pos] - 1), _log1p(lower_here), _log1p(same_before), np.full(N, float(N > 1)),
                        np.full(N, sg.support_cost)], axis=1).astype(np.float32)

    # candidates: moves, stay, support per agent
    deg = sg.indptr[pos + 1] - sg.indptr[pos]
    nb_idx = _ragged(sg.indptr[pos], deg)
    move_agent = np.repeat(np.arange(N), deg)
    move_dst = sg.nbr[nb_idx]
    move_e = sg.nbr_edge[nb_idx]
    move_src = pos[move_agent]
    move_row = np.where(np.asarray(inst.edge_u)[move_e] == move_src, move_e, move_e + m)
    cost = sg.base_attr[move_row, 0]
    reduced = sg.base_attr[move_row, 1]
    risky = sg.base_attr[move_row, 2]
    prog_nom = np.clip(my_nom[move_agent] - sg.dist_nominal[gr[move_agent], move_dst], -CLIP, CLIP)
    prog_red = np.clip(my_red[move_agent] - sg.dist_reduced[gr[move_agent], move_dst], -CLIP, CLIP)
    # pairs (move, support node of its edge)
    zlen = sg.sup_ptr[move_e + 1] - sg.sup_ptr[move_e]
    pair_move = np.repeat(np.arange(len(move_e)), zlen)
    pair_z = sg.sup_node[_ragged(sg.sup_ptr[move_e], zlen)]
    mover = move_agent[pair_move]
    others_at_z = here[pair_z] - (pos[mover] == pair_z)
    mate_on_support = np.zeros(len(move_e))
    np.add.at(mate_on_support, pair_move, others_at_z)
    # support demand: teammates whose move lies on a reduced-cost shortest path to their goal, at my node
    useful = (np.abs(reduced[pair_move] - (my_red[mover] - sg.dist_reduced[gr[mover], move_dst[pair_move]])) < 1e-6) & \
        unfinished[mover]
    demand_node = np.bincount(pair_z[useful], minlength=n)
    own = np.bincount(mover[useful & (pair_z == pos[mover])], minlength=N)
    demand = demand_node[pos] - own
    relevant_node = np.bincount(pair_z, minlength=n)
    relevant_own = np.bincount(mover[pair_z == pos[mover]], minlength=N)
    coupled = (np.bincount(move_agent, weights=mate_on_support > 0, minlength=N) > 0) | \
        (relevant_node[pos] - relevant_own > 0)

    per_agent = deg + 2
    first = np.cumsum(per_agent) - per_agent
    C = int(per_agent.sum())
    move_slot = first[move_agent] + (np.arange(len(move_agent)) - np.repeat(np.cumsum(deg) - deg, deg))
    stay_slot, support_slot = first + deg, first + deg + 1
    cand_agent = np.repeat(np.arange(N), per_agent)
    cand_node = pos[cand_agent].copy()
    cand_node[move_slot] = move_dst
    cand_edge = np.full(C, -1, dtype=np.int64)
    cand_edge[move_slot] = move_row
    cand_kind = np.full(C, SUPPORT, dtype=np.int64)
    cand_kind[move_slot] = MOVE
    cand_kind[stay_slot] = STAY
    cand_action = cand_node.copy()
    cand_action[support_slot] = n
    cand_x = np.zeros((C, CAND_DIM), dtype=np.float32)
    cand_x[np.arange(C), cand_kind] = 1.0
    cand_x[move_slot, 3:10] = np.stack([cost, reduced, risky, prog_nom, prog_red, _log1p(mate_on_support),
                                        np.zeros_like(cost)], axis=1)
    cand_x[:, 9] = (~unfinished)[cand_agent]
    cand_x[support_slot, 10] = _log1p(demand)
    cand_x[stay_slot, 11] = 1.0 - unfinished  # staying at one's goal
    width = int(per_agent.max()) if N else 0
    slots = np.full((N, width), -1, dtype=np.int64)
    slots[cand_agent, np.arange(C) - first[cand_agent]] = np.arange(C)
    return {"x": x, "edge_index": np.stack([sg.src, sg.dst]), "edge_attr": edge_attr, "agent_x": agent_x,
            "agent_node": pos, "rank": np.arange(N), "last": np.arange(N) == N - 1, "coupled": coupled,
            "cand_agent": cand_agent, "cand_node": cand_node, "cand_edge": cand_edge, "cand_kind": cand_kind,
            "cand_x": cand_x, "cand_action": cand_action, "slots": slots,
            "pair_cand": move_slot[pair_move], "pair_node": pair_z}


def _lower_here(pos: np.ndarray) -> np.ndarray:
    order = np.argsort(pos, kind="stable")
    sorted_pos = pos[order]
    run_start = np.r_[0, np.flatnonzero(np.diff(sorted_pos)) + 1]
    run_id = np.repeat(np.arange(len(run_start)), np.diff(np.r_[run_start, len(pos)]))
    out = np.zeros(len(pos))
    out[order] = np.arange(len(pos)) - run_start[run_id]
    return out


_DTYPES = {"x": np.float32, "edge_attr": np.float32, "agent_x": np.float32, "cand_x": np.float32,
           "last": np.bool_, "coupled": np.bool_}


def build_batch(instances: list[Instance], positions: list) -> StateBatch:
    """Featurise the team of ``instances[b]`` at ``positions[b]`` for every ``b``."""
    states = [state_arrays(inst, pos) for inst, pos in zip(instances, positions)]
    return _stack(states)


def _stack(states: list[dict]) -> StateBatch:
    sizes = {"nodes": [s["x"].shape[0] for s in states], "edges": [s["edge_attr"].shape[0] for s in states],
             "agents": [s["agent_x"].shape[0] for s in states], "cands": [s["cand_x"].shape[0] for s in states],
             "graphs": [1] * len(states)}
    offsets = {k: np.cumsum([0] + v[:-1]) for k, v in sizes.items()}
    width = max(s["slots"].shape[1] for s in states)
    fields = {}
    for key, kind in INDEX_OF.items():
        if key in ("agent_graph", "node_graph"):
            rows = "agent_x" if key == "agent_graph" else "x"
            parts = [np.full(s[rows].shape[0], b) for b, s in enumerate(states)]
        elif key == "slots":
            parts = [np.pad(np.where(s["slots"] >= 0, s["slots"] + offsets["cands"][b], -1),
                            ((0, 0), (0, width - s["slots"].shape[1])), constant_values=-1)
                     for b, s in enumerate(states)]
        elif kind in ("", "graphs"):
            parts = [s[key] for s in states]
        elif key == "cand_edge":
            parts = [np.where(s[key] >= 0, s[key] + offsets["edges"][b], -1) for b, s in enumerate(states)]
        else:
            parts = [s[key] + offsets[kind][b] for b, s in enumerate(states)]
        axis = 1 if key == "edge_index" else 0
        fields[key] = torch.from_numpy(np.ascontiguousarray(np.concatenate(parts, axis=axis)
                                                            .astype(_DTYPES.get(key, np.int64), copy=False)))
    return StateBatch(**fields, num_graphs=len(states), counts={k: int(sum(v)) for k, v in sizes.items()})


def concat_batches(batches: list[StateBatch]) -> StateBatch:
    """One :class:`StateBatch` holding every graph of ``batches`` (indices shifted, as PyG's ``Batch``)."""
    if len(batches) == 1:
        return batches[0]
    offsets = {k: 0 for k in batches[0].counts}
    width = max(b.slots.shape[1] for b in batches)
    parts: dict[str, list[torch.Tensor]] = {k: [] for k in INDEX_OF}
    for b in batches:
        for key, kind in INDEX_OF.items():
            value = getattr(b, key)
            if key == "slots":
                value = torch.nn.functional.pad(torch.where(value >= 0, value + offsets["cands"], -1),
                                                (0, width - value.shape[1]), value=-1)
            elif key == "cand_edge":
                value = torch.where(value >= 0, value + offsets["edges"], -1)
            elif kind:
                value = value + offsets[kind]
            parts[key].append(value)
        for k in offsets:
            offsets[k] += b.counts[k]
    return StateBatch(**{k: torch.cat(v, dim=1 if k == "edge_index" else 0) for k, v in parts.items()},
                      num_graphs=offsets["graphs"], counts=dict(offsets))
