"""The GNN policy's greedy decisions in numpy: the arithmetic of :mod:`.network` without importing torch.

``import torch`` alone takes about 2 s on a 2-core machine, longer than a whole greedy decode of a small
instance, so ``solve --method gnn`` without a time limit decodes with this engine (see
:func:`gnncoord.policy.solver.solve_gnn_many`). It reads the checkpoint's weights with
:mod:`.weights`, runs GINE policies only (GATv2 and Transformer layers come from torch_geometric), and
decodes greedily only. The sampled escapes from a cycle (:func:`.decoding.run_policy`) draw Gumbel noise
from numpy in both engines, so the plans are the torch engine's wherever float rounding leaves every
argmax where it was (``tests/test_numpy_policy.py``).
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix

from ..instance import Instance
from ..solvers.clock import BudgetExceeded
from .escapes import ESCAPE_SAMPLES, pick_escapes
from .features import EDGE_CACHE_MIN_ROWS, MOVE, NO_RANK, SUPPORT, StateBatch, build_state_arrays, concat_batches
from .masking import MASKED_LOGIT
from .weights import WeightsUnreadable, checkpoint_file, policy_config_of, read_checkpoint, training_objective

_LAYER_NORM_EPS = 1e-5


def _silu(x: np.ndarray) -> np.ndarray:
    """SiLU of ``x``, written over ``x`` (callers pass arrays of their own: a large decode allocates less)."""
    with np.errstate(over="ignore"):  # exp(-x) overflows to inf for very negative x, and x / inf is the right 0
        t = np.negative(x)
        np.exp(t, out=t)
        t += 1.0
        x /= t
        return x


class _MLP:
    """:func:`.network.mlp` from its ``state_dict`` entries: Linear layers with SiLU between them."""

    def __init__(self, state: dict[str, np.ndarray], prefix: str):
        self.layers = []
        if f"{prefix}weight" in state:  # one nn.Linear, not a Sequential
            self.layers.append((np.ascontiguousarray(state[f"{prefix}weight"].T), state.get(f"{prefix}bias")))
        index = 0
        while f"{prefix}{index}.weight" in state:
            bias = state.get(f"{prefix}{index}.bias")
            self.layers.append((np.ascontiguousarray(state[f"{prefix}{index}.weight"].T), bias))
            index += 2
        if not self.layers:
            raise WeightsUnreadable(f"no layers under {prefix!r}")

    def __call__(self, x: np.ndarray) -> np.ndarray:
        for i, (weight_t, bias) in enumerate(self.layers):
            x = x @ weight_t  # a new array from here on: the updates below write it in place
            if bias is not None:
                x += bias
            if i < len(self.layers) - 1:
                x = _silu(x)
        return x


class NumpyPolicy:
    """A GINE :class:`~.network.GNNPolicy` for greedy decisions, from its checkpoint, without torch."""

    def __init__(self, state: dict[str, np.ndarray], config: dict, checkpoint: Path, objective: str):
        if config.get("conv", "gine") != "gine":
            raise WeightsUnreadable(f"a {config.get('conv')} policy: only GINE layers run without torch")
        state = {k: np.asarray(v, dtype=np.float32) for k, v in state.items()}
        self.checkpoint, self.objective, self.config = checkpoint, objective, dict(config)
        self._edge_cache: dict = {}
        self._buffers: dict[tuple, np.ndarray] = {}
        self.node_in, self.edge_in = _MLP(state, "node_in."), _MLP(state, "edge_in.")
        #: Node feature columns the weights read (:attr:`.network.PolicyConfig.node_features`).
        self.node_features = self.node_in.layers[0][0].shape[0]
        self.convs = []
        for layer in range(int(config.get("layers", 0))):
            self.convs.append((_MLP(state, f"convs.{layer}.nn."), float(state[f"convs.{layer}.eps"].reshape(-1)[0]),
                               state[f"norms.{layer}.weight"], state[f"norms.{layer}.bias"]))
        self.agent_in = _MLP(state, "agent_in.")
        self.no_edge = state["no_edge"]
        self.option_static = _MLP(state, "option_static.")
        self.option_dynamic_t = np.ascontiguousarray(state["option_dynamic.weight"].T)
        self.option_out = _MLP(state, "option_out.")

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> NumpyPolicy:
        """The policy of checkpoint ``path`` (a file, or a run folder with ``best.pt`` or ``last.pt``);
        :class:`~.weights.WeightsUnreadable` when this engine cannot run it (the torch loader then decides)."""
        path = checkpoint_file(path)
        if not path.is_file():
            raise WeightsUnreadable(f"{path}: no such file")
        data = read_checkpoint(path)
        try:
            config = policy_config_of(path, data)
        except ValueError as exc:
            raise WeightsUnreadable(str(exc)) from None
        if not isinstance(config, dict):
            raise WeightsUnreadable("no policy_config")
        try:
            return cls(data["model"], config, path, training_objective(path, data))
        except KeyError as exc:
            raise WeightsUnreadable(f"missing weight {exc}") from None

    def encode(self, b: StateBatch) -> np.ndarray:
        """``(C, h)``: the option scorer's first layer without its dynamic term (:meth:`.network.GNNPolicy.encode`)."""
        h = self.node_in(b.x[:, : self.node_features])
        rows = self.edge_rows(b)
        e = rows.embedding
        # one message buffer per size, refilled in place: a fresh array of every edge row's message per layer
        # costs more in page faults than its arithmetic (30,000 rows x 64 at 2,000 nodes)
        messages = self._buffers.get(e.shape)
        if messages is None:
            messages = self._buffers[e.shape] = np.empty(e.shape, dtype=np.float32)
        zero = np.zeros((1, e.shape[1]), dtype=np.float32)  # a row, not a scalar: numpy's faster maximum loop
        for nn, eps, weight, bias in self.convs:
            np.take(h, rows.src, axis=0, out=messages, mode="clip")  # "raise" buffers a given out; src is valid
            messages += e
            np.maximum(messages, zero, out=messages)
            h = h + nn(rows.gather_sum @ messages + (1.0 + eps) * h)
            h -= h.mean(axis=1, keepdims=True)  # LayerNorm, in place on the new h
            h /= np.sqrt(np.square(h).mean(axis=1, keepdims=True) + _LAYER_NORM_EPS)
            h *= weight
            h += bias
        counts = np.bincount(b.node_graph, minlength=b.num_graphs)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        # nodes lie graph after graph, and every graph has >= 2 nodes (SPEC section 1), so no run is empty
        context = np.add.reduceat(h, starts, axis=0) / counts[:, None].astype(np.float32)
        agent = self.agent_in(np.concatenate([b.agent_x, h[b.agent_node], context[b.agent_graph]], axis=1))
        cand_rows = np.maximum(b.cand_edge, 0)
        if rows.position is not None:
            cand_rows = rows.position[cand_rows]
        edge = np.where((b.cand_edge >= 0)[:, None], e[cand_rows], self.no_edge)
        return self.option_static(np.concatenate([agent[b.cand_agent], h[b.cand_node], edge, b.cand_x], axis=1))

    def edge_rows(self, b: StateBatch) -> EdgeRows:
        """``edge_in`` of every edge row, with the sources and the sparse matrix that sums messages into their
        destination nodes (:class:`EdgeRows`).

        On one large graph all of it is kept per graph as :meth:`.network.GNNPolicy.edge_embedding` keeps the
        embeddings: only the last column of an edge row changes during an episode, so both embeddings of every
        row are computed once, and between steps of one graph (``b.graph_key``) only the rows whose last column
        changed are rewritten. Rows whose message always equals another's (``b.message_twin``: a support node's
        two rows towards the ends of one risky edge) share one message row, and the message rows are kept in
        order of destination node, so that the sum reads them in sequence (five times faster at 30,000 rows than
        in the batch's order; each node adds its messages in edge-row order, as without either). The arrays
        returned are that kept state: valid until the next call, never to be written."""
        attr, dst = b.edge_attr, b.edge_index[1]
        if b.graph_key is None or len(attr) < EDGE_CACHE_MIN_ROWS:  # several graphs, or one small one
            return EdgeRows(self.edge_in(attr), b.edge_index[0], _gather_sum(dst, len(b.x)), None)
        on = attr[:, -1] > 0.5
        key = b.graph_key
        cached = self._edge_cache.get(key)
        if cached is None:
            # one message row per distinct message (b.message_twin), in order of destination node
            twin = np.arange(len(attr)) if b.message_twin is None else np.asarray(b.message_twin)
            own = np.flatnonzero(twin == np.arange(len(attr)))
            order = own[np.argsort(dst[own], kind="stable")]
            column = np.empty(len(attr), dtype=np.int64)
            column[order] = np.arange(len(order))
            position = column[twin]  # every edge row's message row
            static = np.ascontiguousarray(attr[order, :-1])
            zeros, ones = np.zeros((len(static), 1), np.float32), np.ones((len(static), 1), np.float32)
            both = self.edge_in(np.concatenate([np.concatenate([static, zeros], 1), np.concatenate([static, ones], 1)]))
            on = on[order]
            # built from its index arrays (a COO build would sort each node's columns): each node sums its
            # messages in edge-row order, as without twins
            by_node = np.argsort(dst, kind="stable")
            indptr = np.concatenate([[0], np.cumsum(np.bincount(dst, minlength=len(b.x)))])
            gather_sum = csr_matrix((np.ones(len(attr), dtype=np.float32), position[by_node], indptr),
                                    shape=(len(b.x), len(order)))
            rows = EdgeRows(np.where(on[:, None], both[len(static):], both[:len(static)]), b.edge_index[0][order],
                            gather_sum, position)
            self._edge_cache = {key: [rows, both, order, on]}  # one graph at a time: a decode's steps share it
            return rows
        rows, both, order, was_on = cached
        on = on[order]
        changed = np.flatnonzero(on != was_on)
        if len(changed):
            rows.embedding[changed] = both[changed + on[changed] * len(on)]
            cached[3] = on
        return rows

    def option_logits(self, b: StateBatch, pre: np.ndarray, chosen: np.ndarray, who: np.ndarray) -> np.ndarray:
        """:meth:`.network.GNNPolicy.option_logits`: masked logits of agents ``who`` given teammates' ``chosen``."""
        dynamic, forced = dynamic_inputs(b, chosen)
        slots = b.slots[who]
        valid = slots >= 0
        rows = np.maximum(slots, 0)
        z = pre[rows] + dynamic[rows] @ self.option_dynamic_t
        logits = self.option_out(_silu(z))[..., 0]
        idle = b.cand_kind[rows] != MOVE
        allowed = valid & ~(forced[who][:, None] & idle)
        return np.where(allowed, logits, np.float32(MASKED_LOGIT))

    def decide_options(self, b: StateBatch, fixed: np.ndarray | None = None, deadline: float | None = None,
                       rng: np.random.Generator | None = None, pre: np.ndarray | None = None):
        """Every agent's option row and its log-probability, decided round by round as
        :func:`.network.evaluate_actions` decides: greedily, or with ``rng`` by Gumbel-max (the torch engine's
        draws for a numpy generator). Agents whose row ``fixed`` gives (>= 0) keep it and count as decided
        teammates; ``pre`` reuses :meth:`encode`. Raises :class:`~gnncoord.solvers.clock.BudgetExceeded`
        between rounds once ``deadline`` has passed."""
        pre = self.encode(b) if pre is None else pre
        chosen = np.full(len(b.rank), -1, dtype=np.int64) if fixed is None else fixed.astype(np.int64).copy()
        agent_logp = np.zeros(len(b.rank), dtype=np.float32)
        open_ = chosen < 0
        for who in decision_rounds(b):
            who = who & open_
            if not who.any():
                continue
            if deadline is not None and time.perf_counter() > deadline:
                raise BudgetExceeded("policy decode: time budget exceeded within a step")
            logits = self.option_logits(b, pre, chosen, who)
            shifted = logits - logits.max(axis=1, keepdims=True)
            logp = shifted - np.log(np.exp(shifted).sum(axis=1, keepdims=True))
            if rng is None:
                pick = logits.argmax(axis=1)
            else:
                pick = (logp + rng.gumbel(size=logp.shape).astype(np.float32)).argmax(axis=1)
            rows = np.arange(len(pick))
            chosen[who] = b.slots[who][rows, pick]
            agent_logp[who] = logp[rows, pick]
        return chosen, agent_logp

    def decider(self) -> NumpyDecider:
        """The decider of :func:`.decoding.run_policy` (greedy)."""
        return NumpyDecider(self)


