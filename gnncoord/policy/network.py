"""The size-generalising GNN actor-critic: one shared graph encoding per state, a pointer over each agent's options.

No parameter depends on the number of nodes or agents. The encoder runs message passing once over
the team's graph (O(n + m) per state, not per agent); each agent is read out at its node together
with its own goal-relative inputs; every option (move along an edge, stay, support) is scored from
(agent, destination node, edge, option features). The value is a sum of per-agent terms.

Agents decide in team order, and three *dynamic* inputs carry what coordination needs: whether an
earlier teammate's support already covers a move, whether an earlier teammate crosses an edge
that my node supports, and whether an earlier teammate at my node takes the same move (so a team
that starts together stays together); the team's last agent must move when nobody else did (a joint step in which
nobody moves never helps). Identical agents stay distinguishable through their rank at a node, so
two of them split into mover and supporter instead of deadlocking. Because the dynamic inputs only
ever come from interacting agents (see :mod:`gnncoord.policy.features`), agents decide in layers
(uncoupled ones and independent chains in parallel), then the last agent: the same distribution as
deciding one by one, in ``1 + (longest chain)`` cheap rounds over cached encodings
(the first layer of the option scorer is precomputed; a round adds only the dynamic term).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from ..solvers.clock import BudgetExceeded
from .features import (
    AGENT_DIM,
    CAND_DIM,
    DYNAMIC_DIM,
    EDGE_CACHE_MIN_ROWS,
    EDGE_DIM,
    MOVE,
    NO_RANK,
    NODE_DIM,
    NODE_DIM_BASE,
    SUPPORT,
    StateBatch,
)
from .masking import masked_logits

#: Message-passing layer types, all taking ``edge_dim``.
CONV_LAYERS = ("gine", "gatv2", "transformer")


@dataclass(frozen=True)
class PolicyConfig:
    """Architecture; saved in ``args.json`` beside every checkpoint."""

    hidden: int = 64
    """Width of node, edge and head embeddings."""
    layers: int = 4
    """Message-passing rounds."""
    conv: str = "gine"
    """Layer type, all taking ``edge_dim``: gine | gatv2 | transformer."""
    heads: int = 4
    """Attention heads for gatv2 / transformer."""
    node_features: int = NODE_DIM_BASE
    """Node feature columns read: 10 (the base ones; every policy trained before the support-demand fields)
    or 12 (with them)."""

    def __post_init__(self):
        for name in ("hidden", "layers", "heads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.conv not in CONV_LAYERS:
            raise ValueError(f"conv must be one of {', '.join(CONV_LAYERS)}, got {self.conv!r}")
        if self.node_features not in (NODE_DIM_BASE, NODE_DIM):
            raise ValueError(f"node_features must be {NODE_DIM_BASE} or {NODE_DIM}, got {self.node_features!r}")


def scatter(src: torch.Tensor, index: torch.Tensor, dim: int = 0, dim_size: int | None = None,
            reduce: str = "sum") -> torch.Tensor:
    """``torch_geometric.utils.scatter`` along dimension 0 (sum / mean / max; 0 where a group is empty)."""
    assert dim == 0
    size = int(index.max()) + 1 if dim_size is None else dim_size
    shape = (size,) + tuple(src.shape[1:])
    if reduce == "max":
        return src.new_zeros(shape).scatter_reduce(0, _expand(index, src), src, "amax", include_self=False)
    total = src.new_zeros(shape).index_add_(0, index, src)
    if reduce == "sum":
        return total
    if reduce == "mean":
        count = torch.bincount(index, minlength=size).clamp(min=1).to(src.dtype)
        return total / count.view((-1,) + (1,) * (src.dim() - 1))
    raise ValueError(f"unknown reduce {reduce!r}")


def _expand(index: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return index.view((-1,) + (1,) * (like.dim() - 1)).expand_as(like)


class GINELayer(nn.Module):
    """GINE message passing, ``nn((1 + eps) x_i + sum_j relu(x_j + e_ji))`` (Hu et al. 2020), in plain torch.

    The same parameters (``nn``, buffer ``eps``) and arithmetic as ``torch_geometric.nn.GINEConv`` without
    ``edge_dim`` (tested equal), so that the policy's inference path does not import torch_geometric,
    which takes about 3 s here (it imports ``torch._dynamo`` and its datasets).
    """

    def __init__(self, network: nn.Module):
        super().__init__()
        self.nn = network
        self.register_buffer("eps", torch.zeros(1))

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor, edge_attr: torch.Tensor) -> torch.Tensor:
        # in place on the gathered rows (index_select's backward needs only the indices): one edge-row tensor less
        messages = x.index_select(0, edge_index[0]).add_(edge_attr).relu_()
        aggregated = torch.zeros_like(x).index_add_(0, edge_index[1], messages)
        return self.nn(aggregated + (1 + self.eps) * x)


def mlp(*sizes: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


@dataclass
class Encoded:
    """What one encoder pass caches for every decision round."""

    pre: torch.Tensor  # (C, h) first layer of the option scorer, without the dynamic term
    value: torch.Tensor  # (B,)


class GNNPolicy(nn.Module):
    """Actor-critic over a :class:`StateBatch`."""

    def __init__(self, config: PolicyConfig = PolicyConfig()):
        super().__init__()
        self.config = config
        #: The signal the weights were trained on (``cost`` or ``spec``): what the critic's values mean.
        #: Checkpoints set it on loading; a fresh policy takes SPEC's reward.
        self.objective = "spec"
        h = config.hidden
        self.node_in = mlp(config.node_features, h, h)
        self.edge_in = mlp(EDGE_DIM, h, h)
        self.convs = nn.ModuleList()
        self.norms = nn.ModuleList()
        for _ in range(config.layers):
            if config.conv == "gine":
                # no edge projection: the edge embedding (width h) is added to messages as it is; a per-layer
                # projection of every edge row would cost O(E h^2) per layer, the bulk of the work.
                conv = GINELayer(mlp(h, h, h))
            elif config.conv == "gatv2":
                from torch_geometric.nn import GATv2Conv  # imported on use: 3 s that GINE policies never pay
                conv = GATv2Conv(h, h // config.heads, heads=config.heads, edge_dim=h)
            elif config.conv == "transformer":
                from torch_geometric.nn import TransformerConv  # imported on use, as GATv2Conv
                conv = TransformerConv(h, h // config.heads, heads=config.heads, edge_dim=h)
            else:
                raise ValueError(f"unknown conv {config.conv!r}: choose gine, gatv2 or transformer")
            self.convs.append(conv)
            # LayerNorm per node keeps activations independent of graph size (no batch statistics).
            self.norms.append(nn.LayerNorm(h))
        self.agent_in = mlp(AGENT_DIM + 2 * h, h, h)
        self.no_edge = nn.Parameter(torch.zeros(h))
        self.option_static = nn.Linear(3 * h + CAND_DIM, h)
        self.option_dynamic = nn.Linear(DYNAMIC_DIM, h, bias=False)
        self.option_out = mlp(h, h, 1)
        self.value_head = mlp(h, h, 1)
        self._edge_cache: dict = {}

    def encode(self, batch: StateBatch) -> Encoded:
        h = self.node_in(batch.x[:, : self.config.node_features])
        e = self.edge_embedding(batch)
        for conv, norm in zip(self.convs, self.norms):
            h = norm(h + conv(h, batch.edge_index, e))
        context = scatter(h, batch.node_graph, dim=0, dim_size=batch.num_graphs, reduce="mean")
        # index_select, not indexing: its gradient is an index_add, indexing's a much slower accumulating index_put
        agent = self.agent_in(torch.cat([batch.agent_x, h.index_select(0, batch.agent_node),
                                         context.index_select(0, batch.agent_graph)], dim=1))
        edge = torch.where((batch.cand_edge >= 0)[:, None], e.index_select(0, batch.cand_edge.clamp(min=0)),
                           self.no_edge)
        pre = self.option_static(torch.cat([agent.index_select(0, batch.cand_agent), h.index_select(0, batch.cand_node),
                                            edge, batch.cand_x], dim=1))
        value = scatter(self.value_head(agent).squeeze(1), batch.agent_graph, dim=0, dim_size=batch.num_graphs,
                        reduce="sum")
        return Encoded(pre, value)

    def edge_embedding(self, batch: StateBatch) -> torch.Tensor:
        """``edge_in`` of every edge row. Only the last column (an agent on a support node) changes during an
        episode, so when decoding one large graph without gradients both embeddings of every row are kept
        and the step picks one per row (the edge MLP was about a tenth of a step at 1,000 nodes)."""
        attr = batch.edge_attr
        if self.training or torch.is_grad_enabled() or batch.num_graphs != 1 or attr.shape[0] < EDGE_CACHE_MIN_ROWS:
            return self.distinct_edge_embedding(batch)
        static = attr[:, :-1].contiguous()
        key = (hashlib.blake2b(static.cpu().numpy().tobytes(), digest_size=16).digest(), str(static.device),
               tuple(p._version for p in self.edge_in.parameters()))  # bumped by every in-place update
        both = self._edge_cache.get(key)
        if both is None:
            zeros, ones = static.new_zeros(len(static), 1), static.new_ones(len(static), 1)
            both = self.edge_in(torch.cat([torch.cat([static, zeros], 1), torch.cat([static, ones], 1)]))
            self._edge_cache = {key: both}  # one graph at a time: a decode's steps share it
        return torch.where(attr[:, -1:] > 0.5, both[len(static):], both[:len(static)])

    def distinct_edge_embedding(self, batch: StateBatch) -> torch.Tensor:
        """``edge_in`` of every edge row, run once per set of rows with equal attributes (``batch.edge_twin``: both
        directions of an edge, the four rows of a support pair): a third of the rows of a small dense graph."""
        twin = batch.edge_twin
        distinct = twin == torch.arange(len(twin), device=twin.device)
        if bool(distinct.all()):
            return self.edge_in(batch.edge_attr)
        position = torch.cumsum(distinct, 0) - 1  # of each distinct row among the distinct rows
        return self.edge_in(batch.edge_attr[distinct]).index_select(0, position[twin])

    def option_logits(self, batch: StateBatch, encoded: Encoded, chosen: torch.Tensor, who: torch.Tensor):
        """``(len(who), D)`` logits over the option slots of agents ``who`` given the ``chosen`` options
        (candidate rows, -1 = undecided) of their teammates."""
        dynamic, forced = dynamic_inputs(batch, chosen)
        slots = batch.slots[who]
        valid = slots >= 0
        # scored only where a slot holds an option: padding is over half the slots of a mixed-size batch
        options = slots[valid]
        z = encoded.pre.index_select(0, options) + self.option_dynamic(dynamic.index_select(0, options))
        scores = self.option_out(nn.functional.silu(z)).squeeze(-1)
        logits = encoded.pre.new_zeros(slots.shape).masked_scatter(valid, scores)
        idle = batch.cand_kind[slots.clamp(min=0)] != MOVE
        allowed = valid & ~(forced[who][:, None] & idle)
        return masked_logits(logits, allowed)

    @property
    def device(self) -> torch.device:
        """Where the parameters live: batches are moved there before the network runs."""
        return next(self.parameters()).device

    def forward(self, batch: StateBatch) -> torch.Tensor:
        """The team values ``(B,)``."""
        return self.encode(batch).value

    def config_dict(self) -> dict:
        return asdict(self.config)


def dynamic_inputs(batch: StateBatch, chosen: torch.Tensor):
    """Per option: covered by an earlier teammate's support / my node supports an earlier teammate's
    crossing / an earlier teammate at my node takes this move; per agent: forced to move.

    ``chosen`` holds each agent's option row, -1 if undecided."""
    device = batch.rank.device
    decided = chosen >= 0
    kind = torch.where(decided, batch.cand_kind[chosen.clamp(min=0)], -1)
    num_nodes = batch.x.shape[0]
    supporting = decided & (kind == SUPPORT)
    min_support = torch.full((num_nodes,), NO_RANK, dtype=torch.long, device=device)
    min_support = min_support.scatter_reduce(0, batch.agent_node[supporting], batch.rank[supporting], "amin")
    mover_rank = batch.rank[batch.cand_agent[batch.pair_cand]]
    pair_covered = (min_support[batch.pair_node] < mover_rank).to(batch.x.dtype)
    covered = torch.zeros(batch.cand_x.shape[0], dtype=batch.x.dtype, device=device)
    covered = covered.scatter_reduce(0, batch.pair_cand, pair_covered, "amax")
    is_chosen = torch.zeros(batch.cand_x.shape[0], dtype=torch.bool, device=device)
    is_chosen[chosen[decided]] = True
    crossing = is_chosen[batch.pair_cand]
    min_cross = torch.full((num_nodes,), NO_RANK, dtype=torch.long, device=device)
    min_cross = min_cross.scatter_reduce(0, batch.pair_node[crossing], mover_rank[crossing], "amin")
    needed_agent = min_cross[batch.agent_node] < batch.rank
    needed = ((batch.cand_kind == SUPPORT) & needed_agent[batch.cand_agent]).to(batch.x.dtype)
    # an earlier teammate at my node takes this same move: agents at one node move along one directed
    # edge row exactly when they take the same move
    moving = decided & (kind == MOVE)
    min_move = torch.full((batch.edge_attr.shape[0],), NO_RANK, dtype=torch.long, device=device)
    min_move = min_move.scatter_reduce(0, batch.cand_edge[chosen[moving]], batch.rank[moving], "amin")
    is_move = batch.cand_kind == MOVE
    follow = (is_move & (min_move[batch.cand_edge.clamp(min=0)] < batch.rank[batch.cand_agent])).to(batch.x.dtype)
    moved = (decided & (kind == MOVE) & ~batch.last).to(batch.x.dtype)
    team_moved = scatter(moved, batch.agent_graph, dim=0, dim_size=batch.num_graphs, reduce="max")
    has_move = scatter((batch.cand_kind == MOVE).to(batch.x.dtype), batch.cand_agent, dim=0,
                       dim_size=batch.rank.shape[0], reduce="max")
    forced = batch.last & (team_moved[batch.agent_graph] == 0) & (has_move > 0)
    return torch.stack([covered, needed, follow], dim=1), forced


