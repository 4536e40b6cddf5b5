"""Boolean action masks (True = allowed) applied to logits, shared by the GNN policy and the seed's MLP."""

from __future__ import annotations

import torch

#: Logit of a forbidden option: exp() of it is exactly 0 in float32, and 0 * it stays finite.
MASKED_LOGIT = -1e9


def masked_logits(logits: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """``logits`` where ``allowed``, :data:`MASKED_LOGIT` elsewhere."""
    return torch.where(allowed, logits, torch.full_like(logits, MASKED_LOGIT))
