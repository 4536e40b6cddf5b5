"""Two or more runs of ``hard_regime.py`` side by side: mean gaps per cell, and paired changes run by run.

Each run is a CSV that ``hard_regime.py`` wrote. The gap of a row is its cost over the instance's best
lower bound across *all* the runs given, so that every run is scored against the same bound. A pair of
runs is compared on the (cell, instance, method, budget) rows both hold: the mean and median change of
the gap, the largest change, better / worse counts, and the paired ratio of costs (geometric mean of
``cost_b / cost_a``) with its 95% bootstrap interval (:mod:`gnncoord.stats`).

    python experiments/compare_runs.py first=docs/results/hard_regime_policy.csv \\
        now=docs/results/hard_regime_lns_core.csv --methods subteam,gnn-lns --pairs first:now
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
from collections import defaultdict

from gnncoord.stats import paired_ratio


def load(specs: list[str]) -> dict[str, list[dict]]:
    runs = {}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name:
            raise SystemExit(f"error: run {spec!r}: expected NAME=FILE.csv")
        try:
            with open(path, newline="") as f:
                runs[name] = list(csv.DictReader(f))
        except OSError as exc:
            raise SystemExit(f"error: run {name}: cannot read {path} ({exc.strerror})") from None
    return runs


def gaps(runs: dict[str, list[dict]], methods: set[str]) -> tuple[dict, dict]:
    """Per run, ``(cell, index, method, budget) -> (gap, cost)`` over the rows with a plan."""
    bound: dict = defaultdict(float)
    for rows in runs.values():
        for r in rows:
            if r.get("lower_bound"):
                key = (r["cell"], r["index"])
                bound[key] = max(bound[key], float(r["lower_bound"]))
    out = {}
    for name, rows in runs.items():
        out[name] = {(r["cell"], r["index"], r["method"], r["budget_s"]): (float(r["cost"]) / bound[(r["cell"], r["index"])],
                                                                           float(r["cost"]))
                     for r in rows if r["method"] in methods and r.get("cost")}
    return out, bound


def cell_table(by_run: dict, names: list[str], methods: list[str]) -> list[str]:
    cells = sorted({k[0] for run in by_run.values() for k in run}, key=lambda c: tuple(map(int, c.split("x"))))
    budgets = sorted({k[3] for run in by_run.values() for k in run}, key=float)
    lines = [f"| method | budget | {' | '.join(cells)} |", "|---|---|" + "---|" * len(cells)]
    for method in methods:
        for budget in budgets:
            cols = []
            for cell in cells:
                means = []
                for name in names:
                    values = [g for (c, _, m, b), (g, _) in by_run[name].items() if (c, m, b) == (cell, method, budget)]
                    means.append(f"{statistics.fmean(values):.3f}" if values else "-")
                cols.append(" / ".join(means))
            if any(col.strip("-/ ") for col in cols):
                lines.append(f"| {method} | {float(budget):g} s | {' | '.join(cols)} |")
    return lines


def pair_row(by_run: dict, a: str, b: str, methods: list[str]) -> list[str]:
    keys = sorted(set(by_run[a]) & set(by_run[b]))
    if not keys:
        return [f"| {b} - {a} | no rows in common |"]
    change = [by_run[b][k][0] - by_run[a][k][0] for k in keys]
    ratio = paired_ratio([by_run[b][k][1] for k in keys], [by_run[a][k][1] for k in keys])
    per_method = ", ".join(
        f"{m} {statistics.fmean([by_run[b][k][0] - by_run[a][k][0] for k in keys if k[2] == m]):+.4f}"
        for m in methods if any(k[2] == m for k in keys))
    return [f"| {b} - {a} | {len(keys)} | {statistics.fmean(change):+.4f} | {statistics.median(change):+.4f} | "
            f"{max(abs(x) for x in change):.3f} | {sum(x < -1e-9 for x in change)} / {sum(x > 1e-9 for x in change)} | "
            f"{ratio.estimate:.4f} [{ratio.low:.4f}, {ratio.high:.4f}] | {per_method} |"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="NAME=FILE.csv, in the order of the table's columns")
    parser.add_argument("--methods", required=True, help="comma-separated methods to compare")
    parser.add_argument("--pairs", nargs="+", default=[], help="A:B pairs of run names (B compared with A)")
    args = parser.parse_args(argv)
    runs = load(args.runs)
    methods = args.methods.split(",")
    by_run, _ = gaps(runs, set(methods))
    names = list(runs)
    print(f"Mean gap per cell, **{' / '.join(names)}**:\n")
    print("\n".join(cell_table(by_run, names, methods)))
    if args.pairs:
        print("\nPaired, run by run (the same instance, method and budget):\n")
        print("| pair | runs | mean change of the gap | median | largest change | better / worse | "
              "paired cost ratio [95% CI] | mean change per method |")
        print("|---|---|---|---|---|---|---|---|")
        for pair in args.pairs:
            a, sep, b = pair.partition(":")
            if not sep or a not in runs or b not in runs:
                print(f"error: --pairs {pair!r}: expected A:B with both among {', '.join(names)}", file=sys.stderr)
                return 2
            print("\n".join(pair_row(by_run, a, b, methods)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
