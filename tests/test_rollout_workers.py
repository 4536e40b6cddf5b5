"""PPO rollouts on worker processes: shards merge in order, a run repeats exactly, bad counts are refused."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from gnncoord.policy.checkpoint import load_checkpoint
from gnncoord.policy.network import GNNPolicy, PolicyConfig, evaluate_actions
from gnncoord.training.ppo import Args
from gnncoord.training.rollout import InProcessRollouts
from gnncoord.training.rollout_workers import RolloutWorkerError, RolloutWorkers, merge_rollouts, shard_sizes

REPO = Path(__file__).resolve().parent.parent


def test_shards_cover_every_environment_once():
    assert shard_sizes(10, 3) == [4, 3, 3] and shard_sizes(4, 4) == [1, 1, 1, 1] and shard_sizes(5, 1) == [5]
    for bad in (0, 6):
        with pytest.raises(ValueError, match="rollout_workers"):
            shard_sizes(5, bad)


def test_merged_parts_line_up_states_actions_and_log_probabilities():
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2))
    parts = []
    for envs, seed in ((3, 1), (2, 2)):
        source = InProcessRollouts(torch.Generator().manual_seed(seed), torch.device("cpu"))
        source.reset(Args(num_envs=envs, num_steps=6, max_nodes=8), np.random.default_rng(seed))
        parts.append(source.collect(policy, np.random.default_rng(seed)))
    merged = merge_rollouts(parts)
    assert merged.logprobs.shape == merged.rewards.shape == (6, 5) and merged.next_value.shape == (5,)
    for t in range(6):  # re-scoring the merged step's stored actions gives back both parts' log-probabilities
        _, logprob, _, value = evaluate_actions(policy, merged.batches[t], actions=merged.actions[t])
        assert torch.allclose(logprob, merged.logprobs[t], atol=1e-5)
        assert torch.allclose(value, merged.values[t], atol=1e-5)
    assert len(merged.episode_costs) == sum(len(p.episode_costs) for p in parts)


def test_workers_collect_what_the_policy_would_and_a_lost_worker_is_reported():
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2))
    args = Args(num_envs=3, num_steps=4, max_nodes=8)
    with RolloutWorkers(policy, 3, 2) as workers:
        workers.reset(args, np.random.default_rng(0))
        rollout = workers.collect(policy, np.random.default_rng(1))
        assert rollout.logprobs.shape == (4, 3)
        _, logprob, _, _ = evaluate_actions(policy, rollout.batches[2], actions=rollout.actions[2])
        assert torch.allclose(logprob, rollout.logprobs[2], atol=1e-5)  # the workers ran these very weights
        workers.processes[1].kill()  # a worker lost (out of memory, killed): the learner says so, no hang
        workers.processes[1].join()
        with pytest.raises(RolloutWorkerError, match="rollout worker 1 died"):
            workers.collect(policy, np.random.default_rng(2))


def test_an_asynchronous_rollout_runs_the_weights_it_was_started_with():
    """``start_collect`` copies the weights: the learner's update during the collection must not reach it."""
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2))
    before = GNNPolicy(PolicyConfig(hidden=16, layers=2))
    before.load_state_dict(policy.state_dict())
    args = Args(num_envs=2, num_steps=4, max_nodes=8)
    with RolloutWorkers(policy, 2, 1) as workers:
        workers.reset(args, np.random.default_rng(0))
        workers.start_collect(policy, np.random.default_rng(1))
        with torch.no_grad():  # an update while the worker steps
            for p in policy.parameters():
                p.add_(0.5)
        assert workers.pending
        rollout = workers.finish_collect()
        assert not workers.pending
    for t in (0, 3):
        _, old, _, _ = evaluate_actions(before, rollout.batches[t], actions=rollout.actions[t])
        _, new, _, _ = evaluate_actions(policy, rollout.batches[t], actions=rollout.actions[t])
        assert torch.allclose(old, rollout.logprobs[t], atol=1e-5)
        assert not torch.allclose(new, rollout.logprobs[t], atol=1e-3)


def train(*args):
    return subprocess.run([sys.executable, str(REPO / "train.py"), *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, env={"GNNCOORD_NO_PROGRESS": "1", "PATH": "/usr/bin:/bin"})


@pytest.mark.slow
def test_a_run_with_two_workers_repeats_exactly(tmp_path):
    options = ("--preset", "smoke", "--total-timesteps", 512, "--imitation-steps", 0, "--rollout-workers", 2,
               "--eval-every", 100)
    runs = [tmp_path / "a", tmp_path / "b"]
    for run in runs:
        result = train(*options, "--run-dir", run)
        assert result.returncode == 0, result.stderr
    (a, data), (b, _) = (load_checkpoint(run / "last.pt") for run in runs)
    assert data["global_step"] == 512
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(x, y), name
    asynchronous = [tmp_path / "d", tmp_path / "e"]  # collection overlapping the update repeats exactly too
    for run in asynchronous:
        result = train(*options, "--async-rollouts", "true", "--run-dir", run)
        assert result.returncode == 0, result.stderr
    (d, data), (e, _) = (load_checkpoint(run / "last.pt") for run in asynchronous)
    assert data["global_step"] == 512
    assert all(torch.equal(x, y) for x, y in zip(d.state_dict().values(), e.state_dict().values()))
    assert not all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), d.state_dict().values()))
    bad = train("--preset", "smoke", "--num-envs", 2, "--rollout-workers", 3, "--run-dir", tmp_path / "c")
    assert bad.returncode == 2 and bad.stderr.strip() == "error: --rollout-workers: at most --num-envs (2), got 3"


def _rollout_tensors(rollout) -> list:
    return [rollout.logprobs, rollout.values, rollout.rewards, rollout.dones, rollout.next_value,
            *rollout.actions]


@pytest.mark.ray
def test_ray_actors_collect_the_rollouts_local_workers_collect():
    """The same shards driven by the same messages: the Ray actors' rollouts are the local processes', tensor
    for tensor, over a stage change; a lost actor is reported, never waited for."""
    from gnncoord.training.rollout_workers import RayRolloutWorkers
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2))
    args = Args(num_envs=4, num_steps=5, max_nodes=8)
    collected = []
    for kind in (RolloutWorkers, RayRolloutWorkers):
        rng = np.random.default_rng(7)
        with kind(policy, 4, 2) as workers:
            workers.reset(args, rng)
            first = workers.collect(policy, rng)
            workers.reset(Args(num_envs=4, num_steps=5, min_nodes=9, max_nodes=12), rng)  # a new stage
            collected.append((first, workers.collect(policy, rng)))
            if kind is RayRolloutWorkers:
                import ray
                ray.kill(workers.actors[1])
                with pytest.raises(RolloutWorkerError, match="rollout worker 1"):
                    workers.collect(policy, rng)
    for ours, theirs in zip(collected[0], collected[1]):
        for x, y in zip(_rollout_tensors(ours), _rollout_tensors(theirs)):
            assert torch.equal(x, y)
        assert ours.episode_costs == theirs.episode_costs


def test_a_bad_rollout_ray_address_is_refused(tmp_path):
    bad = train("--preset", "smoke", "--rollout-ray", "nowhere", "--run-dir", tmp_path / "d")
    assert bad.returncode == 2 and bad.stderr.startswith("error: --rollout-ray nowhere: expected local, auto or HOST:PORT")
