"""Joint steps per second of TeamCoordEnv and BatchedTeamCoordEnv under random masked actions.

Usage: ``python benchmarks/env_throughput.py [--nodes 10] [--agents 4] [--batch 256] [--runs 5]``.
Prints a Markdown table (median of ``--runs`` timed runs, plus the spread) with the machine and
command. Each run is timed twice: wall clock, and this process's CPU time (``time.process_time``),
which stays meaningful when other jobs share the cores (wall-clock rates then drop with the load).
Auto-reset cost is part of every figure. Instances come from one of three sources: one fixed
instance (single-EG), a fresh generated instance at every reset (multi-EG), or a pool of 1024
instances generated before timing (what the generator costs is then left out).
``--profile`` adds a cProfile of the batched env with fresh instances.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import platform
import pstats
import statistics
import sys
import time

import numpy as np

from gnncoord.envs import BatchedTeamCoordEnv, TeamCoordEnv
from gnncoord.generator import generate

POOL_SIZE = 1024


class Clock:
    """Wall-clock and process CPU time since construction."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def rates(self, count: int) -> tuple[float, float]:
        """``count`` per wall-clock second and per CPU second."""
        return count / (time.perf_counter() - self.wall), count / (time.process_time() - self.cpu)


def random_masked_actions(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniformly random allowed action per agent row of ``mask`` (``(..., n + 1)`` bool)."""
    scores = rng.random(mask.shape) * mask  # allowed entries > 0 almost surely, masked ones 0
    return scores.argmax(axis=-1)


def instance_source(source: str, nodes: int, agents: int, seed: int) -> dict:
    """Env keywords for one of the instance sources of the module docstring."""
    if source == "fixed":
        return {"instance": generate(None, seed, num_nodes=nodes, num_agents=agents)}
    if source == "pool":
        rng = np.random.default_rng(seed)
        return {"instances": [generate(None, rng, num_nodes=nodes, num_agents=agents) for _ in range(POOL_SIZE)]}
    return {"num_nodes": nodes, "num_agents": agents}


def single_env_rate(source: dict, observation: str, steps: int, seed: int) -> tuple[float, float]:
    env = TeamCoordEnv(observation=observation, **source)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    mask = info["action_mask"]
    # Actions are drawn up front in bulk so the figure is the env's, not the sampler's.
    noise = rng.random((steps,) + mask.shape)
    clock = Clock()
    for t in range(steps):
        obs, reward, terminated, truncated, info = env.step((noise[t] * mask).argmax(axis=-1))
        mask = info["action_mask"]
        if terminated or truncated:
            _, info = env.reset()
            mask = info["action_mask"]
    return clock.rates(steps)


def batched_env_rate(source: dict, batch: int, steps: int, seed: int,
                     profiler: cProfile.Profile | None = None) -> tuple[float, float]:
    env = BatchedTeamCoordEnv(batch, seed=seed, **source)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    mask = info["action_mask"]
    if profiler:
        profiler.enable()
    clock = Clock()
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(random_masked_actions(mask, rng))
        mask = info["action_mask"]
    rates = clock.rates(steps * batch)
    if profiler:
        profiler.disable()
    return rates


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--nodes", type=int, default=10)
    p.add_argument("--agents", type=int, default=4)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--single-steps", type=int, default=20000)
    p.add_argument("--batched-steps", type=int, default=400)
    p.add_argument("--profile", action="store_true", help="also print a cProfile of the batched env")
    args = p.parse_args(argv)

    n, N, B = args.nodes, args.agents, args.batch
    fixed, fresh = instance_source("fixed", n, N, 0), instance_source("fresh", n, N, 0)
    pool = instance_source("pool", n, N, 0)
    cases = [
        ("TeamCoordEnv, positions, one fixed instance", 10_000,
         lambda s: single_env_rate(fixed, "positions", args.single_steps, s)),
        ("TeamCoordEnv, positions, fresh instance per reset", 10_000,
         lambda s: single_env_rate(fresh, "positions", args.single_steps, s)),
        ("TeamCoordEnv, graph, fresh instance per reset", 10_000,
         lambda s: single_env_rate(fresh, "graph", args.single_steps, s)),
        (f"BatchedTeamCoordEnv B={B}, graph batch, fresh instance per reset", 100_000,
         lambda s: batched_env_rate(fresh, B, args.batched_steps, s)),
        (f"BatchedTeamCoordEnv B={B}, graph batch, pool of {POOL_SIZE} instances", 100_000,
         lambda s: batched_env_rate(pool, B, args.batched_steps, s)),
    ]
    rows = []
    for label, target, fn in cases:
        fn(1000)  # warm-up: caches, allocator, first imports
        wall, cpu = zip(*(fn(seed) for seed in range(args.runs)))
        rows.append((label, wall, cpu, target))

    command = "python benchmarks/env_throughput.py " + " ".join(argv if argv is not None else sys.argv[1:])
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores visible, "
          f"Python {platform.python_version()}, numpy {np.__version__}; load average at the end {load}")
    print(f"Command: `{command.strip()}`; {n} nodes (moderate density), {N} agents, random masked "
          f"actions, default max_steps (4 n = {4 * n}); median of {args.runs} runs.\n")
    print("| environment | joint steps per wall s: median (min - max) | per CPU s: median (min - max) "
          "| target | met (wall / CPU) |")
    print("|---|---|---|---|---|")
    for label, wall, cpu, target in rows:
        cells = [f"{statistics.median(r):,.0f} ({min(r):,.0f} - {max(r):,.0f})" for r in (wall, cpu)]
        met = " / ".join("yes" if statistics.median(r) >= target else "no" for r in (wall, cpu))
        print(f"| {label} | {cells[0]} | {cells[1]} | {target:,} | {met} |")
    if args.profile:
        profiler = cProfile.Profile()
        batched_env_rate(fresh, B, args.batched_steps, 0, profiler)
        out = io.StringIO()
        pstats.Stats(profiler, stream=out).sort_stats("cumulative").print_stats(16)
        print("\nProfile of the batched env, fresh instance per reset (cumulative time):\n```")
        print("\n".join(line for line in out.getvalue().splitlines()[6:] if line.strip()))
        print("```")


if __name__ == "__main__":
    main()
