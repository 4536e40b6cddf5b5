"""PPO rollouts on local worker processes: each steps a shard of the environments with its own copy of the policy.

The learner broadcasts its weights at every iteration; worker ``w`` keeps its shard of ``num_envs``
environments (and their open episodes) across iterations, samples its actions with a generator seeded
from the learner's NumPy RNG for that iteration, and sends its part of the rollout back. The parts are
merged in worker order into one :class:`~gnncoord.training.rollout.Rollout` (each step's state batches
concatenated), so the update is the one-process update. The learner's RNG drives every seed, so a run
repeats exactly for a given ``rollout_workers``, and resumes as the one-process run does (the
environments are re-seeded after an interruption, the interrupted iteration is lost). A different
worker count gives different episodes: the environments' seeds depend on it.

Messages are pickled to bytes (tensors by value): torch's shared-memory reductions would open one file
descriptor per tensor of every stored state batch.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import pickle
import traceback

import numpy as np
import torch

from ..policy.features import concat_batches
from ..policy.network import GNNPolicy
from .cost_signal import CostSignal
from .rollout import collect_rollout, make_env


class RolloutWorkerError(RuntimeError):
    """A rollout worker failed or died; the message carries its traceback."""


def shard_sizes(num_envs: int, workers: int) -> list[int]:
    """``num_envs`` split over ``workers`` as evenly as possible (the first shards one larger)."""
    if not 1 <= workers <= num_envs:
        raise ValueError(f"rollout_workers must be between 1 and num_envs ({num_envs}), got {workers}")
    return [len(part) for part in np.array_split(np.arange(num_envs), workers)]


def _worker_main(conn, policy_config, torch_threads: int) -> None:
    """A worker's loop: ``env`` (a new shard of environments), ``collect`` (a rollout part), ``close``."""
    torch.set_num_threads(torch_threads)
    policy = GNNPolicy(policy_config)
    env = signal = args = episode_return = None
    while True:
        try:
            command, payload = pickle.loads(conn.recv_bytes())
        except EOFError:  # the learner is gone
            return
        try:
            if command == "close":
                return
            if command == "env":
                args, seed = payload
                env = make_env(args, seed)
                signal = CostSignal(args.truncation) if args.objective == "cost" else None
                episode_return = np.zeros(args.num_envs)
                reply = None
            elif command == "collect":
                weights, sample_seed = payload
                policy.load_state_dict(weights)
                generator = torch.Generator().manual_seed(sample_seed)
                reply = collect_rollout(policy, env, args, signal, episode_return, generator, torch.device("cpu"))
            else:
                raise ValueError(f"unknown command {command!r}")
            conn.send_bytes(pickle.dumps(("ok", reply)))
        except Exception:  # noqa: BLE001  (sent to the learner, which raises it)
            conn.send_bytes(pickle.dumps(("error", traceback.format_exc())))


class RolloutWorkers:
    """``workers`` local processes, each stepping a shard of the run's environments (module docstring)."""

    def __init__(self, policy: GNNPolicy, num_envs: int, workers: int, torch_threads: int = 1):
        self.sizes = shard_sizes(num_envs, workers)
        context = multiprocessing.get_context("spawn")
        self.conns, self.processes = [], []
        for _ in self.sizes:
            here, there = context.Pipe()
            process = context.Process(target=_worker_main, args=(there, policy.config, torch_threads), daemon=True)
            process.start()
            there.close()
            self.conns.append(here)
            self.processes.append(process)

    def _ask(self, messages: list) -> list:
        for w, (conn, message) in enumerate(zip(self.conns, messages)):
            try:
                conn.send_bytes(pickle.dumps(message))
            except (BrokenPipeError, ConnectionError, OSError):
                raise self._lost(w) from None
        replies = []
        for w, conn in enumerate(self.conns):
            try:
                status, reply = pickle.loads(conn.recv_bytes())
            except (EOFError, ConnectionError, OSError):
                raise self._lost(w) from None
            if status != "ok":
                raise RolloutWorkerError(f"rollout worker {w} failed:\n{reply}")
            replies.append(reply)
        return replies

    def _lost(self, w: int) -> RolloutWorkerError:
        self.processes[w].join(timeout=1)
        return RolloutWorkerError(f"rollout worker {w} died (exit code {self.processes[w].exitcode})")

    def reset(self, args, rng: np.random.Generator) -> None:
        """New environments for ``args``'s distribution (a new stage), one seed per shard from ``rng``."""
        self._ask([("env", (dataclasses.replace(args, num_envs=size), int(rng.integers(2**31))))
                   for size in self.sizes])

    def collect(self, policy: GNNPolicy, rng: np.random.Generator):
        """One rollout of every shard with ``policy``'s current weights, merged in worker order."""
        weights = {k: v.detach().cpu() for k, v in policy.state_dict().items()}
        parts = self._ask([("collect", (weights, int(rng.integers(2**63)))) for _ in self.sizes])
        return merge_rollouts(parts)

    def close(self) -> None:
        for conn in self.conns:
            try:
                conn.send_bytes(pickle.dumps(("close", None)))
            except (BrokenPipeError, OSError):
                pass
        for process in self.processes:
            process.join(timeout=10)
            if process.is_alive():
                process.kill()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def merge_rollouts(parts: list):
    """The rollout of the environments of ``parts`` side by side, in order (each step's batches concatenated)."""
    first = parts[0]
    if len(parts) == 1:
        return first
    cat = lambda name, dim: torch.cat([getattr(p, name) for p in parts], dim=dim)  # noqa: E731
    return dataclasses.replace(
        first,
        batches=[concat_batches([p.batches[t] for p in parts]) for t in range(len(first.batches))],
        actions=[torch.cat([p.actions[t] for p in parts]) for t in range(len(first.actions))],
        logprobs=cat("logprobs", 1), values=cat("values", 1), rewards=cat("rewards", 1), dones=cat("dones", 1),
        next_value=cat("next_value", 0),
        episode_returns=[r for p in parts for r in p.episode_returns],
        episode_costs=[c for p in parts for c in p.episode_costs],
        episode_success=[s for p in parts for s in p.episode_success])


__all__ = ["RolloutWorkers", "RolloutWorkerError", "merge_rollouts", "shard_sizes"]
