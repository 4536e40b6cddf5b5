"""Training recipes over several seeds: train each (preset, seed), then score every run's best.pt alike.

Each run is ``python train.py --preset P --seed S --run-dir RUNS/P_sS`` (``--parallel`` at a time, each
single-threaded); a run with a ``last.pt`` continues with ``--resume``, a finished one is kept. Then the
greedy policy of every run's ``best.pt`` is scored on each ``--eval`` group of labelled files: mean
optimality against the labels, success, and the share of instances worse than naive. The table gives
every seed's values and each recipe's mean, standard deviation and range, so a difference between
recipes can be read against the spread of one recipe.

    python experiments/training_seeds.py --presets default ppo_only --seeds 1 2 3 \\
        --out docs/results/training_seeds.md

``--compare A B`` adds recipe A's optimality minus recipe B's, paired by instance. ``--eval NAME=GLOB``
(repeatable) replaces the default groups, ``data/`` and ``data/shifted/``; a group a run's ``score.json`` lacks
is scored and added to it, so a held-out set can be scored after training without re-scoring the rest:

    python experiments/training_seeds.py --presets default --skip-training \
        --eval unseen=runs/unseen_small/data/*.jsonl --out runs/unseen.md
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

# experiments/ is on sys.path when a script here runs
from table1 import current_commit

from gnncoord.arguments import interrupted, terminate_as_interrupt
from gnncoord.files import atomic_write_text, write_report

ROOT = Path(__file__).resolve().parents[1]
EVAL_GROUPS = {"data/": "data/n*_a*.jsonl", "data/shifted/": "data/shifted/*.jsonl"}


def run_dir(runs: Path, preset: str, seed: int) -> Path:
    return runs / f"{preset}_s{seed}"


def finished(path: Path) -> bool:
    """A run this script saw end well (it writes ``done`` beside the checkpoints)."""
    return (path / "done").exists()


def train_all(jobs: list[tuple[str, int]], runs: Path, parallel: int) -> None:
    """Train (or continue) every unfinished run, ``parallel`` at a time; each run then scores its best.pt in
    its own slot (``score.json``), so scoring overlaps the other runs' training."""
    pending = [(p, s) for p, s in jobs if not finished(run_dir(runs, p, s))]
    running: list[tuple[subprocess.Popen, str]] = []
    env = {**os.environ, "GNNCOORD_NO_PROGRESS": "1"}
    try:
        with terminate_as_interrupt():
            _train_loop(pending, running, runs, parallel, env)
    except KeyboardInterrupt:
        stop_runs(running)
        raise SystemExit(interrupted("every run saved its last iteration; run the same command again to "
                                     "continue")) from None


