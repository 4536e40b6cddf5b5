"""The README's headline table from benchmark rows: per cell and budget, the learned methods against the classical ones.

    python experiments/bench_headline.py docs/results/bench_1s.jsonl docs/results/bench_10s.jsonl

For every (cell, budget): each method's mean gap with its 95% interval, the best learned and the best
classical method (by mean gap), their paired cost ratio with its interval and win / tie / loss counts,
and the verdict: a side is "better" only where the paired interval excludes 1.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from gnncoord.benchmarking import BENCH_METHODS, best_bounds, instance_key, pairs, ranking, summarise

LEARNED = {m for m, (solver, options) in BENCH_METHODS.items()
           if solver == "gnn" and options.get("search") != "lns-without-policy"}


def main(argv: list[str] | None = None) -> int:
    paths = [Path(p) for p in (sys.argv[1:] if argv is None else argv)]
    if not paths:
        print("error: give one or more rows files (NAME.jsonl of experiments/bench.py)", file=sys.stderr)
        return 2
    rows = []
    try:
        for p in paths:
            rows += [json.loads(line) for line in p.read_text().splitlines()]
    except (OSError, json.JSONDecodeError) as exc:
        print(f"error: cannot read the rows ({exc})", file=sys.stderr)
        return 2
    # one naive row per instance (every file has its own), and the bound over every file's runs
    seen, unique = set(), []
    for r in rows:
        k = (instance_key(r), r["method"], r["budget"])
        if k not in seen:
            seen.add(k)
            unique.append(r)
    rows = unique
    bounds = best_bounds(rows, {})
    summary = summarise(rows, bounds)
    cells = sorted({r["cell"] for r in rows}, key=lambda c: tuple(int(x) for x in c.split("x")))
    budgets = sorted({r["budget"] for r in rows if r["budget"] != "-"}, key=lambda b: float(b.rstrip("s")))
    methods = [m for m in BENCH_METHODS if any(r["method"] == m for r in rows)]
    print("| cell | budget | runs | " + " | ".join(methods) + " | best learned / best classical [95% CI] | W / T / L | "
          "verdict |")
    print("|---|---|---|" + "---|" * len(methods) + "---|---|---|")
    for cell in cells:
        for budget in budgets:
            here = [m for m in methods if (cell, m, "-" if m == "naive" else budget) in summary]
            if len([m for m in here if m != "naive"]) < 2:
                continue
            entries = []
            for m in methods:
                s = summary.get((cell, m, "-" if m == "naive" else budget))
                entries.append("" if s is None or s.gap is None else
                               f"{s.gap.estimate:.3f} [{s.gap.low:.3f}, {s.gap.high:.3f}]")
            learned = ranking(summary, cell, budget, [m for m in here if m in LEARNED])
            classical = ranking(summary, cell, budget, [m for m in here if m not in LEARNED and m != "naive"])
            verdict, ratio, wtl = "", "", ""
            if learned and classical:
                a, b = learned[0][1], classical[0][1]
                p = next(p for p in pairs(rows, cell, budget, [a, b]) if {p.a, p.b} == {a, b})
                est, low, high = p.ratio.estimate, p.ratio.low, p.ratio.high
                wins, losses = p.wins, p.losses
                if p.a != a:
                    est, low, high, wins, losses = 1 / est, 1 / high, 1 / low, p.losses, p.wins
                ratio = f"{a} / {b}: {est:.3f} [{low:.3f}, {high:.3f}]"
                wtl = f"{wins} / {p.ties} / {losses}"
                verdict = (f"**{a} better**" if high < 1 else f"**{b} better**" if low > 1 else "no difference shown")
            runs = summary[(cell, here[-1], budget)].runs
            print(f"| {cell} | {budget} | {runs} | " + " | ".join(entries) + f" | {ratio} | {wtl} | {verdict} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
