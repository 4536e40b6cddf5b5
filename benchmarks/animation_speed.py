"""Time ``gnncoord render --animate`` on a data/hard 500-node, 64-agent instance, per format and plan length.

Prints a table of the median wall time of ``--repeats`` runs (each a fresh call of
``gnncoord.animate.animate`` after the instance and the plans are in memory; the command adds its
start-up, measured separately as ``cli``) and the file size.

    .venv/bin/python benchmarks/animation_speed.py [--repeats 3] [--out runs/animation_speed]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path
from statistics import median

from gnncoord.animate import Panel, animate, timeline
from gnncoord.instance import load_instances
from gnncoord.methods import solve

HARD_500 = "data/hard/hard_n500_a64_s45064.jsonl"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default="runs/animation_speed")
    parser.add_argument("--index", type=int, default=0, help="which instance of the file (0: roadmap)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    inst = load_instances(HARD_500)[args.index]
    naive = timeline(inst, solve(inst, "naive").plan)
    best = timeline(inst, inst.meta["best_plan"])
    cases = [("naive", [Panel("naive", naive)]), ("best known (subteam)", [Panel("best", best)]),
             ("naive beside best known", [Panel("naive", naive), Panel("best", best)])]
    formats = ["gif", "mp4", "svg", "html"]
    print(f"{inst.name} ({HARD_500} #{args.index}): naive {naive.steps} steps, best known {best.steps} steps; "
          f"median of {args.repeats} runs, {os.cpu_count()} CPUs")
    print("| plan | frames | " + " | ".join(f"{f} (s)" for f in formats) + " | gif size (MB) |")
    print("|---|---|" + "---|" * len(formats) + "---|")
    for label, panels in cases:
        times = {}
        for fmt in formats:
            runs = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                frames = animate(inst, panels, out / f"a.{fmt}")
                runs.append(time.perf_counter() - start)
            times[fmt] = median(runs)
        size = (out / "a.gif").stat().st_size / 2**20
        print(f"| {label} | {frames} | " + " | ".join(f"{times[f]:.1f}" for f in formats) + f" | {size:.1f} |",
              flush=True)
    runs = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "gnncoord", "render", HARD_500, "--index", str(args.index), "--solve",
                        "naive", "--animate", "--out", str(out / "cli.gif")], check=True, capture_output=True)
        runs.append(time.perf_counter() - start)
    print(f"\ncli: `gnncoord render {HARD_500} --index {args.index} --solve naive --animate --out cli.gif` "
          f"end to end (start-up, load, naive solve, animation): median {median(runs):.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
