"""Greedy decoding speed of a GNN checkpoint by team and graph size, and PPO training throughput.

Per cell (agents x nodes) it decodes ``--instances`` roadmap instances of the hard-regime family
(``gnncoord.families``, seeded per cell) one at a time with greedy decoding and cycle breaking,
each under a wall-clock cap (a decode still running at the cap counts as ">cap" and unfinished).
It prints the median seconds per instance (a decode that stopped at the step limit without
reaching the goals counts its time; one cut at the cap counts as ">cap"), the median time per
joint step (decoding speed whatever the plan's quality), the share that reached the goals, the median gap
``cost / lower bound`` of those that did, the gaps of the naive plan and of ``subteam`` at 1 s (the
strongest classical method of the hard regime at that budget) on the same instances, and the
size of the first step's feature batch (the memory the policy's inputs take).

``--sps`` also times PPO (no imitation, no evaluation) on the ``quick`` preset's distribution:
environment steps per second over ``--sps-iterations`` iterations after one warm-up iteration, with each
``--sps-workers`` count of rollout worker processes (``Args.rollout_workers``), in one run, so the speed-up
per added worker is measured against one worker on the same machine at the same time; ``--sps-threads``
repeats it for each torch thread count, ``--sps-async`` with asynchronous rollouts. ``--cells ""`` skips the
decoding table.

    python benchmarks/policy_speed.py --checkpoint models/default --out docs/results/policy_speed.md
"""

from __future__ import annotations

import argparse
import json
import platform
import signal
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gnncoord.families import generate_family  # noqa: E402
from gnncoord.files import write_report  # noqa: E402
from gnncoord.methods import solve  # noqa: E402

CELLS = ((8, 50), (16, 100), (32, 200), (64, 1000))
RIVAL, RIVAL_SECONDS = "subteam", 1.0
TARGETS = {(16, 100): 0.2, (32, 200): 1.0, (64, 1000): 5.0}


class Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise Timeout


def batch_bytes(batch) -> int:
    return sum(v.element_size() * v.nelement() for v in vars(batch).values() if isinstance(v, torch.Tensor))


def cell_instances(agents: int, nodes: int, count: int) -> list:
    """The cell's seeded roadmap instances (the same for every code version)."""
    return [generate_family("roadmap", nodes, agents, seed=10_000 * agents + nodes + i) for i in range(count)]


def plain_ms_per_step(policy, instances: list, steps: int) -> float:
    """Median time of one joint step of plain greedy decoding (no cycle breaking), over ``steps`` steps."""
    from gnncoord.policy.decoding import run_policy

    times = []
    for inst in instances:
        started = time.perf_counter()
        outcome = run_policy(policy, [inst], break_cycles=False, max_steps=steps)[0]
        times.append(1000 * (time.perf_counter() - started) / max(len(outcome.plan), 1))
    return statistics.median(times)


def cell_rows(policy, agents: int, nodes: int, count: int, cap: float, plain_steps: int = 20) -> dict:
    import inspect

    from gnncoord.policy.decoding import run_policy
    from gnncoord.policy.features import build_batch

    has_deadline = "deadline" in inspect.signature(run_policy).parameters  # the code before issue 15 has none
    instances = cell_instances(agents, nodes, count)
    times, gaps, naive_gaps, rival_gaps, reached, step_ms = [], [], [], [], 0, []
    memory = 0
    for inst in instances:
        naive = solve(inst, "naive")
        naive_gaps.append(naive.proved_gap)
        # the strongest classical method of the hard regime at a 1 s budget, on the same instance
        rival_gaps.append(solve(inst, RIVAL, time_limit=RIVAL_SECONDS).cost / naive.lower_bound)
        memory = max(memory, batch_bytes(build_batch([inst], [inst.starts])))
        started = time.perf_counter()
        if has_deadline:
            outcome = run_policy(policy, [inst], deadline=started + cap)[0]
        else:
            signal.signal(signal.SIGALRM, _alarm)
            signal.setitimer(signal.ITIMER_REAL, cap)
            try:
                outcome = run_policy(policy, [inst])[0]
                signal.setitimer(signal.ITIMER_REAL, 0)
            except Timeout:
                outcome = None
        elapsed = time.perf_counter() - started
        if outcome is not None and outcome.plan:
            step_ms.append(1000 * elapsed / len(outcome.plan))
        if outcome is not None and outcome.reached:
            times.append(elapsed)
            reached += 1
            gaps.append(outcome.cost / naive.lower_bound)
        else:
            times.append(float("inf") if elapsed >= cap else elapsed)
    return {"agents": agents, "nodes": nodes, "median_s": statistics.median(times),
            "plain_ms_per_step": plain_ms_per_step(policy, instances, plain_steps) if plain_steps else None,
            "reached": reached / count, "gap": statistics.median(gaps) if gaps else None,
            "naive_gap": statistics.median(naive_gaps), "rival_gap": statistics.median(rival_gaps),
            "batch_mb": memory / 2**20, "instances": count, "cap_s": cap,
            "ms_per_step": statistics.median(step_ms) if step_ms else None}


