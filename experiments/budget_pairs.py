"""Does a longer budget buy a cheaper plan? One method's costs at two budgets, paired instance by instance.

Reads the rows of one or more ``experiments/bench.py`` runs (``docs/results/NAME.jsonl``) and prints, per cell, the
geometric mean of cost(longer budget) / cost(shorter budget) over the instances both budgets planned, with its
paired 95% bootstrap interval and the longer budget's wins / ties / losses.

    python experiments/budget_pairs.py docs/results/bench_alns_10s.jsonl docs/results/bench_alns_60s.jsonl \\
        --method alns --budgets 10s 60s
"""

from __future__ import annotations

import argparse
import json
import sys

from gnncoord.benchmarking import instance_key
from gnncoord.stats import paired_ratio, win_tie_loss


def costs_by_cell(paths: list[str], method: str, budget: str) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for path in paths:
        try:
            with open(path) as f:
                rows = [json.loads(line) for line in f if line.strip()]
        except (OSError, json.JSONDecodeError) as exc:
            raise SystemExit(f"error: {path}: cannot read benchmark rows ({exc})") from None
        for r in rows:
            if r["method"] == method and r["budget"] == budget and r["cost"] is not None:
                out.setdefault(r["cell"], {})[instance_key(r)] = float(r["cost"])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rows", nargs="+", help="benchmark row files (.jsonl)")
    parser.add_argument("--method", required=True)
    parser.add_argument("--budgets", nargs=2, required=True, metavar=("SHORT", "LONG"), help="budget labels, e.g. 10s 60s")
    args = parser.parse_args(argv)
    short, long = (costs_by_cell(args.rows, args.method, b) for b in args.budgets)
    print(f"| cell | instances | {args.method} {args.budgets[1]} / {args.budgets[0]} [95% CI] | W / T / L |")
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
        print(f"error: no instance has {args.method} rows at both {args.budgets[0]} and {args.budgets[1]}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
