"""The demo job: generate a few instances, solve each with every method, print a table, draw one."""

from __future__ import annotations

import json
from pathlib import Path

from .generator import generate
from .instance import atomic_write_text
from .render import render_instance
from .solvers import SOLVERS, BudgetExceeded, SolverInputError, solve

DEMO_CELLS = [(5, 2, "sparse"), (8, 2, "moderate"), (10, 3, "dense"), (15, 2, "dense"), (15, 3, "moderate")]


def run_demo(out_dir: str | Path = "runs/demo", seed: int = 0, time_limit: float = 30.0) -> list[dict]:
    """Solve the demo cells with every method; returns the rows it printed."""
    out_dir = Path(out_dir)
    rows = []
    for i, (n, k, density) in enumerate(DEMO_CELLS):
        inst = generate(num_nodes=n, num_agents=k, density=density, seed=seed + i)
        results = {}
        for method in SOLVERS:
            try:
                results[method] = solve(inst, method, time_limit=time_limit, seed=seed)
            except SolverInputError:
                continue  # e.g. cjsg is for two agents only
            except BudgetExceeded as exc:
                rows.append({"instance": inst.name, "method": method, "error": str(exc)})
        best = min(r.cost for r in results.values() if r.optimal)
        for method, r in results.items():
            ratio = 1.0 if best == r.cost == 0 else best / r.cost
            rows.append({"instance": f"{inst.name}-s{seed + i}", "method": method, "cost": r.cost,
                         "steps": r.steps, "optimal": r.optimal, "optimality": ratio, "time_s": r.time_s})
        if i == len(DEMO_CELLS) - 1:
            shown = min((r for r in results.values() if r.optimal), key=lambda r: r.time_s)
            render_instance(inst, shown.plan, out_dir / "instance.png",
                            title=f"{inst.name}: {shown.method} plan, cost {shown.cost:g}")

    header = f"{'instance':<28} {'method':<7} {'cost':>7} {'steps':>5} {'optimality':>10} {'time (s)':>9}"
    print(header)
    print("-" * len(header))
    for row in rows:
        if "error" in row:
            print(f"{row['instance']:<28} {row['method']:<7} {row['error']}")
        else:
            print(f"{row['instance']:<28} {row['method']:<7} {row['cost']:>7.3g} {row['steps']:>5} "
                  f"{row['optimality']:>10.3f} {row['time_s']:>9.4f}")
    atomic_write_text(out_dir / "results.json", json.dumps(rows, indent=1) + "\n")
    print(f"\nwrote {out_dir / 'results.json'} and {out_dir / 'instance.png'}")
    return rows