def plain_only(policy, agents: int, nodes: int, count: int, plain_steps: int) -> dict:
    """Only the plain greedy step timing (for code whose full decodes take minutes)."""
    return {"agents": agents, "nodes": nodes,
            "plain_ms_per_step": plain_ms_per_step(policy, cell_instances(agents, nodes, count), plain_steps)}


def training_sps(iterations: int, agents: int | None = None, nodes: int | None = None, workers: int = 1,
                 ray: str = "", threads: int = 1, asynchronous: bool = False) -> float:
    """Environment steps per second of PPO on the quick preset's distribution (after one warm-up iteration),
    or at one team and graph size (then 16 envs x 8 steps an iteration: a large graph steps slowly), with
    ``workers`` rollout processes (Ray actors at ``ray`` when given) and ``threads`` torch threads each, collecting
    while the learner updates when ``asynchronous`` (``Args.async_rollouts``)."""
    import tempfile

    from gnncoord.training.ppo import Args, train

    preset = json.loads((ROOT / "configs" / "quick.json").read_text())
    preset.update(imitation_steps=0, dagger_rounds=0, eval_sets=[], rollout_workers=workers, rollout_ray=ray,
                  torch_threads=threads, async_rollouts=asynchronous)
    if nodes is not None:
        preset.update(min_nodes=nodes, max_nodes=nodes, min_agents=agents, max_agents=agents, curriculum=[],
                      num_envs=16, num_steps=8)

    def seconds(iters: int) -> tuple[float, int]:
        """The run's own training seconds (its iterations, not its start-up: imports, worker processes)."""
        from gnncoord.policy.checkpoint import load_checkpoint

        with tempfile.TemporaryDirectory() as tmp:
            args = Args(**{**preset, "run_dir": tmp})
            args.total_timesteps = args.batch_size * iters
            train(args)
            _, state = load_checkpoint(Path(tmp) / "last.pt")
            return float(state["train_seconds"]), args.total_timesteps

    seconds(1)  # warm-up: imports, first allocations
    elapsed, steps = seconds(iterations)
    return steps / elapsed


