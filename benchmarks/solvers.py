"""Exact-solver benchmark: astar against jsg (and naive / cjsg costs) as Markdown tables.

Tables: ``grid`` (the seed's Table I sizes on our generator, median over seeded instances),
``paper`` (the seed's own graphs, each solved repeatedly), ``scale`` (largest team and graph astar
solves within its time cap). Every time is the solver-reported ``time_s``.

    python benchmarks/solvers.py                       # everything
    python benchmarks/solvers.py --tables grid --quick # a fast subset
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import scipy

from gnncoord import load_instances
from gnncoord.generator import generate
from gnncoord.methods import BudgetExceeded, solve

ROOT = Path(__file__).resolve().parents[1]
PAPER_GRAPHS = ROOT.parent / "shared" / "benchmarks" / "paper_graphs.jsonl"
DENSITIES = ("sparse", "moderate", "dense")

#: The seed's Table I JSG column (seconds on the authors' machine; None = no solution), from
#: shared/benchmarks/README.md: (density, nodes) -> (2, 3, 4 agents).
SEED_JSG = {
    ("sparse", 5): (0.001, 0.037, 1.093), ("sparse", 10): (0.014, 1.494, 157.7),
    ("sparse", 15): (0.057, 14.88, 3652), ("sparse", 20): (0.172, 80.16, None),
    ("sparse", 25): (0.394, 281.0, None),
    ("moderate", 5): (0.002, 0.052, 1.689), ("moderate", 10): (0.022, 3.007, 600.5),
    ("moderate", 15): (0.088, 25.49, 9492), ("moderate", 20): (0.277, 160.04, None),
    ("moderate", 25): (0.641, 571.1, None),
    ("dense", 5): (0.002, 0.072, 0.072), ("dense", 10): (0.035, 7.927, 4312),
    ("dense", 15): (0.109, 39.49, 46455), ("dense", 20): (0.433, 481.4, None),
    ("dense", 25): (0.915, 1660, None),
}


def seed_time(density: str, nodes: int, agents: int) -> str:
    row = SEED_JSG.get((density, nodes))
    if row is None:
        return "n/a"
    t = row[agents - 2]
    return "--" if t is None else f"{t:g}"


def fmt(t: float | None) -> str:
    if t is None:
        return "--"
    return f"{t * 1e3:.2f} ms" if t < 1 else f"{t:.2f} s"


def run(inst, method: str, **options):
    """``(result, None)`` or ``(None, reason)`` when the solver gives up on its budget."""
    try:
        return solve(inst, method, **options), None
    except BudgetExceeded as exc:
        return None, "time" if "time budget" in str(exc) else "budget"


class JsgCell:
    """jsg over a cell's instances; after one give-up the rest of the cell is skipped (same size)."""

    def __init__(self, limit: float):
        self.limit = limit
        self.failed: str | None = None

    def __call__(self, inst):
        if self.failed:
            return None
        result, why = run(inst, "jsg", time_limit=self.limit)
        if result is None:
            self.failed = why
        return result

    def label(self) -> str:
        return {"time": f">{self.limit:g} s", "budget": "budget"}.get(self.failed, "--")


