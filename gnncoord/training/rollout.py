"""PPO's experience: the training environments stepped with the sampling policy into one rollout.

``Args`` is :class:`gnncoord.training.ppo.Args` (only its fields are read here, so the rollout workers of
:mod:`.rollout_workers` need nothing of the learner).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from ..envs import BatchedTeamCoordEnv
from ..policy.features import build_batch
from ..policy.network import GNNPolicy, evaluate_actions
from ..reward import RewardConfig
from .cost_signal import CostSignal


def generator_options(args) -> dict:
    """The training distribution as env sampler options (a tuple = range, a list = choices; with ``args.mix``,
    one ``mixture`` of ``(share, options)``)."""
    if args.mix:
        return {"mixture": [(share, generator_options(part)) for share, part in args.mixed_distributions()]}
    options = {key: (list(value) if isinstance(value, list) else value)
               for key, value in args.generator_options.items()}
    return {"num_nodes": (args.min_nodes, args.max_nodes), "num_agents": (args.min_agents, args.max_agents),
            "density": list(args.densities), **options}


def make_env(args, seed: int) -> BatchedTeamCoordEnv:
    env = BatchedTeamCoordEnv(args.num_envs, seed=seed, reward=RewardConfig(goal_bonus=args.goal_bonus, gamma=args.gamma),
                              **generator_options(args))
    env.reset()
    return env


def team_positions(env: BatchedTeamCoordEnv) -> list[np.ndarray]:
    return [env.positions[b, : env.num_agents[b]] for b in range(env.num_envs)]


def to_env_actions(env: BatchedTeamCoordEnv, actions: torch.Tensor) -> np.ndarray:
    """Per-agent actions (agent copies in batch order) into the env's ``(B, A)`` array."""
    out = np.zeros(env.positions.shape, dtype=np.int64)
    rows = np.repeat(np.arange(env.num_envs), env.num_agents)
    cols = np.concatenate([np.arange(k) for k in env.num_agents])
    out[rows, cols] = actions.numpy()
    return out


@torch.no_grad()
def final_values(policy: GNNPolicy, instances: list, final_positions: np.ndarray, truncated: np.ndarray,
                 device) -> np.ndarray:
    """The critic's value of each truncated slot's last state (0 elsewhere): the bootstrap at a time limit."""
    rows = np.flatnonzero(truncated)
    batch = build_batch([instances[b] for b in rows],
                        [final_positions[b, : instances[b].num_agents] for b in rows],
                        node_features=policy.config.node_features)
    out = np.zeros(len(instances))
    out[rows] = policy(batch.to(device)).cpu().numpy()
    return out


@dataclass
class Rollout:
    """One rollout of ``num_steps`` x ``num_envs``: the state batches, the actions taken, their
    log-probabilities and values, the training signal's rewards, where episodes ended, and the
    episodes that finished in it."""

    batches: list
    actions: list
    logprobs: torch.Tensor
    values: torch.Tensor
    rewards: torch.Tensor
    dones: torch.Tensor
    next_value: torch.Tensor
    episode_returns: list = field(default_factory=list)
    episode_costs: list = field(default_factory=list)
    episode_success: list = field(default_factory=list)


def collect_rollout(policy: GNNPolicy, env: BatchedTeamCoordEnv, args, signal: CostSignal | None,
                    episode_return: np.ndarray, generator: torch.Generator, device) -> Rollout:
    """Step every env ``num_steps`` times with sampled actions (``episode_return`` carries the open
    episodes' returns across rollouts)."""
    shape = (args.num_steps, args.num_envs)
    out = Rollout([], [], torch.zeros(shape), torch.zeros(shape), torch.zeros(shape), torch.zeros(shape),
                  torch.zeros(args.num_envs))
    policy.eval()
    for t in range(args.num_steps):
        batch = build_batch(env.instances, team_positions(env), node_features=policy.config.node_features)
        with torch.no_grad():
            action, logprob, _, value = evaluate_actions(policy, batch.to(device), generator=generator)
        out.batches.append(batch)
        out.actions.append(action.cpu())
        out.logprobs[t], out.values[t] = logprob.cpu(), value.cpu()
        instances, before = list(env.instances), env.positions.copy()
        _, reward, terminated, truncated, info = env.step(to_env_actions(env, action.cpu()))
        completion = np.zeros(args.num_envs)
        if signal is not None:
            reward, completion = signal.step_rewards(instances, before, info["final_positions"],
                                                     info["team_cost"], terminated, truncated)
            if args.truncation == "bootstrap" and truncated.any():
                reward = reward + final_values(policy, instances, info["final_positions"], truncated, device)
        out.rewards[t] = torch.from_numpy(reward.astype(np.float32))
        done = terminated | truncated
        out.dones[t] = torch.from_numpy(done.astype(np.float32))
        episode_return += reward
        for b in np.flatnonzero(done):
            out.episode_returns.append(episode_return[b])
            out.episode_costs.append(info["episode_team_cost"][b] + completion[b])
            out.episode_success.append(bool(terminated[b]))
            episode_return[b] = 0.0
    with torch.no_grad():
        out.next_value = policy(build_batch(env.instances, team_positions(env),
                                            node_features=policy.config.node_features).to(device)).cpu()
    return out


class InProcessRollouts:
    """The environments stepped in this process (``rollout_workers`` 1), with the run's sampling generator."""

    def __init__(self, generator: torch.Generator, device):
        self.generator, self.device = generator, device
        self.env = self.args = self.signal = self.episode_return = None

    def reset(self, args, rng: np.random.Generator) -> None:
        """New environments for ``args``'s distribution (a new stage), seeded from ``rng``."""
        self.args, self.env = args, make_env(args, seed=int(rng.integers(2**31)))
        self.signal = CostSignal(args.truncation) if args.objective == "cost" else None
        self.episode_return = np.zeros(args.num_envs)  # the training signal's return (the env's is SPEC's reward)

    def collect(self, policy: GNNPolicy, rng: np.random.Generator) -> Rollout:
        """One rollout; ``rng`` is not drawn from (the run's own generator samples, as before workers existed)."""
        return collect_rollout(policy, self.env, self.args, self.signal, self.episode_return, self.generator,
                               self.device)

    def close(self) -> None:
        pass


__all__ = ["Rollout", "InProcessRollouts", "collect_rollout", "make_env", "generator_options", "final_values",
           "team_positions", "to_env_actions"]
