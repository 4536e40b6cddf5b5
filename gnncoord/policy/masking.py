"""Boolean action masks (True = allowed) applied to logits, shared by the GNN policy and the seed's MLP."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # annotations only: the numpy engine reads MASKED_LOGIT without torch
    import torch

#: Logit of a forbidden option: exp() of it is exactly 0 in float32, and 0 * it stays finite.
MASKED_LOGIT = -1e9


def masked_logits(logits: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """``logits`` where ``allowed``, :data:`MASKED_LOGIT` elsewhere."""
    return logits.where(allowed, MASKED_LOGIT)
