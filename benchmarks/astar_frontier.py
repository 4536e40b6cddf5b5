"""astar's exact frontier: the share of hard-regime instances it solves to proven optimality within a time limit.

Variants on the same instances, one instance at a time per worker: ``plain`` (A* with the
baseline heuristic, the algorithm before issue 14), ``bounded`` (the default: restarted behind a
weighted-A* upper bound after a few thousand expansions, paid supported steps decomposed one mover
at a time) and ``whole-steps`` (``bounded`` with every supported step generated whole, as before
issue 28). The instances are the cell's first
``--per-family`` draws of each data/hard family (``gnncoord.hard_datasets.hard_instances`` with the
cell's data/hard seed: with ``--per-family 1`` exactly data/hard's lines).

    python benchmarks/astar_frontier.py --cell 100x8 --per-family 4 --time-limit 60
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

from gnncoord.executor import open_executor
from gnncoord.files import atomic_write_text
from gnncoord.hard_datasets import hard_cell_seed, hard_instances
from gnncoord.instance import Instance
from gnncoord.methods import BudgetExceeded, solve

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {"plain": {"incumbent": False}, "bounded": {"incumbent": True},
            "whole-steps": {"incumbent": True, "decompose": False}}


def run(job: tuple[dict, str, float]) -> dict:
    line, variant, limit = job
    inst = Instance.from_dict(line)
    started = time.perf_counter()
    try:
        result = solve(inst, "astar", time_limit=limit, **VARIANTS[variant])
        return {"family": line["family"], "variant": variant, "solved": True, "time_s": time.perf_counter() - started,
                "expanded": result.stats["expanded"], "bound": result.cost}
    except BudgetExceeded as exc:
        return {"family": line["family"], "variant": variant, "solved": False, "time_s": time.perf_counter() - started,
                "expanded": None, "bound": exc.lower_bound}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell", default="100x8", help="NODESxAGENTS")
    parser.add_argument("--per-family", type=int, default=4)
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument("--variants", default="plain,bounded")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=str(ROOT / "docs" / "results" / "astar_frontier.md"))
    args = parser.parse_args(argv)
    try:
        nodes, agents = (int(x) for x in args.cell.lower().split("x"))
        variants = [v for v in args.variants.split(",") if v]
        assert all(v in VARIANTS for v in variants) and args.per_family >= 1 and args.time_limit > 0
    except (ValueError, AssertionError):
        print("error: --cell is NODESxAGENTS, --variants from plain,bounded,whole-steps, --per-family >= 1, "
              "--time-limit > 0", file=sys.stderr)
        return 2
    lines = [i.to_dict() for i in hard_instances(nodes, agents, hard_cell_seed(nodes, agents), args.per_family)]
    jobs = [(line, v, args.time_limit) for v in variants for line in lines]
    with open_executor(args.workers) as engine:
        rows = engine.map(run, jobs, desc="astar frontier")
    out = [f"# astar's exact frontier on {nodes} nodes x {agents} agents", "",
           f"`python benchmarks/astar_frontier.py {' '.join(sys.argv[1:])}` on "
           f"{platform.processor() or platform.machine()}, "
           f"{os.cpu_count()} cores, {args.workers} run(s) at a time; {len(lines)} instances "
           f"({args.per_family} per data/hard family), limit {args.time_limit:g} s.", "",
           "| variant | solved | median time of the solved (s) | per family (solved / instances) |", "|---|---|---|---|"]
    for v in variants:
        mine = [r for r in rows if r["variant"] == v]
        solved = [r for r in mine if r["solved"]]
        fams = sorted({r["family"] for r in mine})
        per = ", ".join(f"{f} {sum(r['solved'] for r in mine if r['family'] == f)}/"
                        f"{sum(r['family'] == f for r in mine)}" for f in fams)
        med = f"{statistics.median(r['time_s'] for r in solved):.1f}" if solved else "-"
        out.append(f"| {v} | {len(solved)}/{len(mine)} ({100 * len(solved) / len(mine):.0f}%) | {med} | {per} |")
    out += ["", "Per instance (time in s; bound = the optimum when solved, else the lower bound proved):", "",
            "| family | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]
    for i, line in enumerate(lines):
        cells = []
        for v in variants:
            r = rows[variants.index(v) * len(lines) + i]
            cells.append(f"{'solved' if r['solved'] else 'open'} {r['time_s']:.1f} s, bound {r['bound']:.4g}")
        out.append(f"| {line['family']} #{i} | " + " | ".join(cells) + " |")
    text = "\n".join(out) + "\n"
    atomic_write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