class NumpyDecider:
    """Greedy joint actions from a :class:`NumpyPolicy`, and a cycle's sampled escapes as the torch engine draws
    them (:class:`.torch_decider.TorchDecider` without a generator: ``numpy.random.default_rng(escape_seed)``)."""

    def __init__(self, policy: NumpyPolicy, escape_seed: int = 0):
        self.policy = policy
        self.escape_generator = np.random.default_rng(escape_seed)

    def session(self):
        return contextlib.nullcontext()

    def decide(self, instances: list[Instance], positions: list, *, greedy: bool, deadline: float | None,
               defaults: np.ndarray | None = None, deciding: np.ndarray | None = None) -> np.ndarray:
        """:meth:`.torch_decider.TorchDecider.decide`, greedy only."""
        if not greedy:
            raise ValueError("the numpy policy decodes greedily only")
        b = build_state_arrays(instances, positions, deadline, self.policy.node_features)
        fixed = None if deciding is None else np.where(deciding, -1, option_rows(b, defaults))
        return b.cand_action[self.policy.decide_options(b, fixed, deadline)[0]]

    def escapes(self, instances: list[Instance], positions: list, visited: list[set],
                deadline: float | None) -> dict[int, np.ndarray]:
        """:meth:`.torch_decider.TorchDecider.escapes`: one encoding, :data:`~.escapes.ESCAPE_SAMPLES` copies."""
        b = build_state_arrays(instances, positions, deadline, self.policy.node_features)
        pre = np.tile(self.policy.encode(b), (ESCAPE_SAMPLES, 1))
        copies = concat_batches([b] * ESCAPE_SAMPLES)
        chosen, agent_logp = self.policy.decide_options(copies, deadline=deadline, rng=self.escape_generator, pre=pre)
        logprob = np.zeros(copies.num_graphs, dtype=np.float32)
        np.add.at(logprob, copies.agent_graph, agent_logp)
        return pick_escapes(instances, positions, visited, copies.cand_action[chosen], logprob)


