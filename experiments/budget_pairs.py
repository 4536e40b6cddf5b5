"""Does a longer budget buy a cheaper plan? One method's costs at two budgets, paired instance by instance.

Reads the rows of one or more ``experiments/bench.py`` runs (``docs/results/NAME.jsonl``) and prints, per cell, the
geometric mean of cost(longer budget) / cost(shorter budget) over the instances both budgets planned, with its
paired 95% bootstrap interval and the longer budget's wins / ties / losses. With ``--against FILE ...`` it pairs
two runs instead (say, two checkpoints of a learned method): the method's costs in those files over its costs in
the first, at one budget (or the second budget label for the ``--against`` rows). An instance that several files
on one side hold (runs of several training seeds) counts once, at the geometric mean of their costs.

    python experiments/budget_pairs.py docs/results/bench_alns_10s.jsonl docs/results/bench_alns_60s.jsonl \\
        --method alns --budgets 10s 60s
    python experiments/budget_pairs.py runs/ck_bench/ck_default.jsonl --against runs/ck_bench/ck_demand2.jsonl \\
        --method gnn --budgets 1s
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from gnncoord.benchmarking import instance_key
from gnncoord.stats import paired_ratio, win_tie_loss


def costs_by_cell(paths: list[str], method: str, budget: str) -> dict[str, dict]:
    """cell -> instance -> the method's cost at ``budget``: the geometric mean where several files hold the same
    instance (runs of several training seeds of one recipe, say)."""
    seen: dict[str, dict] = {}
    for path in paths:
        try:
            with open(path) as f:
                rows = [json.loads(line) for line in f if line.strip()]
        except (OSError, json.JSONDecodeError) as exc:
            raise SystemExit(f"error: {path}: cannot read benchmark rows ({exc})") from None
        for r in rows:
            if r["method"] == method and r["budget"] == budget and r["cost"] is not None:
                seen.setdefault(r["cell"], {}).setdefault(instance_key(r), []).append(float(r["cost"]))
    return {cell: {key: geometric_mean(costs) for key, costs in by_key.items()} for cell, by_key in seen.items()}


def geometric_mean(costs: list[float]) -> float:
    """One file's cost as it is; several at their geometric mean (0 if any is 0, which the pairing rejects)."""
    if len(costs) == 1:
        return costs[0]
    with np.errstate(divide="ignore"):
        return float(np.exp(np.mean(np.log(costs))))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rows", nargs="+", help="benchmark row files (.jsonl)")
    parser.add_argument("--method", required=True)
    parser.add_argument("--budgets", nargs="+", required=True, metavar="BUDGET",
                        help="budget labels: SHORT LONG, e.g. 10s 60s (one label is enough with --against)")
    parser.add_argument("--against", nargs="+", default=[], metavar="FILE",
                        help="pair these runs' rows against the first files' rows")
    args = parser.parse_args(argv)
    if len(args.budgets) > 2 or (len(args.budgets) == 1 and not args.against):
        print("error: --budgets: give SHORT and LONG (or one label with --against)", file=sys.stderr)
        return 2
    short = costs_by_cell(args.rows, args.method, args.budgets[0])
    long = costs_by_cell(args.against or args.rows, args.method, args.budgets[-1])
    what = (f"{args.method} {args.budgets[-1]}: {', '.join(args.against)} / {', '.join(args.rows)}" if args.against
            else f"{args.method} {args.budgets[1]} / {args.budgets[0]}")
    print(f"| cell | instances | {what} [95% CI] | W / T / L |")
    print("|---|---|---|---|")
    shown = 0
    for cell in sorted(set(short) & set(long), key=lambda c: tuple(int(x) for x in c.split("x"))):
        common = sorted(set(short[cell]) & set(long[cell]))
        if not common:
            continue
        a, b = [long[cell][k] for k in common], [short[cell][k] for k in common]
        ratio = paired_ratio(a, b)
        wins, ties, losses = win_tie_loss(a, b)
        bold = "**" if ratio.high < 1 or ratio.low > 1 else ""
        print(f"| {cell} | {len(common)} | {bold}{ratio.estimate:.3f} [{ratio.low:.3f}, {ratio.high:.3f}]{bold} | "
              f"{wins} / {ties} / {losses} |")
        shown += 1
    if not shown:
        print(f"error: no instance has {args.method} rows at both {args.budgets[0]} and {args.budgets[-1]}"
              + (" in both sets of runs" if args.against else ""), file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
