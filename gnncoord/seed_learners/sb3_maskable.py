"""The seed's own library as a baseline: sb3-contrib ``MaskablePPO`` with a 128x128 MLP on ``TeamCoordEnv``.

The seed trains its general policy with sb3-contrib's ``MaskablePPO`` on flat observations. This is
that recipe on the project's environment, by default in ``full`` observation mode (one-hot positions and goals,
ADJ, SUP, the support cost), with the environment's own boolean masks, SPEC's reward, and a new EG
from ``instances`` (or the seed's distribution) at every reset. Beside ``ppo_mlp`` (the CleanRL-style
learner), a gap between the two is a library or recipe difference, not a model difference.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

from ..dynamics import replay
from ..envs import TeamCoordEnv
from ..instance import Instance
from ..seed_distribution import training_pool


@dataclass
class Args:
    """One training run of the sb3 baseline."""

    num_nodes: int = 5
    """EG size (the seed's 5 or 10)."""
    num_agents: int = 2
    """Team size (the seed's 2)."""
    total_timesteps: int = 200_000
    """Environment steps to train for (the run also stops at ``time_limit``)."""
    time_limit: float | None = None
    """Wall-clock seconds of training, or None."""
    seed: int = 0
    """Seeds the policy, the environment's draws and the 10-node training pool."""
    train_pool: int = 20_000
    """Sampled distributions (no enumeration): instances drawn once for training, from ``seed``'s stream."""
    n_steps: int = 2048
    """Rollout length per update (sb3's default)."""
    batch_size: int = 64
    """Minibatch size (sb3's default)."""
    learning_rate: float = 3e-4
    """Adam step size (sb3's default)."""
    ent_coef: float = 0.0
    """Entropy bonus (sb3's default 0; one of the hypotheses)."""
    hidden: int = 128
    """Width of the two hidden layers of the actor and the critic (the seed's 128x128)."""
    observation: str = "full"
    """``TeamCoordEnv`` observation mode: the seed's ``full``, or ``edges`` / ``local`` (:mod:`gnncoord.envs.team_coord`)."""
    log_dir: str | None = None
    """TensorBoard folder (sb3's own tags: ``rollout/``, ``train/``), or None."""


def training_instances(args: Args) -> list[Instance]:
    """The seed's distribution at ``num_nodes`` (:func:`gnncoord.seed_distribution.training_pool`)."""

    return training_pool(args.num_nodes, args.num_agents, args.seed, args.train_pool)


def stop_at(deadline: float):
    """An sb3 callback that ends training at a wall-clock deadline (``time.perf_counter`` seconds)."""
    # imported on use: torch loads only on learned paths
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAtDeadline(BaseCallback):
        def _on_step(self) -> bool:
            return time.perf_counter() < deadline

    return StopAtDeadline()


def train(args: Args, instances: list[Instance] | None = None):
    """``(model, stats)``: a ``MaskablePPO`` trained on ``instances`` (default :func:`training_instances`)."""
    # imported on use: torch loads only on learned paths
    import torch
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.monitor import Monitor

    if args.observation not in ("full", "edges", "local"):
        # the flat MLP needs one fixed-size vector per state
        raise ValueError(f"observation must be full, edges or local, got {args.observation!r}")
    torch.manual_seed(args.seed)
    pool = instances if instances is not None else training_instances(args)
    # Monitor: sb3 logs episode returns, lengths and rollout/success_rate (the env's is_success) from it
    env = Monitor(TeamCoordEnv(observation=args.observation, instances=pool), info_keywords=("is_success",))
    env.reset(seed=args.seed)
    model = MaskablePPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size,
                        learning_rate=args.learning_rate, ent_coef=args.ent_coef, seed=args.seed, verbose=0,
                        policy_kwargs={"net_arch": {"pi": [args.hidden] * 2, "vf": [args.hidden] * 2}},
                        tensorboard_log=args.log_dir, device="cpu")
    started = time.perf_counter()
    callback = stop_at(started + args.time_limit) if args.time_limit else None
    model.learn(total_timesteps=args.total_timesteps, callback=callback, progress_bar=False)
    return model, {"train_time_s": time.perf_counter() - started, "global_step": int(model.num_timesteps),
                   "train_instances": len(pool), "args": asdict(args)}


def greedy_plan(model, inst: Instance, max_steps: int | None = None,
                observation: str = "full") -> tuple[list, bool]:
    """The deterministic (masked argmax) rollout on ``inst``: ``(plan, reached the goals)``.

    ``observation`` must be the mode the model was trained with (its input size depends on it).
    """
    env = TeamCoordEnv(inst, observation, max_steps=max_steps)
    obs, _ = env.reset(seed=0)
    plan, done, truncated = [], False, False
    while not (done or truncated):
        action, _ = model.predict(obs, action_masks=env.action_masks(), deterministic=True)
        plan.append([int(a) for a in action])
        obs, _, done, truncated, _ = env.step(action)
    return plan, bool(done)


def greedy_cost(model, inst: Instance, observation: str = "full") -> float | None:
    """The replayed cost of :func:`greedy_plan`, or None if the rollout never reached the goals."""
    plan, reached = greedy_plan(model, inst, observation=observation)
    return replay(inst, plan).cost if reached else None