@dataclass
class EdgeRows:
    """What the message passing of one batch reads: every edge row's embedding, source node and, as a sparse
    ``(nodes, rows)`` matrix, its destination; ``position[r]`` is where the batch's edge row ``r`` lies when the
    rows are kept in another order (None: the batch's own)."""

    embedding: np.ndarray
    src: np.ndarray
    gather_sum: csr_matrix
    position: np.ndarray | None


def option_rows(b: StateBatch, actions: np.ndarray) -> np.ndarray:
    """:func:`.network.option_rows` on numpy arrays: each agent's option row of its SPEC action."""
    table = np.where(b.slots >= 0, b.cand_action[np.maximum(b.slots, 0)], -1)
    match = table == np.asarray(actions)[:, None]
    if not match.any(axis=1).all():
        bad = int(np.flatnonzero(~match.any(axis=1))[0])
        raise ValueError(f"agent row {bad}: action {int(actions[bad])} is not one of its options")
    return b.slots[np.arange(len(b.slots)), match.argmax(axis=1)]


def _gather_sum(dst: np.ndarray, nodes: int) -> csr_matrix:
    """``(nodes, rows)``: a product with it sums every edge row's message into the row's destination node."""
    rows = len(dst)
    return csr_matrix((np.ones(rows, dtype=np.float32), (dst, np.arange(rows))), shape=(nodes, rows))


