"""Local processes against Ray on one job: labelling hard instances (issue 17's benchmark), with the
engines' start-up overhead, the labels compared line by line, and a cluster sizing table.

    python benchmarks/scale_out.py --count 100 --label-budget 5 --repeats 1 --name scale_out
    python benchmarks/scale_out.py --count 100 --label-budget 0.5 --repeats 3 --name scale_out_short

Each run labels the same ``--count`` instances of the hard-regime families (``data/hard``'s labeller,
:func:`gnncoord.hard_datasets.label_hard`: naive, then astar, focal, subteam and mip with
``--label-budget`` seconds each, stopping at a proof) on ``--workers`` local processes and on a local
Ray instance with as many CPUs, alternating engines run by run. Wall time counts everything the user
waits for: the engine's start, the job, its shutdown. Writes ``docs/results/<name>.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

from table1 import current_commit, machine  # noqa: E402

from gnncoord.executor import open_executor  # noqa: E402
from gnncoord.files import atomic_write_text  # noqa: E402
from gnncoord.hard_datasets import hard_cell_seed, hard_instances, label_hard_task  # noqa: E402

DEFAULT_CELLS = ((50, 6), (50, 8), (100, 8), (100, 16))
SEED_BASE = 70_000  # away from data/hard's streams (40_000 and up): a benchmark set, not an eval set


def benchmark_instances(count: int, cells=DEFAULT_CELLS) -> list:
    """``count`` instances, cycling over ``cells`` and the hard families (seeded: the same every run)."""
    per_family = math.ceil(count / (3 * len(cells)))
    pool = [hard_instances(n, k, hard_cell_seed(n, k, SEED_BASE), per_family) for n, k in cells]
    out = []
    for i in range(max(len(p) for p in pool)):  # interleave the cells, so a short --count still mixes them
        out += [p[i] for p in pool if i < len(p)]
    return out[:count]


def without_times(value):
    """``value`` minus every measured time (keys ending in ``_s`` other than the budget)."""
    if isinstance(value, dict):
        return {k: without_times(v) for k, v in value.items()
                if not k.endswith("_s") or k in ("label_budget_s", "best_budget_s")}
    if isinstance(value, list):
        return [without_times(v) for v in value]
    return value


def one_run(kind: str, jobs: list, workers: int) -> dict:
    started = time.perf_counter()
    engine = open_executor(workers, "local" if kind == "ray" else None)
    if kind == "processes":  # the pool starts with the first task; a trivial one makes its start measurable
        engine.map(abs, range(workers), progress=False)
    up = time.perf_counter()
    lines = engine.map(label_hard_task, jobs, desc=f"{kind}")
    done = time.perf_counter()
    engine.close()
    closed = time.perf_counter()
    return {"engine": kind, "description": engine.description, "wall_s": closed - started, "start_s": up - started,
            "job_s": done - up, "close_s": closed - done, "lines": lines}


def compare(a: list[dict], b: list[dict]) -> dict:
    """How many label lines agree, in full and field by field."""
    same = lambda key: sum(x.get(key) == y.get(key) for x, y in zip(a, b))  # noqa: E731
    proved = [(x, y) for x, y in zip(a, b) if "optimal_cost" in x and "optimal_cost" in y]
    return {"lines": len(a), "identical": sum(without_times(x) == without_times(y) for x, y in zip(a, b)),
            "best_cost": same("best_cost"), "lower_bound": same("lower_bound"),
            "proved_both": len(proved), "proved_identical": sum(same_cost(x, y) for x, y in proved),
            "proved_differing": [{"index": i, "a": _proof(x), "b": _proof(y)} for i, (x, y) in enumerate(zip(a, b))
                                 if "optimal_cost" in x and "optimal_cost" in y and not same_cost(x, y)]}


def same_cost(x: dict, y: dict) -> bool:
    """Equal optimal costs up to float summation order (two optimal plans may add their edges differently)."""
    return math.isclose(x["optimal_cost"], y["optimal_cost"], rel_tol=1e-9, abs_tol=1e-9)


def _proof(line: dict) -> dict:
    return {"optimal_cost": line["optimal_cost"], "solver": line.get("solver"),
            "lower_bound_method": line.get("lower_bound_method"), "labels": line.get("labels")}


def sizing(per_worker_rate: float, counts=(10_000, 100_000), hours: float = 1.0) -> list[str]:
    rows = []
    for n in counts:
        cpus = math.ceil(n / (per_worker_rate * 3600 * hours))
        rows.append(f"| {n:,} | {cpus:,} | {math.ceil(cpus / 16):,} | {math.ceil(cpus / 64):,} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=100, help="instances to label")
    parser.add_argument("--label-budget", type=float, default=5.0, help="seconds per labelling method")
    parser.add_argument("--workers", type=int, default=2, help="local processes, and the local Ray instance's CPUs")
    parser.add_argument("--repeats", type=int, default=1, help="runs per engine (alternating)")
    parser.add_argument("--name", default="scale_out")
    parser.add_argument("--out", default=str(ROOT / "docs" / "results"))
    args = parser.parse_args(argv)
    if args.count < 1 or args.workers < 1 or args.repeats < 1 or not args.label_budget > 0:
        print("error: --count, --workers and --repeats must be >= 1 and --label-budget > 0", file=sys.stderr)
        return 2
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    instances = benchmark_instances(args.count)
    jobs = [(inst.to_dict(), args.label_budget) for inst in instances]
    commit, started = current_commit(), time.perf_counter()
    runs = []
    for r in range(args.repeats):
        for kind in (("processes", "ray") if r % 2 == 0 else ("ray", "processes")):
            run = one_run(kind, jobs, args.workers)
            runs.append(run)
            print(f"run {r + 1} {kind:9s} wall {run['wall_s']:.1f} s (start {run['start_s']:.2f}, "
                  f"job {run['job_s']:.1f}, close {run['close_s']:.2f})", file=sys.stderr, flush=True)
    by = {k: [r for r in runs if r["engine"] == k] for k in ("processes", "ray")}
    med = {k: {f: statistics.median(r[f] for r in v) for f in ("wall_s", "start_s", "job_s", "close_s")}
           for k, v in by.items()}
    ratio = med["ray"]["wall_s"] / med["processes"]["wall_s"]
    pairs = [compare(p["lines"], q["lines"]) for p, q in zip(by["processes"], by["ray"])]
    noise = [compare(by["processes"][0]["lines"], q["lines"]) for q in by["processes"][1:]]
    task_s = med["processes"]["job_s"] * args.workers / args.count  # CPU-seconds per instance
    rate = 1.0 / task_s
    budget_note = (f"{args.label_budget:g} s per method: naive, then astar, focal, subteam, mip until one proves "
                   "optimality")
    cmd = " ".join(["python benchmarks/scale_out.py", *(sys.argv[1:] if argv is None else argv)])
    lines = [
        f"# Scale-out: local processes against Ray ({args.count} hard instances, {budget_note})",
        "",
        f"- Command: `{cmd}` (commit {commit}; {(time.perf_counter() - started) / 60:.1f} min in all).",
        f"- Machine: {machine()}; Ray {_ray_version()}.",
        f"- Instances: {args.count} of the hard families (roadmap, grid, random with paid support) on cells "
        f"{', '.join(f'{n}x{k}' for n, k in DEFAULT_CELLS)} (nodes x agents), seeds from {SEED_BASE}.",
        f"- Engines: {args.workers} local processes (`--workers {args.workers}`) and a local Ray instance with "
        f"{args.workers} CPUs (`--ray local --workers {args.workers}`); {args.repeats} run(s) each, alternating. "
        "Wall time = start + job + shutdown, as a user waits for it. Medians over the runs.",
        "",
        "| engine | wall (s) | start (s) | job (s) | shutdown (s) | instances / s | runs |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind in ("processes", "ray"):
        m = med[kind]
        lines.append(f"| {kind} | {m['wall_s']:.1f} | {m['start_s']:.2f} | {m['job_s']:.1f} | {m['close_s']:.2f} | "
                     f"{args.count / m['job_s']:.2f} | {', '.join(format(r['wall_s'], '.1f') for r in by[kind])} |")
    overhead = med["ray"]["start_s"] + med["ray"]["close_s"] - med["processes"]["start_s"] - med["processes"]["close_s"]
    lines += [
        "",
        f"**Ray / local wall time: {ratio:.3f}** (target <= 1.15: {'met' if ratio <= 1.15 else 'missed'}). "
        f"Ray's start-up overhead: {med['ray']['start_s']:.2f} s to start the local instance and check every "
        f"node's versions, {med['ray']['close_s']:.2f} s to shut it down; {overhead:.2f} s more than the "
        "process pool's start and shutdown.",
        "",
        "## Labels",
        "",
        "| compared | lines | identical (all but times) | same best_cost | same lower_bound | both proved optimal "
        "| same optimal_cost among those (to 1e-9) |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, c in enumerate(pairs):
        lines.append(f"| processes run {i + 1} vs ray run {i + 1} | {c['lines']} | {c['identical']} | {c['best_cost']} | "
                     f"{c['lower_bound']} | {c['proved_both']} | {c['proved_identical']} |")
    for i, c in enumerate(noise):
        lines.append(f"| processes run 1 vs processes run {i + 2} | {c['lines']} | {c['identical']} | "
                     f"{c['best_cost']} | {c['lower_bound']} | {c['proved_both']} | {c['proved_identical']} |")
    lines += [
        "",
        "The labeller's methods stop at a wall-clock budget, so a label that no method proves depends on how far "
        "each method got in its seconds: such lines can differ between any two runs, on either engine (the "
        "processes-vs-processes rows, where measured, give that noise floor). A proved optimum is a function of "
        "the instance alone and must agree (the other methods' entries of such a line may still differ: which "
        "of them ran before the proof, and how far, is timing). The tests check exact labels and summaries "
        "for identity on both engines (`tests/test_executor.py`).",
        "",
        "## Sizing",
        "",
        f"Measured here: {task_s:.2f} CPU-seconds per instance at {args.label_budget:g} s per method, so "
        f"{rate:.3f} instances per second per worker ({3600 * rate:.0f} per worker-hour). Workers needed to "
        "label in one hour (a worker = one CPU; nodes of 16 or 64 CPUs):",
        "",
        "| instances | workers | 16-CPU nodes | 64-CPU nodes |",
        "|---|---|---|---|",
        *sizing(rate),
        "",
        f"At issue 8's 60 s per method, scaling the measured CPU-seconds linearly ({task_s * 60 / args.label_budget:.0f} "
        "CPU-seconds per instance; an upper bound, since a proof ends a line early):",
        "",
        "| instances | workers | 16-CPU nodes | 64-CPU nodes |",
        "|---|---|---|---|",
        *sizing(args.label_budget / (60 * task_s)),
        "",
        "Ray adds its start-up once per job (seconds, above) and schedules tasks of seconds to minutes at "
        "no measurable cost per task here, so the sizing holds for a cluster of these CPUs; nodes of another "
        "speed scale it by their single-core speed.",
        "",
    ]
    text = "\n".join(lines)
    out = Path(args.out)
    atomic_write_text(out / f"{args.name}.md", text)
    atomic_write_text(out / f"{args.name}.json", json.dumps({
        "command": cmd, "commit": commit, "count": args.count, "label_budget_s": args.label_budget,
        "workers": args.workers, "median": med, "ray_over_local": ratio, "labels": pairs, "noise": noise,
        "cpu_s_per_instance": task_s,
        "runs": [{k: v for k, v in r.items() if k != "lines"} for r in runs]}, indent=1) + "\n")
    print(text)
    return 0


def _ray_version() -> str:
    import ray

    return ray.__version__


if __name__ == "__main__":
    sys.exit(main())
