"""The greedy decode with and without the risky guard, paired instance by instance on labelled sets.

Each ``--set NAME=PATTERN`` is decoded twice in this process by ``evaluate_policy`` (the plans of ``evaluate.py``
and of ``evaluate.py --risky-guard``): mean optimality of both, the mean paired difference with its 95% bootstrap
interval, the share worse than naive, success, and the guard's better / equal / worse counts by cost.

    python experiments/risky_guard.py --out docs/results/risky_guard.md
"""

from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table1 import current_commit  # noqa: E402

from gnncoord.arguments import UsageError  # noqa: E402
from gnncoord.evaluate_cli import expand_instance_args, load_instance_files  # noqa: E402
from gnncoord.evaluation import evaluate_policy  # noqa: E402
from gnncoord.files import write_report  # noqa: E402

DEFAULT_SETS = ["data/=data/n*_a*.jsonl", "data/shifted/=data/shifted/*.jsonl"]
#: Bootstrap resamples of the mean paired difference.
RESAMPLES = 5000


def paired_row(name: str, plain: list[dict], guarded: list[dict], rng: np.random.Generator) -> dict:
    a = np.array([r["optimality"] for r in plain])
    b = np.array([r["optimality"] for r in guarded])
    diff = b - a
    means = rng.choice(diff, (RESAMPLES, len(diff))).mean(axis=1)
    cost_a = np.array([r["policy_cost"] if r["reached"] else np.inf for r in plain])
    cost_b = np.array([r["policy_cost"] if r["reached"] else np.inf for r in guarded])
    equal = (cost_a == cost_b) | (np.abs(cost_a - cost_b) <= 1e-9)
    return {"set": name, "instances": len(a), "plain": float(a.mean()), "guard": float(b.mean()),
            "difference": float(diff.mean()), "low": float(np.percentile(means, 2.5)),
            "high": float(np.percentile(means, 97.5)),
            "worse_plain": float(np.mean([r["worse_than_naive"] for r in plain])),
            "worse_guard": float(np.mean([r["worse_than_naive"] for r in guarded])),
            "success_plain": float(np.mean([r["reached"] for r in plain])),
            "success_guard": float(np.mean([r["reached"] for r in guarded])),
            "better": int((~equal & (cost_b < cost_a)).sum()), "equal": int(equal.sum()),
            "worse": int((~equal & (cost_b > cost_a)).sum())}


def markdown(rows: list[dict], command: str) -> str:
    lines = ["# The greedy decode with and without the risky guard", "",
             f"`{command}` at commit {current_commit()}, {platform.processor() or 'CPU'}, one process; paired by "
             f"instance, 95% bootstrap interval of the mean difference ({RESAMPLES} resamples).", "",
             "| set | instances | optimality plain | with guard | difference [95% CI] | worse than naive plain | "
             "with guard | success plain / guard | guard better / equal / worse |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['set']} | {r['instances']} | {r['plain']:.4f} | {r['guard']:.4f} | "
                     f"{r['difference']:+.4f} [{r['low']:+.4f}, {r['high']:+.4f}] | {r['worse_plain']:.2%} | "
                     f"{r['worse_guard']:.2%} | {r['success_plain']:.1%} / {r['success_guard']:.1%} | "
                     f"{r['better']} / {r['equal']} / {r['worse']} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="models/default")
    parser.add_argument("--set", dest="sets", action="append", default=None, metavar="NAME=PATTERN",
                        help=f"a labelled set: its name and its files or pattern (repeatable; default {DEFAULT_SETS})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    parser.add_argument("--out", type=Path, default=None, help="markdown table (its JSON beside it)")
    args = parser.parse_args(argv)
    specs = args.sets or DEFAULT_SETS
    try:
        sets = []
        for spec in specs:
            name, sep, pattern = spec.partition("=")
            if not sep or not name or not pattern:
                raise UsageError(f"--set {spec!r}: expected NAME=PATTERN")
            files = load_instance_files(expand_instance_args([pattern]), require_optimal=True)
            instances = [inst for _, loaded in files for inst in loaded]
            sets.append((name, instances))
        from gnncoord.policy.solver import load_policy  # imported on use: torch loads only after the input checks

        policy = load_policy(args.checkpoint)
    except (UsageError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    rows = []
    for name, instances in sets:
        _, plain = evaluate_policy(policy, instances)
        _, guarded = evaluate_policy(policy, instances, risky_guard=True)
        rows.append(paired_row(name, plain, guarded, rng))
        print(name, rows[-1], flush=True)
    command = "python experiments/risky_guard.py " + " ".join(
        ["--checkpoint", str(args.checkpoint), *[f"--set '{spec}'" for spec in specs]])
    text = markdown(rows, command)
    print(text)
    if args.out:
        write_report(args.out, text, {"checkpoint": str(args.checkpoint), "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
