"""What both PPO trainers (GNN and MLP) share: hyperparameters, GAE, the clipped surrogate, value and entropy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn


@dataclass
class PPOHyperparameters:
    """The clipped-PPO knobs both trainers share (CleanRL's names and defaults)."""

    gamma: float = 0.99
    """Discount factor (SPEC's 0.95 makes 'stay forever' optimal on long instances; see README)."""
    gae_lambda: float = 0.95
    """Lambda of generalised advantage estimation."""
    num_minibatches: int = 4
    """Minibatches per epoch."""
    update_epochs: int = 4
    """Passes over each rollout batch."""
    norm_adv: bool = True
    """Normalise advantages per minibatch."""
    clip_coef: float = 0.2
    """PPO's surrogate clipping coefficient (also clips the value update when ``clip_vloss``)."""
    clip_vloss: bool = True
    """Clipped value loss, as in the PPO paper's implementation."""
    ent_coef: float = 0.01
    """Weight of the entropy bonus (entropy over valid actions only)."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    target_kl: float | None = None
    """Stop an update's epochs early once the approximate KL exceeds this; None = never."""


def generalised_advantages(rewards: torch.Tensor, values: torch.Tensor, next_value: torch.Tensor,
                           ended: torch.Tensor, gamma: float, gae_lambda: float) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE over a ``(T, E)`` rollout: ``(advantages, returns)``.

    ``ended[t]`` is 1 where the episode ended at step ``t`` (the slot restarted, so step ``t`` does not
    bootstrap from ``t + 1``); ``next_value`` is the value of the state after the rollout.
    """
    T = len(rewards)
    advantages = torch.zeros_like(rewards)
    last_gae = torch.zeros_like(next_value)
    for t in reversed(range(T)):
        following = next_value if t == T - 1 else values[t + 1]
        not_done = 1.0 - ended[t]
        delta = rewards[t] + gamma * following * not_done - values[t]
        last_gae = delta + gamma * gae_lambda * not_done * last_gae
        advantages[t] = last_gae
    return advantages, advantages + values


def clipped_ppo_loss(new_logprob: torch.Tensor, old_logprob: torch.Tensor, advantages: torch.Tensor,
                     new_value: torch.Tensor, old_value: torch.Tensor, returns: torch.Tensor, entropy: torch.Tensor,
                     args) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """``loss = pg - ent_coef * entropy + vf_coef * value`` with PPO2's clipping, and diagnostics.

    ``args`` supplies ``clip_coef``, ``clip_vloss``, ``norm_adv``, ``ent_coef`` and ``vf_coef``.
    """
    log_ratio = new_logprob - old_logprob
    ratio = log_ratio.exp()
    with torch.no_grad():
        old_approx_kl = (-log_ratio).mean()
        approx_kl = ((ratio - 1) - log_ratio).mean()  # the low-variance k3 estimator
        clipfrac = ((ratio - 1.0).abs() > args.clip_coef).float().mean()
    if args.norm_adv and len(advantages) > 1:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    pg_loss = torch.max(-advantages * ratio,
                        -advantages * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)).mean()
    if args.clip_vloss:
        v_clipped = old_value + torch.clamp(new_value - old_value, -args.clip_coef, args.clip_coef)
        v_loss = 0.5 * torch.max((new_value - returns) ** 2, (v_clipped - returns) ** 2).mean()
    else:
        v_loss = 0.5 * ((new_value - returns) ** 2).mean()
    entropy_loss = entropy.mean()
    loss = pg_loss - args.ent_coef * entropy_loss + args.vf_coef * v_loss
    return loss, {"pg": pg_loss, "v": v_loss, "entropy": entropy_loss, "kl": approx_kl, "old_kl": old_approx_kl,
                  "clipfrac": clipfrac}


def explained_variance(values: np.ndarray, returns: np.ndarray) -> float:
    """``1 - Var(returns - values) / Var(returns)``; NaN when the returns do not vary."""
    var_y = np.var(returns)
    return float("nan") if var_y == 0 else float(1 - np.var(returns - values) / var_y)


def gradient_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, parameters, max_grad_norm: float) -> None:
    """One optimiser step on ``loss`` with the gradient norm clipped to ``max_grad_norm``."""
    optimizer.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(parameters, max_grad_norm)
    optimizer.step()