def stop_runs(running: list, grace_s: float = 120.0) -> None:
    """Ctrl-C to every running ``train.py`` (and its scoring), each in its own process group: ``train.py`` then
    saves ``last.pt`` and exits, and the next call resumes it. Killed if still running after ``grace_s``."""
    for process, _ in running:
        try:
            os.killpg(process.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + grace_s
    for process, _ in running:
        try:
            process.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def _train_loop(pending: list, running: list, runs: Path, parallel: int, env: dict) -> None:
    while pending or running:
        while pending and len(running) < parallel:
            preset, seed = pending.pop(0)
            path = run_dir(runs, preset, seed)
            path.parent.mkdir(parents=True, exist_ok=True)
            command = [sys.executable, str(ROOT / "train.py"), "--run-dir", str(path)]
            command += ["--resume"] if (path / "last.pt").exists() else ["--preset", preset, "--seed", str(seed)]
            scoring = [sys.executable, str(Path(__file__).resolve()), "--score-run", str(path)]
            shell = f"{subprocess.list2cmdline(command)} && {subprocess.list2cmdline(scoring)}"
            log = open(path.parent / f"{path.name}.log", "a")  # noqa: SIM115  (closed when the run ends)
            print(f"training {path.name}: {' '.join(command[2:])}", flush=True)
            # a session of its own: a signal to this script reaches the run only through stop_runs
            running.append((subprocess.Popen(shell, shell=True, cwd=ROOT, env=env, stdout=log, stderr=log,
                                             start_new_session=True), path.name))
        time.sleep(5)
        for process, name in list(running):
            if process.poll() is not None:
                running.remove((process, name))
                print(f"{name}: exit {process.returncode}", flush=True)
                if process.returncode != 0:
                    raise SystemExit(f"error: training {name} failed (see {runs / (name + '.log')})")
                (runs / name / "done").write_text("")


def parse_groups(specs: list[str]) -> dict[str, str]:
    """``NAME=GLOB`` specs as an ordered {group: pattern} (the default groups when there are none); a spec
    without ``=``, or a pattern that matches no file, is a ``ValueError`` naming it."""
    if not specs:
        return dict(EVAL_GROUPS)
    groups = {}
    for spec in specs:
        name, sep, pattern = spec.partition("=")
        if not sep or not name or not pattern:
            raise ValueError(f"--eval {spec!r}: expected NAME=GLOB")
        if not glob.glob(str(ROOT / pattern)):
            raise ValueError(f"--eval {spec!r}: no file matches {pattern}")
        groups[name] = pattern
    return groups


def score(checkpoint: Path, groups: dict[str, str] = EVAL_GROUPS) -> dict:
    """``checkpoint``'s greedy summary on every eval group (:func:`gnncoord.evaluation.evaluate_policy`)."""
    from gnncoord.evaluation import evaluate_policy
    from gnncoord.instance import load_instances
    from gnncoord.policy.checkpoint import load_checkpoint

    policy, data = load_checkpoint(checkpoint, "cpu")
    out = {"train_seconds": data.get("train_seconds"), "best_step": data.get("best_step")}
    for group, pattern in groups.items():
        instances = [inst for path in sorted(glob.glob(str(ROOT / pattern))) for inst in load_instances(path)]
        summary, rows = evaluate_policy(policy, instances)
        out[group] = {"instances": summary["n_instances"], "optimality": summary["mean_optimality"],
                      "success": summary["success_rate"], "worse_than_naive": summary["worse_than_naive_rate"],
                      "per_instance": [row["optimality"] for row in rows]}
    return out


def compare(scored: dict, first: str, second: str, groups: dict[str, str] = EVAL_GROUPS) -> list[str]:
    """Markdown lines: per group, ``first``'s mean optimality minus ``second``'s, paired by instance (each
    instance's optimality averaged over a recipe's seeds) with its bootstrap 95% interval, and the range of the
    seed-by-seed differences of the means (which says whether the seeds, not only the instances, agree)."""
    from gnncoord.stats import bootstrap_mean

    lines = [f"{first} minus {second}, paired by instance (each recipe's seeds averaged per instance); "
             "95% bootstrap interval over instances; then the difference of every seed of one recipe against "
             "every seed of the other.", "", "| group | instances | difference | 95% interval | "
             f"instances {first} better / worse | seed-pair differences |", "|---|---|---|---|---|---|"]
    for group in groups:
        runs_a = [r[group] for r in scored[first].values() if "per_instance" in r.get(group, {})]
        runs_b = [r[group] for r in scored[second].values() if "per_instance" in r.get(group, {})]
        if not runs_a or not runs_b:
            lines.append(f"| {group} | - | no per-instance scores (score the runs again) | | | |")
            continue
        a = np.mean([r["per_instance"] for r in runs_a], axis=0)
        b = np.mean([r["per_instance"] for r in runs_b], axis=0)
        diff = bootstrap_mean(a - b)
        pairs = [ra["optimality"] - rb["optimality"] for ra in runs_a for rb in runs_b]
        lines.append(f"| {group} | {len(a)} | {diff.estimate:+.4f} | [{diff.low:+.4f}, {diff.high:+.4f}] | "
                     f"{int((a > b + 1e-9).sum())} / {int((a < b - 1e-9).sum())} | "
                     f"[{min(pairs):+.4f}, {max(pairs):+.4f}] |")
    return lines


def spread(values: list[float]) -> str:
    v = np.asarray(values)
    return f"{v.mean():.4f} +- {v.std(ddof=1) if len(v) > 1 else 0.0:.4f} [{v.min():.4f}, {v.max():.4f}]"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["default", "ppo_only"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--parallel", type=int, default=2, help="training runs at a time")
    parser.add_argument("--runs", default="runs/seeds", help="folder of the runs")
    parser.add_argument("--skip-training", action="store_true", help="score the runs that are there")
    parser.add_argument("--also", nargs="*", default=[],
                        help="RECIPE:SEED=CHECKPOINT: a checkpoint trained elsewhere that counts as that recipe's seed "
                             "(e.g. default:1=models/default/best.pt, the shipped model)")
    parser.add_argument("--score-run", default="", help=argparse.SUPPRESS)  # one run's best.pt -> its score.json
    parser.add_argument("--compare", nargs=2, default=None, metavar=("A", "B"),
                        help="also give recipe A's optimality minus recipe B's, paired by instance")
    parser.add_argument("--eval", nargs="*", default=[], metavar="NAME=GLOB",
                        help="eval groups of labelled files (default: data/ and data/shifted/)")
    parser.add_argument("--checkpoint", default="best.pt", choices=("best.pt", "last.pt"),
                        help="which checkpoint of each run to score (best.pt: score.json; last.pt: score_last.json)")
    parser.add_argument("--out", default="")
    args = parser.parse_args(argv)
    try:
        groups = parse_groups(args.eval)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.score_run:
        atomic_write_text(Path(args.score_run) / "score.json", json.dumps(score(Path(args.score_run) / "best.pt")))
        return 0
    if args.parallel < 1 or not args.seeds:
        print("error: --parallel must be >= 1 and --seeds non-empty", file=sys.stderr)
        return 2
    runs = ROOT / args.runs
    jobs = [(p, s) for p in args.presets for s in args.seeds]
    started = time.perf_counter()
    if not args.skip_training:
        train_all(jobs, runs, args.parallel)
    wall = time.perf_counter() - started
    scored: dict[str, dict[int, dict]] = {}
    shipped = set()
    checkpoint = args.checkpoint
    score_file = "score.json" if checkpoint == "best.pt" else "score_last.json"
    for preset, seed in jobs:
        path = run_dir(runs, preset, seed)
        kept = json.loads((path / score_file).read_text()) if (path / score_file).exists() else {}
        missing = {g: p for g, p in groups.items() if g not in kept}
        if missing and (path / checkpoint).exists():  # what is kept stays; the rest is scored and added
            kept = {**score(path / checkpoint, missing), **kept}
            atomic_write_text(path / score_file, json.dumps(kept))
        if kept:
            scored.setdefault(preset, {})[seed] = kept
            if (path / "from.txt").exists():  # a checkpoint trained elsewhere, copied here (``--also`` scored anew)
                shipped.add((preset, seed))
    for spec in args.also:
        name, sep, path = spec.partition("=")
        recipe, colon, seed = name.partition(":")
        if not sep or not colon or not seed.isdigit():
            print(f"error: --also {spec!r}: expected RECIPE:SEED=CHECKPOINT", file=sys.stderr)
            return 2
        scored.setdefault(recipe, {})[int(seed)] = score(ROOT / path, groups)
        shipped.add((recipe, int(seed)))
    scored = {recipe: dict(sorted(by_seed.items())) for recipe, by_seed in scored.items()}
    commit = current_commit()
    lines = [f"Generated by `python experiments/training_seeds.py {' '.join(argv or sys.argv[1:])}` at commit {commit}; "
             f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {args.parallel} runs at a time "
             f"({wall / 60:.0f} min of training wall time in this call). Greedy decoding of each run's {checkpoint}; "
             "optimality = optimum / cost (0 when not home), worse = share of instances costlier than naive.", "",
             "| recipe | seed | " + " | ".join(f"{g} optimality | {g} worse" for g in groups) + " | train s |",
             "|---|---|" + "---|---|" * len(groups) + "---|"]
    for preset, by_seed in scored.items():
        for seed, r in by_seed.items():
            label = f"{seed} (shipped)" if (preset, seed) in shipped else str(seed)
            lines.append(f"| {preset} | {label} | " + " | ".join(
                f"{r[g]['optimality']:.4f} | {r[g]['worse_than_naive']:.3f}" for g in groups)
                + (f" | {r['train_seconds']:.0f} |" if r.get('train_seconds') is not None else " | - |"))
    lines += ["", "Per recipe: mean +- standard deviation [min, max] over its seeds.", "",
              "| recipe | seeds | " + " | ".join(f"{g} optimality | {g} worse" for g in groups) + " |",
              "|---|---|" + "---|---|" * len(groups)]
    for preset, by_seed in scored.items():
        rs = list(by_seed.values())
        lines.append(f"| {preset} | {len(rs)} | " + " | ".join(
            f"{spread([r[g]['optimality'] for r in rs])} | {spread([r[g]['worse_than_naive'] for r in rs])}"
            for g in groups) + " |")
    if args.compare:
        missing = [r for r in args.compare if r not in scored]
        if missing:
            print(f"error: --compare: no scored runs of {', '.join(missing)}", file=sys.stderr)
            return 2
        lines += [""] + compare(scored, *args.compare, groups)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        write_report(ROOT / args.out, text, {"runs": {p: {str(s): r for s, r in b.items()} for p, b in scored.items()},
                                             "also": sorted(f"{p}:{s}" for p, s in shipped)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