def _rounds(batch: StateBatch) -> list[torch.Tensor]:
    """Agent masks of the decision rounds: layer by layer (see :func:`features._layers`), then the last agents."""
    rounds = []
    others = ~batch.last
    if bool(others.any()):
        for r in torch.unique(batch.layer[others]).tolist():
            rounds.append(others & (batch.layer == r))
    rounds.append(batch.last.clone())
    return rounds


def evaluate_actions(policy: GNNPolicy, batch: StateBatch, actions: torch.Tensor | None = None,
                     greedy: bool = False, generator: torch.Generator | None = None,
                     encoded: Encoded | None = None, deadline: float | None = None,
                     fixed: torch.Tensor | None = None):
    """Decode (greedy or sampled) or score given joint ``actions``: ``(actions, logprob, entropy, value)``.

    Actions are SPEC actions per agent (destination node, own node = stay, ``n`` = support);
    log-probabilities and entropies are summed over each team. ``encoded`` reuses an encoding of
    ``batch`` (e.g. one state's, repeated for several samples). Samples come from ``generator``: a
    ``torch.Generator`` (multinomial draws) or a ``numpy.random.Generator`` (Gumbel-max, as the numpy engine
    draws). When decoding, ``fixed`` holds the
    option row of every agent whose option is given (-1 where the policy decides): the deciding agents see
    the given ones as decided teammates, and the sums count only what the policy chose. Decoding raises
    :class:`~gnncoord.solvers.base.BudgetExceeded` between rounds once ``deadline`` (a
    ``time.perf_counter()`` value) has passed: a team of thousands takes hundreds of rounds a step.
    """
    if encoded is None:
        encoded = policy.encode(batch)
    num_agents = batch.rank.shape[0]
    if actions is not None:
        agent_logp, agent_entropy = agent_log_probs(policy, batch, actions, encoded)
    else:
        chosen = torch.full((num_agents,), -1, dtype=torch.long, device=batch.rank.device)
        if fixed is not None:
            chosen = fixed.to(chosen.device).clone()
        open_ = chosen < 0
        agent_logp = torch.zeros(num_agents, device=batch.rank.device)
        agent_entropy = torch.zeros(num_agents, device=batch.rank.device)
        for who in _rounds(batch):
            if fixed is not None:
                who = who & open_
                if not bool(who.any()):
                    continue
            if deadline is not None and time.perf_counter() > deadline:
                raise BudgetExceeded("policy decode: time budget exceeded within a step")
            logits = policy.option_logits(batch, encoded, chosen, who)
            logp = torch.log_softmax(logits, dim=1)
            if greedy:
                pick = logits.argmax(dim=1)
            elif isinstance(generator, np.random.Generator):
                # Gumbel-max with numpy's draws: the numpy engine draws the same noise in the same order, so both
                # engines sample alike (the greedy decode's cycle escapes, :mod:`.torch_decider`)
                noise = torch.from_numpy(generator.gumbel(size=tuple(logp.shape)).astype(np.float32))
                pick = (logp + noise.to(logp.device)).argmax(dim=1)
            else:
                # drawn on the generator's device (the CPU by default), so a seed gives one plan on any device
                probs = logp.exp()
                on = generator.device if generator is not None else probs.device
                pick = torch.multinomial(probs.to(on), 1, generator=generator).squeeze(1).to(probs.device)
            chosen[who] = batch.slots[who].gather(1, pick[:, None]).squeeze(1)
            agent_logp[who] = logp.gather(1, pick[:, None]).squeeze(1)
            agent_entropy[who] = -(logp.exp() * logp).sum(dim=1)
        actions = batch.cand_action[chosen]
    logprob = scatter(agent_logp, batch.agent_graph, dim=0, dim_size=batch.num_graphs, reduce="sum")
    entropy = scatter(agent_entropy, batch.agent_graph, dim=0, dim_size=batch.num_graphs, reduce="sum")
    return actions, logprob, entropy, encoded.value


