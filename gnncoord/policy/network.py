"""The size-generalising GNN actor-critic: message passing over agent copies, pointer-style action heads.

No parameter depends on the number of nodes or agents: node and edge encoders are shared, each
move is scored from (agent, destination, edge) embeddings, stay and support from the agent's own
embedding, and the value is a sum of per-agent terms (team cost is a sum over agents).

Agents decide one after another (in team order) from one shared encoding: each sees an embedding of
its earlier teammates' choices and, per candidate move, whether an earlier teammate's support covers
it. Independent per-agent heads cannot coordinate two identical agents: greedily both would support
(or both cross) and a team could wait forever; measured in docs/training.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch_geometric.nn import GATv2Conv, GINEConv, TransformerConv
from torch_geometric.utils import scatter

from .features import EDGE_DIM, NODE_DIM, AgentBatch

#: Logit of a forbidden action: exp() of it is exactly 0 in float32, and 0 * it stays finite.
MASKED_LOGIT = -1e9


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


def mlp(*sizes: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


class GNNPolicy(nn.Module):
    """Actor-critic over an :class:`AgentBatch`: ``(logits (K, A), value (B,))``."""

    def __init__(self, config: PolicyConfig = PolicyConfig()):
        super().__init__()
        self.config = config
        h = config.hidden
        self.node_in = mlp(NODE_DIM, h, h)
        self.edge_in = mlp(EDGE_DIM, h, h)
        self.convs = nn.ModuleList()
        self.norms = nn.ModuleList()
        for _ in range(config.layers):
            if config.conv == "gine":
                conv = GINEConv(mlp(h, h, h), edge_dim=h)
            elif config.conv == "gatv2":
                conv = GATv2Conv(h, h // config.heads, heads=config.heads, edge_dim=h)
            elif config.conv == "transformer":
                conv = TransformerConv(h, h // config.heads, heads=config.heads, edge_dim=h)
            else:
                raise ValueError(f"unknown conv {config.conv!r}: choose gine, gatv2 or transformer")
            self.convs.append(conv)
            # LayerNorm per node keeps activations independent of graph size (no batch statistics).
            self.norms.append(nn.LayerNorm(h))
        # Agents decide in team order; each sees a summary of its earlier teammates' choices, and every
        # candidate move knows whether an earlier teammate's support already covers its edge.
        self.choice_embed = mlp(3 + h, h, h)
        self.move_head = mlp(5 * h + 2, h, 1)
        self.stay_head = mlp(3 * h + 1, h, 1)
        self.support_head = mlp(3 * h + 1, h, 1)
        self.value_head = mlp(2 * h, h, 1)

    def encode(self, batch: AgentBatch):
        """Node embeddings, edge embeddings, per-agent embeddings and the team values."""
        h = self.node_in(batch.x)
        e = self.edge_in(batch.edge_attr)
        for conv, norm in zip(self.convs, self.norms):
            h = norm(h + conv(h, batch.edge_index, e))
        num_agents = batch.self_node.shape[0]
        me = h[batch.self_node]
        context = scatter(h, batch.copy_of_node, dim=0, dim_size=num_agents, reduce="mean")
        agent = torch.cat([me, context], dim=1)
        value = scatter(self.value_head(agent).squeeze(1), batch.graph_of_agent, dim=0,
                        dim_size=batch.num_graphs, reduce="sum")
        return h, e, agent, value

    def action_logits(self, batch: AgentBatch, encoded, actions: torch.Tensor, decided: torch.Tensor):
        """``(K, A)`` logits of every agent given the actions of the ``decided`` teammates before it."""
        h, e, agent, _ = encoded
        num_agents = agent.shape[0]
        is_stay = actions == batch.stay_action
        is_support = actions == batch.support_action
        kind = torch.stack([is_stay, is_support, ~(is_stay | is_support)], dim=1).to(h.dtype)
        dest = torch.where(is_stay | is_support, batch.self_node, batch.self_node - batch.stay_action + actions)
        choice = self.choice_embed(torch.cat([kind, h[dest]], dim=1)) * decided[:, None].to(h.dtype)
        mates_before = scatter(choice[batch.mate_src], batch.mate_dst, dim=0, dim_size=num_agents, reduce="sum")
        supporting = (is_support & decided)[batch.mate_src].to(h.dtype)
        support_at = scatter(supporting, batch.mate_node, dim=0, dim_size=h.shape[0], reduce="max")
        covered = scatter(support_at[batch.pair_node], batch.pair_cand, dim=0,
                          dim_size=batch.cand_edge.shape[0], reduce="max")
        full = torch.cat([agent, mates_before, batch.last[:, None].to(h.dtype)], dim=1)
        dest_node = batch.edge_index[1, batch.cand_edge]
        move = self.move_head(torch.cat([full[batch.cand_agent], h[dest_node], e[batch.cand_edge],
                                         covered[:, None]], dim=1))
        logits = torch.full((num_agents, batch.num_actions), MASKED_LOGIT, dtype=h.dtype, device=h.device)
        rows = torch.arange(num_agents, device=h.device)
        logits[batch.cand_agent, batch.cand_action] = move.squeeze(1)
        idle = self.stay_head(full).squeeze(1), self.support_head(full).squeeze(1)
        # A joint step in which nobody moves leaves the state as it is at a cost >= 0: never useful. The
        # last agent to decide must therefore move when every earlier teammate stayed or supported.
        moved_before = scatter((~(is_stay | is_support) & decided)[batch.mate_src].to(h.dtype), batch.mate_dst,
                               dim=0, dim_size=num_agents, reduce="max")
        forced = batch.last & (moved_before == 0) & (batch.cand_agent.bincount(minlength=num_agents) > 0)
        logits[rows, batch.stay_action] = torch.where(forced, torch.full_like(idle[0], MASKED_LOGIT), idle[0])
        logits[rows, batch.support_action] = torch.where(forced, torch.full_like(idle[1], MASKED_LOGIT), idle[1])
        return logits

    def forward(self, batch: AgentBatch, actions: torch.Tensor | None = None):
        """Teacher-forced logits for given joint ``actions`` (default: everyone stays) and values."""
        encoded = self.encode(batch)
        if actions is None:
            actions = batch.stay_action
        decided = torch.ones_like(actions, dtype=torch.bool)
        return self.action_logits(batch, encoded, actions, decided), encoded[3]

    def config_dict(self) -> dict:
        return asdict(self.config)


def masked_distribution(logits: torch.Tensor, mask: torch.Tensor) -> torch.distributions.Categorical:
    """Per-agent categorical over allowed actions only (``mask`` True = allowed)."""
    return torch.distributions.Categorical(logits=torch.where(mask, logits, torch.full_like(logits, MASKED_LOGIT)))


def action_mask(batch: AgentBatch) -> torch.Tensor:
    """``(K, A)`` bool: the actions the featuriser listed (neighbours, stay, support)."""
    num_agents = batch.self_node.shape[0]
    mask = torch.zeros((num_agents, batch.num_actions), dtype=torch.bool)
    mask[batch.cand_agent, batch.cand_action] = True
    rows = torch.arange(num_agents)
    mask[rows, batch.stay_action] = True
    mask[rows, batch.support_action] = True
    return mask


def evaluate_actions(policy: GNNPolicy, batch: AgentBatch, mask: torch.Tensor, actions: torch.Tensor | None = None,
                     greedy: bool = False, generator: torch.Generator | None = None):
    """Sample (or score given) joint actions; returns ``(actions, logprob, entropy, value)`` per team.

    Agents decide one after another in team order, each conditioned on its earlier teammates' choices;
    log-probabilities and entropies are summed over a team, entropies over valid actions only.
    """
    encoded = policy.encode(batch)
    if actions is None:
        actions = batch.stay_action.clone()
        for r in range(int(batch.rank.max()) + 1 if len(batch.rank) else 0):
            logits = policy.action_logits(batch, encoded, actions, batch.rank < r)
            now = batch.rank == r
            dist = masked_distribution(logits[now], mask[now])
            if greedy:
                chosen = dist.probs.argmax(dim=1)
            else:
                chosen = torch.multinomial(dist.probs, 1, generator=generator).squeeze(1)
            actions = actions.clone()
            actions[now] = chosen
    logits = policy.action_logits(batch, encoded, actions, torch.ones_like(actions, dtype=torch.bool))
    dist = masked_distribution(logits, mask)
    logprob = scatter(dist.log_prob(actions), batch.graph_of_agent, dim=0, dim_size=batch.num_graphs, reduce="sum")
    entropy = scatter(dist.entropy(), batch.graph_of_agent, dim=0, dim_size=batch.num_graphs, reduce="sum")
    return actions, logprob, entropy, encoded[3]
