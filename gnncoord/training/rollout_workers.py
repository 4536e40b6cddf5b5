"""PPO rollouts on worker processes or Ray actors: each steps a shard of the environments with its own policy copy.

The learner broadcasts its weights at every iteration; worker ``w`` keeps its shard of ``num_envs``
environments (and their open episodes) across iterations, samples its actions with a generator seeded
from the learner's NumPy RNG for that iteration, and sends its part of the rollout back. The parts are
merged in worker order into one :class:`~gnncoord.training.rollout.Rollout` (each step's state batches
concatenated), so the update is the one-process update. The learner's RNG drives every seed, so a run
repeats exactly for a given ``rollout_workers``, and resumes as the one-process run does (the
environments are re-seeded after an interruption, the interrupted iteration is lost). A different
worker count gives different episodes: the environments' seeds depend on it.

With ``Args.async_rollouts`` the learner starts the next rollout (:meth:`_Shards.start_collect`, the
weights copied then) before it updates on the one it has just received (:meth:`_Shards.finish_collect`), so the
workers step while the learner updates: each rollout comes from the weights one update old.

Messages are pickled to bytes (tensors by value): torch's shared-memory reductions would open one file
descriptor per tensor of every stored state batch.

:class:`RolloutWorkers` runs the shards on local processes; :class:`RayRolloutWorkers` runs the same shards
as Ray actors (``--rollout-ray ADDRESS``, ``local`` for a Ray instance started here), on any machine of the
cluster. Both drive one :class:`Shard` per worker with the same messages, so for a given worker count the
rollouts, and the run, are the same whichever runs them.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import pickle
import traceback

import numpy as np
import torch

from ..allocator import keep_freed_memory
from ..executor import RayExecutor, usable_cpus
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


class Shard:
    """One worker's share of the run: its environments (and their open episodes) and its copy of the policy."""

    def __init__(self, policy_config, torch_threads: int):
        keep_freed_memory()
        torch.set_num_threads(torch_threads)
        self.policy = GNNPolicy(policy_config)
        self.env = self.signal = self.args = self.episode_return = None

    def handle(self, command: str, payload):
        """``env`` (a new shard of environments for ``(args, seed)``) or ``collect`` (a rollout part with
        ``(weights, sample_seed)``)."""
        if command == "env":
            self.args, seed = payload
            self.env = make_env(self.args, seed)
            self.signal = CostSignal(self.args.truncation) if self.args.objective == "cost" else None
            self.episode_return = np.zeros(self.args.num_envs)
            return None
        if command == "collect":
            weights, sample_seed = payload
            self.policy.load_state_dict(weights)
            generator = torch.Generator().manual_seed(sample_seed)
            return collect_rollout(self.policy, self.env, self.args, self.signal, self.episode_return, generator,
                                   torch.device("cpu"))
        raise ValueError(f"unknown command {command!r}")

    def handle_bytes(self, message: bytes) -> bytes:
        """:meth:`handle` of a pickled ``(command, payload)``: the pickled ``("ok", reply)``, or ``("error",
        traceback)`` for the learner to raise."""
        try:
            return pickle.dumps(("ok", self.handle(*pickle.loads(message))))
        except Exception:  # noqa: BLE001  (sent to the learner, which raises it)
            return pickle.dumps(("error", traceback.format_exc()))


def _worker_main(conn, policy_config, torch_threads: int) -> None:
    """A worker process's loop: every message to its :class:`Shard` until ``close`` or the learner is gone."""
    shard = Shard(policy_config, torch_threads)
    while True:
        try:
            message = conn.recv_bytes()
        except EOFError:  # the learner is gone
            return
        if pickle.loads(message)[0] == "close":
            return
        conn.send_bytes(shard.handle_bytes(message))


def _replies(raw: list[bytes]) -> list:
    """Unpickled replies of every worker, in order; a worker's error raised as :class:`RolloutWorkerError`."""
    replies = []
    for w, data in enumerate(raw):
        status, reply = pickle.loads(data)
        if status != "ok":
            raise RolloutWorkerError(f"rollout worker {w} failed:\n{reply}")
        replies.append(reply)
    return replies