def throughput(rates: dict[int, float]) -> str:
    """``rates`` (workers -> env steps/s) as text, each count's speed-up over the first."""
    base = next(iter(rates.values()))
    return "; ".join(f"**{rate:,.0f} env steps/s** with {w} rollout worker{'s' if w > 1 else ''}"
                     + (f" ({rate / base:.2f} x)" if rate is not base else "") for w, rate in rates.items())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=str(ROOT / "models" / "default"))
    parser.add_argument("--instances", type=int, default=3)
    parser.add_argument("--cap", type=float, default=60.0, help="seconds per decode before it counts as unfinished")
    parser.add_argument("--cells", default=",".join(f"{a}x{n}" for a, n in CELLS), help="AGENTSxNODES,...")
    parser.add_argument("--plain-steps", type=int, default=20,
                        help="joint steps of plain greedy decoding timed per instance (0: skip)")
    parser.add_argument("--only-plain", action="store_true", help="time only the plain greedy steps (no full decodes)")
    parser.add_argument("--sps", action="store_true", help="also time PPO training throughput")
    parser.add_argument("--sps-iterations", type=int, default=4)
    parser.add_argument("--sps-cells", default="", help="AGENTSxNODES,...: also time PPO at these sizes")
    parser.add_argument("--sps-workers", default="1", help="N,...: rollout worker counts to time PPO with (e.g. 1,2)")
    parser.add_argument("--sps-threads", default="1",
                        help="N,...: torch threads (Args.torch_threads) to time PPO with, each with every worker count")
    parser.add_argument("--sps-async", action="store_true",
                        help="also time PPO with asynchronous rollouts (Args.async_rollouts), each worker count")
    parser.add_argument("--sps-ray", default="", help="ADDRESS (or local): also time PPO with Ray rollout actors")
    parser.add_argument("--label", default="", help="name of this code version in the table (e.g. before, after)")
    parser.add_argument("--out", default="", help="write the markdown table here (and JSON beside it)")
    args = parser.parse_args(argv)
    try:
        cells = [tuple(int(x) for x in c.lower().split("x")) for c in args.cells.split(",") if c]
        assert (cells or args.sps or args.sps_cells) and all(len(c) == 2 and c[0] >= 1 and c[1] >= 4 for c in cells)
        sps_cells = [tuple(int(x) for x in c.lower().split("x")) for c in args.sps_cells.split(",") if c]
        assert all(len(c) == 2 and c[0] >= 1 and c[1] >= 4 for c in sps_cells)
        assert args.instances >= 1 and args.cap > 0 and args.sps_iterations >= 1
        worker_counts = [int(w) for w in args.sps_workers.split(",") if w]
        assert worker_counts and all(w >= 1 for w in worker_counts)
        thread_counts = [int(t) for t in args.sps_threads.split(",") if t]
        assert thread_counts and all(t >= 1 for t in thread_counts)
    except (ValueError, AssertionError):
        print("error: --cells is AGENTSxNODES,... (nodes >= 4; empty only with --sps or --sps-cells), --instances "
              ">= 1, --cap > 0, --sps-workers and --sps-threads N,... (each >= 1)", file=sys.stderr)
        return 2
    from gnncoord.policy.checkpoint import CheckpointError, load_checkpoint

    try:
        policy, _ = load_checkpoint(args.checkpoint)
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    rows = []
    for agents, nodes in cells:
        if args.only_plain:
            row = plain_only(policy, agents, nodes, args.instances, args.plain_steps)
        else:
            row = cell_rows(policy, agents, nodes, args.instances, args.cap, args.plain_steps)
        rows.append(row)
        print(json.dumps(row), flush=True)
    sps = {t: {w: training_sps(args.sps_iterations, workers=w, threads=t) for w in worker_counts}
           for t in thread_counts} if args.sps else None
    async_sps = {w: training_sps(args.sps_iterations, workers=w, asynchronous=True) for w in worker_counts} \
        if args.sps and args.sps_async else None
    ray_sps = {w: training_sps(args.sps_iterations, workers=w, ray=args.sps_ray) for w in worker_counts} \
        if args.sps and args.sps_ray else None
    sized_sps = {f"{a}x{n}": {w: training_sps(args.sps_iterations, a, n, workers=w) for w in worker_counts}
                 for a, n in sps_cells}
    label = args.label or "this version"
    machine = (f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, "
               f"torch {torch.__version__}")
    lines = [f"{label}: {machine}."] if not rows else [
        f"Greedy decoding with `{Path(args.checkpoint).name}` ({label}), roadmap instances, "
        f"{args.instances} per cell, cap {args.cap:g} s per decode, one torch thread; {machine}.",
        "",
        "| agents x nodes | median s / instance | target | ms / joint step | ms / plain greedy step | reached | "
        f"median gap | naive gap | {RIVAL} {RIVAL_SECONDS:g} s gap | batch MB |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "median_s" not in r:
            lines.append(f"| {r['agents']} x {r['nodes']} | - | - | - | {r['plain_ms_per_step']:.1f} |"
                         + " - |" * 5)
            continue
        t = r["median_s"]
        shown = f">{args.cap:g}" if t == float("inf") else f"{t:.3f}"
        target = TARGETS.get((r["agents"], r["nodes"]))
        target_text = f"<= {target:g}" if target else "-"
        gap_text = "-" if r["gap"] is None else f"{r['gap']:.3f}"
        step_text = "-" if r.get("ms_per_step") is None else f"{r['ms_per_step']:.1f}"
        plain_text = "-" if r.get("plain_ms_per_step") is None else f"{r['plain_ms_per_step']:.1f}"
        lines.append(f"| {r['agents']} x {r['nodes']} | {shown} | {target_text} | {step_text} | {plain_text} | "
                     f"{r['reached']:.0%} | {gap_text} | {r['naive_gap']:.3f} | {r['rival_gap']:.3f} | "
                     f"{r['batch_mb']:.2f} |")
    for threads, rates in (sps or {}).items():
        lines += ["", f"PPO training throughput on the quick preset's distribution ({args.sps_iterations} iterations "
                      f"of 2,048 steps, {threads} torch thread{'s' if threads > 1 else ''}): {throughput(rates)}."]
    if async_sps is not None:
        lines.append(f"The same with asynchronous rollouts (`--async-rollouts`: worker processes collect the next "
                     f"rollout during the update), 1 torch thread each: {throughput(async_sps)}.")
    if ray_sps is not None:
        lines.append(f"The same with the rollout workers as Ray actors (`--rollout-ray {args.sps_ray}`): "
                     f"{throughput(ray_sps).replace('rollout worker', 'Ray actor')}.")
    for cell, rates in sized_sps.items():
        lines.append(f"PPO training throughput at {cell.replace('x', ' agents x ')} nodes (random graphs, 16 envs x 8 "
                     f"steps an iteration, {args.sps_iterations} iterations): {throughput(rates)}.")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        write_report(args.out, text, {"rows": rows, "sps": sps, "async_sps": async_sps, "sized_sps": sized_sps})
    return 0


if __name__ == "__main__":
    sys.exit(main())