# ---------------------------------------------------------------------- table (a)
def grid_table(args) -> None:
    nodes_list = (5, 10, 15) if args.quick else (5, 10, 15, 20, 25)
    agents_list = (2, 3) if args.quick else (2, 3, 4)
    print("### (a) Table I grid on our generator\n")
    print(f"Generator defaults (common start/goal at a diameter, endpoint support, c' = 0, costs "
          f"1 / 2 / 0.5); seeds 0..{args.seeds - 1} per cell; medians; jsg capped at {args.jsg_limit:g} s "
          "per instance (a cell stops at its first give-up). naive/opt: median naive cost over the "
          "optimum; cjsg: instances where cjsg's cost equals the optimum.\n")
    print("| density | nodes | agents | seed JSG (s) | jsg | astar | jsg/astar | costs agree | "
          "astar expanded | naive/opt | cjsg = opt |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for density in DENSITIES:
        for nodes in nodes_list:
            for agents in agents_list:
                jsg = JsgCell(args.jsg_limit)
                a_times, j_times, agree, expanded, naive_ratio, cjsg_ok = [], [], 0, [], [], 0
                for seed in range(args.seeds):
                    inst = generate(num_nodes=nodes, num_agents=agents, density=density, seed=seed)
                    a = solve(inst, "astar", time_limit=args.astar_limit, memory_budget=args.memory_budget)
                    a_times.append(a.time_s)
                    expanded.append(a.stats["expanded"])
                    j = jsg(inst)
                    if j is not None:
                        j_times.append(j.time_s)
                        agree += math.isclose(j.cost, a.cost, rel_tol=1e-9, abs_tol=1e-9)
                    if agents == 2:
                        naive_ratio.append(solve(inst, "naive").cost / a.cost if a.cost else 1.0)
                        cjsg_ok += math.isclose(solve(inst, "cjsg").cost, a.cost, rel_tol=1e-9, abs_tol=1e-9)
                am = statistics.median(a_times)
                jm = statistics.median(j_times) if len(j_times) == args.seeds else None
                print(f"| {density} | {nodes} | {agents} | {seed_time(density, nodes, agents)} | "
                      f"{fmt(jm) if jm is not None else jsg.label()} | {fmt(am)} | "
                      f"{f'{jm / am:,.0f}x' if jm is not None else '--'} | "
                      f"{f'{agree}/{args.seeds}' if j_times else 'astar only'} | "
                      f"{statistics.median(expanded):g} | "
                      f"{f'{statistics.median(naive_ratio):.3f}' if naive_ratio else ''} | "
                      f"{f'{cjsg_ok}/{args.seeds}' if agents == 2 else ''} |", flush=True)
    print()


# ---------------------------------------------------------------------- table (b)
def paper_table(args) -> None:
    instances = load_instances(PAPER_GRAPHS)
    if args.quick:
        instances = [i for i in instances if i.meta.get("nodes", i.num_nodes) <= 15]
    print("### (b) The seed's own graphs (`shared/benchmarks/paper_graphs.jsonl`)\n")
    print(f"One instance per cell: astar median of {args.repeats} runs; jsg median of {args.repeats} "
          f"runs when its first run took under {args.jsg_repeat_below:g} s, else that single run "
          f"(marked 1x); jsg capped at {args.jsg_limit:g} s.\n")
    print("| density | nodes | agents | seed JSG (s) | jsg | astar | jsg/astar | cost (astar) | costs agree |")
    print("|---|---|---|---|---|---|---|---|---|")
    for inst in instances:
        density, nodes, agents = inst.meta["density"], inst.num_nodes, inst.num_agents
        a_runs = [solve(inst, "astar", time_limit=args.astar_limit) for _ in range(args.repeats)]
        am = statistics.median(r.time_s for r in a_runs)
        first, why = run(inst, "jsg", time_limit=args.jsg_limit)
        if first is None:
            jcell, ratio, agree = (f">{args.jsg_limit:g} s" if why == "time" else "budget"), "--", "astar only"
        else:
            j_runs = [first]
            if first.time_s < args.jsg_repeat_below:
                j_runs += [solve(inst, "jsg") for _ in range(args.repeats - 1)]
            jm = statistics.median(r.time_s for r in j_runs)
            jcell = fmt(jm) + ("" if len(j_runs) > 1 else " (1x)")
            ratio = f"{jm / am:,.0f}x"
            agree = "yes" if math.isclose(first.cost, a_runs[0].cost, rel_tol=1e-9, abs_tol=1e-9) else "NO"
        print(f"| {density} | {nodes} | {agents} | {seed_time(density, nodes, agents)} | {jcell} | "
              f"{fmt(am)} | {ratio} | {a_runs[0].cost:g} | {agree} |", flush=True)
    print()


# ---------------------------------------------------------------------- table (c)
SCALE_VARIANTS = {
    "default": {},
    "hard": {"common_endpoints": False, "support": "any", "support_cost": 0.3, "cost_jitter": 0.2},
}


def scale_table(args) -> None:
    nodes_list = (10, 30) if args.quick else (10, 20, 30, 40, 50)
    agents_list = (2, 4, 6) if args.quick else (2, 4, 6, 8)
    print("### (c) Scale-out: astar alone, moderate density\n")
    print(f"astar capped at {args.astar_limit:g} s and {args.memory_budget / 2**30:g} GiB per "
          f"instance, seeds 0..{args.seeds - 1}. *default*: generator defaults as in (a); *hard*: "
          "per-agent random starts and goals, support from 2 random nodes anywhere, c' = 0.3, "
          "costs jittered by 20%. After a cell with a give-up, larger teams on that graph size are "
          "not tried.\n")
    print("| variant | nodes | agents | solved | median | max | median expanded |")
    print("|---|---|---|---|---|---|---|")
    largest = {}
    for variant, options in SCALE_VARIANTS.items():
        for nodes in nodes_list:
            for agents in agents_list:
                times, expanded, solved = [], [], 0
                for seed in range(args.seeds):
                    inst = generate(num_nodes=nodes, num_agents=agents, density="moderate", seed=seed,
                                    **options)
                    result, _ = run(inst, "astar", time_limit=args.astar_limit,
                                    memory_budget=args.memory_budget)
                    if result is not None:
                        solved += 1
                        times.append(result.time_s)
                        expanded.append(result.stats["expanded"])
                print(f"| {variant} | {nodes} | {agents} | {solved}/{args.seeds} | "
                      f"{fmt(statistics.median(times)) if solved == args.seeds else '--'} | "
                      f"{fmt(max(times)) if times else '--'} | "
                      f"{statistics.median(expanded) if expanded else '--'} |", flush=True)
                if solved < args.seeds:
                    break
                largest[variant] = max(largest.get(variant, (0, 0)), (nodes, agents), key=lambda c: c[0] * 100 + c[1])
    print()
    for variant, (nodes, agents) in largest.items():
        print(f"- {variant}: largest cell with every instance solved within {args.astar_limit:g} s: "
              f"{nodes} nodes, {agents} agents (of those tried)")
    print()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tables", default="grid,paper,scale", help="comma list of grid, paper, scale")
    parser.add_argument("--quick", action="store_true", help="small sizes only, 3 seeds")
    parser.add_argument("--seeds", type=int, default=None, help="instances per cell (default 5; 3 with --quick)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per paper graph")
    parser.add_argument("--jsg-limit", type=float, default=30.0, help="jsg seconds per instance")
    parser.add_argument("--jsg-repeat-below", type=float, default=5.0,
                        help="repeat jsg on a paper graph only when one run is faster than this")
    parser.add_argument("--astar-limit", type=float, default=60.0, help="astar seconds per instance")
    parser.add_argument("--memory-budget-gib", type=float, default=3.0, help="astar memory budget")
    args = parser.parse_args(argv)
    args.seeds = args.seeds or (3 if args.quick else 5)
    args.memory_budget = int(args.memory_budget_gib * 2**30)
    tables = [t.strip() for t in args.tables.split(",") if t.strip()]
    unknown = set(tables) - {"grid", "paper", "scale"}
    if unknown:
        parser.error(f"unknown tables: {', '.join(sorted(unknown))}")

    command = " ".join(["python benchmarks/solvers.py", *(sys.argv[1:] if argv is None else argv)])
    print(f"Command: `{command}`\n")
    print(f"Machine: {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), "
          f"{platform.system()} {platform.release()}; Python {platform.python_version()}, "
          f"numpy {np.__version__}, scipy {scipy.__version__}\n")
    started = time.perf_counter()
    for table in tables:
        {"grid": grid_table, "paper": paper_table, "scale": scale_table}[table](args)
    print(f"Total benchmark wall time: {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