def agent_log_probs(policy: GNNPolicy, batch: StateBatch, actions: torch.Tensor,
                    encoded: Encoded | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Per agent, the log-probability of its SPEC action in ``actions`` and the entropy of its options, each
    agent seeing its earlier teammates' given actions as their decisions (the factors of the team's
    log-probability); an action an agent does not have is a ``ValueError``."""
    if encoded is None:
        encoded = policy.encode(batch)
    chosen_slot = _slot_of(batch, actions)
    chosen = batch.slots.gather(1, chosen_slot[:, None]).squeeze(1)
    logits = policy.option_logits(batch, encoded, chosen, torch.ones(batch.rank.shape[0], dtype=torch.bool,
                                                                     device=chosen.device))
    logp = torch.log_softmax(logits, dim=1)
    return logp.gather(1, chosen_slot[:, None]).squeeze(1), -(logp.exp() * logp).sum(dim=1)


def repeat_encoding(encoded: Encoded, times: int) -> Encoded:
    """The encoding of ``concat_batches([batch] * times)`` from that of ``batch``, without re-encoding."""
    return Encoded(encoded.pre.repeat(times, 1), encoded.value.repeat(times))


def option_rows(batch: StateBatch, actions: torch.Tensor) -> torch.Tensor:
    """The option row (candidate index) of each agent's SPEC action."""
    return batch.slots.gather(1, _slot_of(batch, actions)[:, None]).squeeze(1)


def _slot_of(batch: StateBatch, actions: torch.Tensor) -> torch.Tensor:
    """The option slot of each agent's SPEC action; an action the agent does not have is an error."""
    table = torch.where(batch.slots >= 0, batch.cand_action[batch.slots.clamp(min=0)], -1)
    match = table == actions[:, None]
    if not bool(match.any(dim=1).all()):
        bad = int((~match.any(dim=1)).nonzero()[0])
        raise ValueError(f"agent row {bad}: action {int(actions[bad])} is not one of its options")
    return match.to(torch.int8).argmax(dim=1)