class _Shards:
    """What both kinds of workers share: a new stage's environments, a rollout, closing as a context."""

    sizes: list[int]
    #: Whether a rollout started by :meth:`start_collect` is still to be received.
    pending: bool = False

    def _send(self, messages: list) -> None:
        raise NotImplementedError

    def _receive(self) -> list:
        raise NotImplementedError

    def _ask(self, messages: list) -> list:
        self._send(messages)
        return self._receive()

    def reset(self, args, rng: np.random.Generator) -> None:
        """New environments for ``args``'s distribution (a new stage), one seed per shard from ``rng``."""
        if self.pending:  # a rollout of the old stage's environments: not wanted any more
            self.finish_collect()
        self._ask([("env", (dataclasses.replace(args, num_envs=size), int(rng.integers(2**31))))
                   for size in self.sizes])

    def start_collect(self, policy: GNNPolicy, rng: np.random.Generator) -> None:
        """Start one rollout of every shard with ``policy``'s current weights (copied now): the learner may
        update the policy while the workers step (:meth:`finish_collect` returns the rollout)."""
        assert not self.pending, "finish the pending rollout first"
        weights = {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()}
        self._send([("collect", (weights, int(rng.integers(2**63)))) for _ in self.sizes])
        self.pending = True

    def finish_collect(self):
        """The rollout :meth:`start_collect` started, merged in worker order (waits for every shard)."""
        assert self.pending, "no rollout was started"
        self.pending = False
        return merge_rollouts(self._receive())

    def collect(self, policy: GNNPolicy, rng: np.random.Generator):
        """One rollout of every shard with ``policy``'s current weights, merged in worker order."""
        self.start_collect(policy, rng)
        return self.finish_collect()

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class RolloutWorkers(_Shards):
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

    def _send(self, messages: list) -> None:
        for w, (conn, message) in enumerate(zip(self.conns, messages)):
            try:
                conn.send_bytes(pickle.dumps(message))
            except (BrokenPipeError, ConnectionError, OSError):
                raise self._lost(w) from None

    def _receive(self) -> list:
        raw = []
        for w, conn in enumerate(self.conns):
            try:
                raw.append(conn.recv_bytes())
            except (EOFError, ConnectionError, OSError):
                raise self._lost(w) from None
        return _replies(raw)

    def _lost(self, w: int) -> RolloutWorkerError:
        self.processes[w].join(timeout=1)
        return RolloutWorkerError(f"rollout worker {w} died (exit code {self.processes[w].exitcode})")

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


class RayRolloutWorkers(_Shards):
    """``workers`` Ray actors (one CPU each) on the cluster at ``address`` (``local``: a Ray instance started
    here), each holding one :class:`Shard`; the connection and versions are checked as ``--ray`` checks them
    (:class:`~gnncoord.executor.RayExecutor`). A lost actor is a :class:`RolloutWorkerError`: its open episodes
    are gone with it, so the run stops (``--resume`` continues from the last checkpoint)."""

    def __init__(self, policy: GNNPolicy, num_envs: int, workers: int, address: str = "local",
                 torch_threads: int = 1):
        self.sizes = shard_sizes(num_envs, workers)
        self.cluster = RayExecutor(address, cpus=max(workers, usable_cpus()))  # cpus: for a Ray started here
        import ray  # imported on use: Ray loads only for Ray actors (RayExecutor has just imported it)
        self._ray = ray
        actor = ray.remote(num_cpus=1, max_restarts=0)(Shard)
        try:
            self.actors = [actor.remote(policy.config, torch_threads) for _ in self.sizes]
        except BaseException:
            self.cluster.close()
            raise

    def _send(self, messages: list) -> None:
        self._futures = [a.handle_bytes.remote(pickle.dumps(m)) for a, m in zip(self.actors, messages)]

    def _receive(self) -> list:
        futures, self._futures = self._futures, []
        raw = []
        for w, future in enumerate(futures):
            try:
                raw.append(self._ray.get(future))
            except self._ray.exceptions.RayError as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise RolloutWorkerError(f"rollout worker {w} (a Ray actor) was lost: {first}") from None
        return _replies(raw)

    def close(self) -> None:
        for a in getattr(self, "actors", []):
            self._ray.kill(a)
        self.actors = []
        self.cluster.close()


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


__all__ = ["RayRolloutWorkers", "RolloutWorkers", "RolloutWorkerError", "Shard", "merge_rollouts", "shard_sizes"]
