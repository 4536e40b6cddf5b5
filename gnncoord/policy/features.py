"""Agent-conditioned graph features for the GNN policy: one copy of the EG per agent, as PyG tensors.

Every agent reads its own copy of its team's graph, so features that depend on "who am I, where is my
goal, where are my teammates" stay node and edge features of fixed width, whatever ``n`` and ``N``.
A batch of ``B`` instances with teams ``N_b`` holds ``K = sum N_b`` copies; copies are laid out agent by
agent, graph by graph, exactly like ``torch_geometric.data.Batch`` lays out graphs.

Node features of copy ``k`` (agent at ``p``, goal ``g``), all bounded so that large graphs look like
small ones locally: is self / is my goal / teammates here / teammates' goals here (fractions of N) /
is a support node / ``d(v, g) - d(p, g)`` clipped, for nominal and for reduced costs / ``d(p, v)``
clipped / nearest teammate's distance to ``v`` clipped / teammates at my node with a lower index (the
tie-breaker that lets identical agents at one node split into mover and supporter) / support cost.

Edges: both directions of every EG edge, plus *support edges* ``z -> u`` for every support node ``z``
of a risky edge ``u -> v`` (so message passing sees "a teammate at z could make this move cheap").
Edge features: nominal cost, reduced cost, risky, a teammate stands on a support node of this edge,
I stand on one, the detour ``c + d(v, g) - d(u, g)`` (nominal and reduced), is a support edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..instance import Instance
from ..solvers.base import nominal_shortest_paths

NODE_DIM = 12
EDGE_DIM = 8
CLIP = 3.0


@dataclass
class StaticGraph:
    """Per-instance arrays that never change during an episode (cached per instance)."""

    n: int
    src: np.ndarray  # (2m + s,) edge sources: EG edges both ways, then support edges
    dst: np.ndarray
    num_graph_edges: int  # 2m
    base_attr: np.ndarray  # (2m + s, 3): cost, reduced cost, risky of the (supported) edge
    edge_of: np.ndarray  # (2m + s,) the undirected EG edge id each row belongs to
    support: np.ndarray  # (m, n) bool Z_e
    support_node: np.ndarray  # (n,) float
    dist_nominal: np.ndarray  # (n, n)
    dist_reduced: np.ndarray  # (n, n)
    goals: np.ndarray  # (N,)


_CACHE: dict[int, tuple[Instance, StaticGraph]] = {}


def static_graph(inst: Instance) -> StaticGraph:
    """The cached :class:`StaticGraph` of ``inst``."""
    hit = _CACHE.get(id(inst))
    if hit is not None and hit[0] is inst:
        return hit[1]
    m = inst.num_edges
    src = np.concatenate([inst.edge_u, inst.edge_v])
    dst = np.concatenate([inst.edge_v, inst.edge_u])
    edge_of = np.concatenate([np.arange(m), np.arange(m)])
    e_sup, z_sup = np.nonzero(inst.edge_support)
    # support edge z -> u and z -> v for each support node z of risky edge {u, v}
    sup_src = np.concatenate([z_sup, z_sup])
    sup_dst = np.concatenate([inst.edge_u[e_sup], inst.edge_v[e_sup]])
    sup_edge = np.concatenate([e_sup, e_sup])
    per_edge = np.stack([inst.edge_cost, inst.edge_reduced_cost, inst.edge_risky.astype(float)], axis=1)
    all_edge = np.concatenate([edge_of, sup_edge])
    dn, _ = nominal_shortest_paths(inst)
    dr, _ = nominal_shortest_paths(inst, inst.edge_reduced_cost)
    graph = StaticGraph(
        n=inst.num_nodes, src=np.concatenate([src, sup_src]), dst=np.concatenate([dst, sup_dst]),
        num_graph_edges=2 * m, base_attr=per_edge[all_edge], edge_of=all_edge, support=inst.edge_support,
        support_node=inst.edge_support.any(axis=0).astype(float), dist_nominal=dn, dist_reduced=dr,
        goals=np.asarray(inst.goals, dtype=np.int64))
    if len(_CACHE) > 20_000:
        _CACHE.clear()
    _CACHE[id(inst)] = (inst, graph)
    return graph


@dataclass
class AgentBatch:
    """Tensors of one batch of agent copies (see the module docstring)."""

    x: torch.Tensor  # (P, NODE_DIM)
    edge_index: torch.Tensor  # (2, E)
    edge_attr: torch.Tensor  # (E, EDGE_DIM)
    copy_of_node: torch.Tensor  # (P,) agent copy each node belongs to
    self_node: torch.Tensor  # (K,) node index of each agent's position
    graph_of_agent: torch.Tensor  # (K,)
    cand_edge: torch.Tensor  # (C,) edge rows that are moves of their copy's agent
    cand_agent: torch.Tensor  # (C,)
    cand_action: torch.Tensor  # (C,) the action (= destination node, local) of each move
    stay_action: torch.Tensor  # (K,) own node, local
    support_action: torch.Tensor  # (K,) n_b
    rank: torch.Tensor  # (K,) the agent's index in its team: agents decide in this order
    last: torch.Tensor  # (K,) bool: the team's last agent to decide
    pair_cand: torch.Tensor  # (Q,) candidate move ...
    pair_node: torch.Tensor  # (Q,) ... and a support node of its edge (node index in the mover's copy)
    mate_src: torch.Tensor  # (R,) agent j ...
    mate_dst: torch.Tensor  # (R,) ... decides before teammate k
    mate_node: torch.Tensor  # (R,) j's position as a node of k's copy
    num_graphs: int
    num_actions: int  # max n_b + 1 (width of the logits)

    def to(self, device) -> AgentBatch:
        return AgentBatch(**{k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in vars(self).items()})


def build_batch(instances: list[Instance], positions: list[np.ndarray]) -> AgentBatch:
    """Featurise agents at ``positions[b]`` on ``instances[b]`` for every ``b``."""
    xs, srcs, dsts, attrs, copy_ids = [], [], [], [], []
    self_nodes, graph_ids, cand_e, cand_a, cand_act, stay, support = [], [], [], [], [], [], []
    ranks, lasts, pair_c, pair_n, mate_s, mate_d, mate_n = [], [], [], [], [], [], []
    node_offset = edge_offset = agent_offset = cand_offset = 0
    for b, (inst, pos) in enumerate(zip(instances, positions)):
        sg = static_graph(inst)
        n, N = sg.n, len(pos)
        pos = np.asarray(pos, dtype=np.int64)
        goals = sg.goals
        nodes = np.arange(n)
        is_self = nodes[None, :] == pos[:, None]  # (N, n)
        is_goal = nodes[None, :] == goals[:, None]
        here = is_self.sum(axis=0)[None, :] - is_self  # teammates at v
        goal_here = is_goal.sum(axis=0)[None, :] - is_goal
        dn_goal = sg.dist_nominal[goals]  # (N, n) d(v, g_k)
        dr_goal = sg.dist_reduced[goals]
        rel_n = np.clip(dn_goal - dn_goal[np.arange(N), pos][:, None], -CLIP, CLIP)
        rel_r = np.clip(dr_goal - dr_goal[np.arange(N), pos][:, None], -CLIP, CLIP)
        from_self = np.clip(sg.dist_nominal[pos], 0, CLIP)  # (N, n) d(p_k, v)
        if N > 1:
            mates = sg.dist_nominal[pos]  # (N, n) distance of each agent to v
            others = np.where(np.eye(N, dtype=bool)[:, :, None], np.inf, mates[None, :, :])
            nearest_mate = np.clip(others.min(axis=1), 0, CLIP)
        else:
            nearest_mate = np.full((N, n), CLIP)
        lower_here = np.array([(pos[:k] == pos[k]).sum() for k in range(N)], dtype=float)
        x = np.stack([
            is_self, is_goal, here / N, goal_here / N, np.broadcast_to(sg.support_node, (N, n)),
            rel_n, rel_r, from_self, nearest_mate, is_self * lower_here[:, None] / N,
            np.broadcast_to(float(N > 1), (N, n)), np.full((N, n), inst.support_cost),
        ], axis=2).reshape(N * n, NODE_DIM)
        xs.append(x)

        E = len(sg.src)
        occupied = np.zeros((N, n), dtype=bool)
        occupied[np.arange(N), pos] = True
        mate_on = (np.bincount(pos, minlength=n)[None, :] - occupied) > 0  # (N, n) teammate at node
        sup = sg.support[sg.edge_of]  # (E, n)
        teammate_on_support = (mate_on[:, None, :] & sup[None]).any(axis=2)  # (N, E)
        self_on_support = sup[:, pos].T  # (N, E)
        src, dst = sg.src, sg.dst
        detour_n = sg.base_attr[:, 0][None] + dn_goal[:, dst] - dn_goal[:, src]
        detour_r = sg.base_attr[:, 1][None] + dr_goal[:, dst] - dr_goal[:, src]
        is_support_edge = np.arange(E) >= sg.num_graph_edges
        attr = np.concatenate([
            np.broadcast_to(sg.base_attr, (N, E, 3)),
            np.stack([teammate_on_support, self_on_support, np.clip(detour_n, -CLIP, CLIP),
                      np.clip(detour_r, -CLIP, CLIP), np.broadcast_to(is_support_edge, (N, E))], axis=2),
        ], axis=2).reshape(N * E, EDGE_DIM)
        attrs.append(attr)
        copy_base = node_offset + n * np.arange(N)[:, None]  # (N, 1)
        srcs.append((copy_base + src[None]).reshape(-1))
        dsts.append((copy_base + dst[None]).reshape(-1))
        copy_ids.append(np.repeat(agent_offset + np.arange(N), n))
        self_nodes.append(copy_base[:, 0] + pos)
        graph_ids.append(np.full(N, b))
        # candidate moves: graph edges leaving the agent's own node
        k_idx, e_idx = np.nonzero(src[None, : sg.num_graph_edges] == pos[:, None])
        cand_e.append(edge_offset + k_idx * E + e_idx)
        cand_a.append(agent_offset + k_idx)
        cand_act.append(dst[e_idx])
        # each candidate move with every support node of its (risky) edge, as a node of the mover's copy
        c_idx, z_idx = np.nonzero(sg.support[sg.edge_of[e_idx]])
        pair_c.append(cand_offset + c_idx)
        pair_n.append(copy_base[k_idx[c_idx], 0] + z_idx)
        j_idx, k2_idx = np.nonzero(np.triu(np.ones((N, N), dtype=bool), k=1))  # j < k
        mate_s.append(agent_offset + j_idx)
        mate_d.append(agent_offset + k2_idx)
        mate_n.append(copy_base[k2_idx, 0] + pos[j_idx])
        ranks.append(np.arange(N))
        lasts.append(np.arange(N) == N - 1)
        stay.append(pos)
        support.append(np.full(N, n))
        node_offset += N * n
        edge_offset += N * E
        agent_offset += N
        cand_offset += len(e_idx)

    cat = lambda parts, dtype: torch.from_numpy(np.concatenate(parts).astype(dtype))
    return AgentBatch(
        x=cat(xs, np.float32),
        edge_index=torch.stack([cat(srcs, np.int64), cat(dsts, np.int64)]),
        edge_attr=cat(attrs, np.float32),
        copy_of_node=cat(copy_ids, np.int64),
        self_node=cat(self_nodes, np.int64),
        graph_of_agent=cat(graph_ids, np.int64),
        cand_edge=cat(cand_e, np.int64),
        cand_agent=cat(cand_a, np.int64),
        cand_action=cat(cand_act, np.int64),
        stay_action=cat(stay, np.int64),
        support_action=cat(support, np.int64),
        rank=cat(ranks, np.int64),
        last=cat(lasts, np.bool_),
        pair_cand=cat(pair_c, np.int64),
        pair_node=cat(pair_n, np.int64),
        mate_src=cat(mate_s, np.int64),
        mate_dst=cat(mate_d, np.int64),
        mate_node=cat(mate_n, np.int64),
        num_graphs=len(instances),
        num_actions=max(inst.num_nodes for inst in instances) + 1,
    )


def concat_batches(batches: list[AgentBatch]) -> AgentBatch:
    """One :class:`AgentBatch` holding every graph of ``batches`` (indices shifted, as PyG's ``Batch``)."""
    if len(batches) == 1:
        return batches[0]
    node_off = edge_off = agent_off = graph_off = cand_off = 0
    parts: dict[str, list[torch.Tensor]] = {k: [] for k in (
        "x", "edge_index", "edge_attr", "copy_of_node", "self_node", "graph_of_agent", "cand_edge", "cand_agent",
        "cand_action", "stay_action", "support_action", "rank", "last", "pair_cand", "pair_node", "mate_src", "mate_dst",
        "mate_node")}
    for b in batches:
        parts["x"].append(b.x)
        parts["edge_index"].append(b.edge_index + node_off)
        parts["edge_attr"].append(b.edge_attr)
        parts["copy_of_node"].append(b.copy_of_node + agent_off)
        parts["self_node"].append(b.self_node + node_off)
        parts["graph_of_agent"].append(b.graph_of_agent + graph_off)
        parts["cand_edge"].append(b.cand_edge + edge_off)
        parts["cand_agent"].append(b.cand_agent + agent_off)
        for key in ("cand_action", "stay_action", "support_action", "rank", "last"):
            parts[key].append(getattr(b, key))
        parts["pair_cand"].append(b.pair_cand + cand_off)
        parts["pair_node"].append(b.pair_node + node_off)
        parts["mate_src"].append(b.mate_src + agent_off)
        parts["mate_dst"].append(b.mate_dst + agent_off)
        parts["mate_node"].append(b.mate_node + node_off)
        cand_off += b.cand_edge.shape[0]
        node_off += b.x.shape[0]
        edge_off += b.edge_attr.shape[0]
        agent_off += b.self_node.shape[0]
        graph_off += b.num_graphs
    return AgentBatch(**{k: torch.cat(v, dim=1 if k == "edge_index" else 0) for k, v in parts.items()},
                      num_graphs=graph_off, num_actions=max(b.num_actions for b in batches))


def concat_masks(masks: list[torch.Tensor]) -> torch.Tensor:
    """Stack per-agent masks of different widths, padding with False (= not allowed)."""
    width = max(m.shape[1] for m in masks)
    return torch.cat([torch.nn.functional.pad(m, (0, width - m.shape[1]), value=False) for m in masks])
