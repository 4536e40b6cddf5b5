"""mip as an exact method of a different kind: its proofs against astar's optima on small instances, and
where its dual bound beats the baseline bound.

    python benchmarks/mip_small.py --count 24 --time-limit 10
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

from gnncoord.executor import open_executor
from gnncoord.files import atomic_write_text
from gnncoord.generator import generate
from gnncoord.methods import solve
from gnncoord.solvers.bounds import baseline_lower_bound

ROOT = Path(__file__).resolve().parents[1]
SEED_BASE = 60_000


def instance(i: int):
    """Small instances: 10-20 nodes, 2-4 agents, shared or per-agent goals, free or paid support."""
    nodes, agents = (10, 15, 20)[i % 3], (2, 3, 4)[(i // 3) % 3]
    return generate(num_nodes=nodes, num_agents=agents, density=("moderate", "dense")[(i // 9) % 2],
                    seed=SEED_BASE + i, common_endpoints=i % 2 == 0, support="neighbors", cost_jitter=0.3,
                    support_cost=(0.0, 0.2)[(i // 2) % 2])


def run(job: tuple[int, float]) -> dict:
    i, limit = job
    inst = instance(i)
    exact = solve(inst, "astar")
    mip = solve(inst, "mip", time_limit=limit)
    return {"i": i, "nodes": inst.num_nodes, "agents": inst.num_agents, "paid": inst.support_cost > 0,
            "optimum": exact.cost, "baseline": baseline_lower_bound(inst), "mip_cost": mip.cost,
            "mip_bound": mip.lower_bound, "mip_optimal": mip.optimal, "mip_time": mip.time_s}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=24)
    parser.add_argument("--time-limit", type=float, default=10.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=str(ROOT / "docs" / "results" / "mip_small.md"))
    args = parser.parse_args(argv)
    if args.count < 1 or not args.time_limit > 0 or args.workers < 1:
        print("error: --count and --workers must be >= 1 and --time-limit > 0", file=sys.stderr)
        return 2
    with open_executor(args.workers) as engine:
        rows = engine.map(run, [(i, args.time_limit) for i in range(args.count)], desc="mip")
    proved = [r for r in rows if r["mip_optimal"]]
    agree = [r for r in proved if abs(r["mip_cost"] - r["optimum"]) <= 1e-6 * max(1.0, r["optimum"])]
    above = [r for r in rows if r["mip_bound"] > r["baseline"] * (1 + 1e-9)]
    valid = all(r["mip_bound"] <= r["optimum"] + 1e-9 and r["mip_cost"] >= r["optimum"] - 1e-9 for r in rows)
    out = ["# mip on small instances, against astar", "",
           f"`python benchmarks/mip_small.py {' '.join(sys.argv[1:])}` on {platform.processor() or platform.machine()}, "
           f"{os.cpu_count()} cores, {args.workers} at a time; seeds {SEED_BASE}..{SEED_BASE + args.count - 1} "
           "(10-20 nodes, 2-4 agents, shared or per-agent goals, c' 0 or 0.2).", "",
           f"- mip proved optimality on {len(proved)} of {len(rows)}; its optimum equals astar's on "
           f"{len(agree)} of those {len(proved)}.",
           f"- Every mip bound <= the optimum and every mip cost >= it: {'yes' if valid else 'NO'}.",
           f"- Its dual bound beats the baseline bound on {len(above)} of {len(rows)} instances.", "",
           "| seed | nodes | agents | c' | optimum | baseline bound | mip cost | mip bound | proved | time (s) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {SEED_BASE + r['i']} | {r['nodes']} | {r['agents']} | {0.2 if r['paid'] else 0} | "
                   f"{r['optimum']:.4g} | {r['baseline']:.4g} | {r['mip_cost']:.4g} | {r['mip_bound']:.4g} | "
                   f"{'yes' if r['mip_optimal'] else 'no'} | {r['mip_time']:.2f} |")
    text = "\n".join(out) + "\n"
    atomic_write_text(args.out, text)
    print(text)
    return 0 if valid else 1


if __name__ == "__main__":
    sys.exit(main())