def decision_rounds(b: StateBatch) -> list[np.ndarray]:
    """:func:`.network._rounds` on numpy arrays: agents layer by layer, then the last agents."""
    others = ~b.last
    rounds = [others & (b.layer == r) for r in np.unique(b.layer[others])] if others.any() else []
    return rounds + [b.last.copy()]


def dynamic_inputs(b: StateBatch, chosen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`.network.dynamic_inputs` on numpy arrays."""
    decided = chosen >= 0
    kind = np.where(decided, b.cand_kind[np.maximum(chosen, 0)], -1)
    num_nodes, num_cands = len(b.x), len(b.cand_x)
    supporting = decided & (kind == SUPPORT)
    min_support = np.full(num_nodes, NO_RANK, dtype=np.int64)
    np.minimum.at(min_support, b.agent_node[supporting], b.rank[supporting])
    mover_rank = b.rank[b.cand_agent[b.pair_cand]]
    covered = np.zeros(num_cands, dtype=np.float32)
    np.maximum.at(covered, b.pair_cand, (min_support[b.pair_node] < mover_rank).astype(np.float32))
    is_chosen = np.zeros(num_cands, dtype=bool)
    is_chosen[chosen[decided]] = True
    crossing = is_chosen[b.pair_cand]
    min_cross = np.full(num_nodes, NO_RANK, dtype=np.int64)
    np.minimum.at(min_cross, b.pair_node[crossing], mover_rank[crossing])
    needed_agent = min_cross[b.agent_node] < b.rank
    needed = ((b.cand_kind == SUPPORT) & needed_agent[b.cand_agent]).astype(np.float32)
    moving = decided & (kind == MOVE)
    min_move = np.full(len(b.edge_attr), NO_RANK, dtype=np.int64)
    np.minimum.at(min_move, b.cand_edge[chosen[moving]], b.rank[moving])
    follow = ((b.cand_kind == MOVE) & (min_move[np.maximum(b.cand_edge, 0)] < b.rank[b.cand_agent])).astype(np.float32)
    moved = (moving & ~b.last).astype(np.float32)
    team_moved = np.zeros(b.num_graphs, dtype=np.float32)
    np.maximum.at(team_moved, b.agent_graph, moved)
    has_move = np.zeros(len(b.rank), dtype=np.float32)
    np.maximum.at(has_move, b.cand_agent, (b.cand_kind == MOVE).astype(np.float32))
    forced = b.last & (team_moved[b.agent_graph] == 0) & (has_move > 0)
    return np.stack([covered, needed, follow], axis=1), forced
