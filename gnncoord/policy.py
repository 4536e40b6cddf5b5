"""The size-generalising GNN actor-critic: message passing over agent copies, pointer-style action heads.

No parameter depends on the number of nodes or agents: node and edge encoders are shared, each
move is scored from (agent, destination, edge) embeddings, stay and support from the agent's own
embedding, and the value is a sum of per-agent terms (team cost is a sum over agents).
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
        self.move_head = mlp(4 * h, h, 1)
        self.stay_head = mlp(2 * h, h, 1)
        self.support_head = mlp(2 * h, h, 1)
        self.value_head = mlp(2 * h, h, 1)

    def forward(self, batch: AgentBatch):
        h = self.node_in(batch.x)
        e = self.edge_in(batch.edge_attr)
        for conv, norm in zip(self.convs, self.norms):
            h = norm(h + conv(h, batch.edge_index, e))
        num_agents = batch.self_node.shape[0]
        me = h[batch.self_node]
        context = scatter(h, batch.copy_of_node, dim=0, dim_size=num_agents, reduce="mean")
        agent = torch.cat([me, context], dim=1)

        dest = batch.edge_index[1, batch.cand_edge]
        move = self.move_head(torch.cat([agent[batch.cand_agent], h[dest], e[batch.cand_edge]], dim=1))
        logits = torch.full((num_agents, batch.num_actions), MASKED_LOGIT, dtype=h.dtype, device=h.device)
        rows = torch.arange(num_agents, device=h.device)
        logits[batch.cand_agent, batch.cand_action] = move.squeeze(1)
        logits[rows, batch.stay_action] = self.stay_head(agent).squeeze(1)
        logits[rows, batch.support_action] = self.support_head(agent).squeeze(1)
        value = scatter(self.value_head(agent).squeeze(1), batch.graph_of_agent, dim=0,
                        dim_size=batch.num_graphs, reduce="sum")
        return logits, value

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
    """Sample (or score given) actions; returns per-graph ``(actions, logprob, entropy, value)``.

    Log-probabilities and entropies are summed over a team's agents; entropy counts valid actions only.
    """
    logits, value = policy(batch)
    dist = masked_distribution(logits, mask)
    if actions is None:
        if greedy:
            actions = dist.probs.argmax(dim=1)
        else:
            actions = torch.multinomial(dist.probs, 1, generator=generator).squeeze(1)
    logprob = scatter(dist.log_prob(actions), batch.graph_of_agent, dim=0, dim_size=batch.num_graphs, reduce="sum")
    entropy = scatter(dist.entropy(), batch.graph_of_agent, dim=0, dim_size=batch.num_graphs, reduce="sum")
    return actions, logprob, entropy, value
