"""Joint steps per second of TeamCoordEnv and BatchedTeamCoordEnv under random masked actions.

Usage: ``python benchmarks/env_throughput.py [--nodes 10] [--agents 4] [--batch 256] [--runs 5]``.
Prints a Markdown table (median of ``--runs`` timed runs, plus the spread) with the machine and
command. Both envs sample a fresh generated instance at every reset, as in multi-EG training, and
auto-reset cost is part of the figure; the single env is timed in "positions" and "graph" modes.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np

from gnncoord.envs import BatchedTeamCoordEnv, TeamCoordEnv


def random_masked_actions(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniformly random allowed action per agent row of ``mask`` (``(..., n + 1)`` bool)."""
    scores = rng.random(mask.shape) * mask  # allowed entries > 0 almost surely, masked ones 0
    return scores.argmax(axis=-1)


def single_env_rate(nodes: int, agents: int, observation: str, steps: int, seed: int) -> float:
    env = TeamCoordEnv(observation=observation, num_nodes=nodes, num_agents=agents)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    mask = info["action_mask"]
    # Actions are drawn up front in bulk so the figure is the env's, not the sampler's.
    noise = rng.random((steps,) + mask.shape)
    started = time.perf_counter()
    for t in range(steps):
        obs, reward, terminated, truncated, info = env.step((noise[t] * mask).argmax(axis=-1))
        mask = info["action_mask"]
        if terminated or truncated:
            _, info = env.reset()
            mask = info["action_mask"]
    return steps / (time.perf_counter() - started)


def batched_env_rate(nodes: int, agents: int, batch: int, steps: int, seed: int) -> float:
    env = BatchedTeamCoordEnv(batch, num_nodes=nodes, num_agents=agents, seed=seed)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    mask = info["action_mask"]
    started = time.perf_counter()
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(random_masked_actions(mask, rng))
        mask = info["action_mask"]
    return steps * batch / (time.perf_counter() - started)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--nodes", type=int, default=10)
    p.add_argument("--agents", type=int, default=4)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--single-steps", type=int, default=20000)
    p.add_argument("--batched-steps", type=int, default=400)
    args = p.parse_args(argv)

    rows = []
    for label, fn, target in [
        ("TeamCoordEnv, positions", lambda s: single_env_rate(args.nodes, args.agents, "positions",
                                                              args.single_steps, s), 10_000),
        ("TeamCoordEnv, graph", lambda s: single_env_rate(args.nodes, args.agents, "graph",
                                                          args.single_steps, s), 10_000),
        (f"BatchedTeamCoordEnv, B={args.batch}, graph batch",
         lambda s: batched_env_rate(args.nodes, args.agents, args.batch, args.batched_steps, s), 100_000),
    ]:
        fn(1000)  # warm-up: caches, allocator, first imports
        rates = [fn(seed) for seed in range(args.runs)]
        rows.append((label, statistics.median(rates), min(rates), max(rates), target))

    command = "python benchmarks/env_throughput.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores visible, "
          f"Python {platform.python_version()}, numpy {np.__version__}")
    print(f"Command: `{command.strip()}`; {args.nodes} nodes (moderate), {args.agents} agents, "
          f"random masked actions, fresh generated instance at every reset; median of {args.runs} runs.\n")
    print("| environment | joint steps/s (median) | min - max | target | met |")
    print("|---|---|---|---|---|")
    for label, median, lo, hi, target in rows:
        print(f"| {label} | {median:,.0f} | {lo:,.0f} - {hi:,.0f} | {target:,} | "
              f"{'yes' if median >= target else 'no'} |")


if __name__ == "__main__":
    main()
