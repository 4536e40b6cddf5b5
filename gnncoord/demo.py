"""The demo job: generate a few instances, solve each with every method, print a table, draw one, animate two plans."""

from __future__ import annotations

import json
from pathlib import Path

from .families import generate_family
from .files import atomic_write_text
from .generator import generate
from .methods import METHODS, BudgetExceeded, SolverInputError, solve
from .render import render_instance

DEMO_CELLS = [(5, 2, "sparse"), (8, 2, "moderate"), (10, 3, "dense"), (15, 2, "dense"), (15, 3, "moderate")]
#: The animated instance: a roadmap (it has a map to draw) with four agents, half heading for one goal hub.
ANIMATION_CELL = ("roadmap", 24, 4)
#: The methods animated side by side: the naive plan beside the shipped policy's greedy plan.
ANIMATION_METHODS = ("naive", "gnn")


def _row(name: str, method: str, result=None, error: str | None = None, best: float | None = None) -> dict:
    """One table row: a solved method with its optimality ratio, or a failure with its reason."""
    if result is None or not result.reached:
        reason = error or "no plan: the rollout never reached the goals"
        return {"instance": name, "method": method, "error": reason,
                "time_s": None if result is None else result.time_s}
    if best is None:
        ratio = None
    else:
        ratio = 1.0 if best == result.cost == 0 else best / result.cost
    return {"instance": name, "method": method, "cost": result.cost, "steps": result.steps,
            "optimal": result.optimal, "optimality": ratio, "lower_bound": result.lower_bound,
            "time_s": result.time_s}


def run_demo(out_dir: str | Path = "runs/demo", seed: int = 0, time_limit: float = 30.0,
             methods: list[str] | None = None) -> list[dict]:
    """Solve the demo cells with every method (or ``methods``); returns the rows it printed.

    A method that cannot take an instance, runs out of budget or never reaches the goals is a row
    saying so; the optimality ratio is against the best proved-optimal cost of the cell.
    """
    out_dir = Path(out_dir)
    methods = list(METHODS) if methods is None else methods
    rows = []
    for i, (n, k, density) in enumerate(DEMO_CELLS):
        inst = generate(num_nodes=n, num_agents=k, density=density, seed=seed + i)
        name = f"{inst.name}-s{seed + i}"
        results, errors = {}, {}
        for method in methods:
            try:
                # gnn would spend the whole limit sampling: the demo shows its greedy decode
                limit = None if method == "gnn" else time_limit
                results[method] = solve(inst, method, time_limit=limit, seed=seed)
            except SolverInputError as exc:  # e.g. cjsg is for two agents only
                errors[method] = f"not applicable: {exc}"
            except BudgetExceeded as exc:
                errors[method] = str(exc)
        proved = [r.cost for r in results.values() if r.reached and r.optimal]
        best = min(proved) if proved else None
        for method in methods:
            rows.append(_row(name, method, results.get(method), errors.get(method), best))
        if i == len(DEMO_CELLS) - 1:
            shown = min((r for r in results.values() if r.reached), key=lambda r: (not r.optimal, r.time_s))
            render_instance(inst, shown.plan, out_dir / "instance.png",
                            title=f"{inst.name}: {shown.method} plan, cost {shown.cost:g}")

    header = f"{'instance':<28} {'method':<9} {'cost':>7} {'steps':>5} {'optimality':>10} {'time (s)':>9}"
    print(header)
    print("-" * len(header))
    for row in rows:
        if "error" in row:
            print(f"{row['instance']:<28} {row['method']:<9} failed: {row['error']}")
        else:
            ratio = "-" if row["optimality"] is None else f"{row['optimality']:.3f}"
            print(f"{row['instance']:<28} {row['method']:<9} {row['cost']:>7.3g} {row['steps']:>5} "
                  f"{ratio:>10} {row['time_s']:>9.4f}")
    atomic_write_text(out_dir / "results.json", json.dumps(rows, indent=1) + "\n")
    animation = out_dir / "side_by_side.gif"
    caption = animate_methods(animation, seed=seed)
    print(f"\n{caption}")
    print(f"\nwrote {out_dir / 'results.json'}, {out_dir / 'instance.png'} and {animation}")
    return rows


def animate_methods(out_path: str | Path, seed: int = 0, methods=ANIMATION_METHODS, size: int = 420) -> str:
    """Animate :data:`ANIMATION_CELL`'s instance of ``seed`` under ``methods`` side by side; returns a caption."""
    # imported on use: the animation loads matplotlib and Pillow
    from .animate import Panel, animate, timeline

    family, nodes, agents = ANIMATION_CELL
    inst = generate_family(family, nodes, agents, seed)
    results = [solve(inst, method) for method in methods]
    panels = [Panel(f"{r.method}: cost {r.cost:.2f}", timeline(inst, r.plan)) for r in results]
    frames = animate(inst, panels, out_path, fps=1.5, title=f"{inst.name}, seed {seed}", size=size)
    return (f"animated {inst.name} (seed {seed}): " + ", ".join(f"{r.method} cost {r.cost:.2f} in {r.steps} steps"
                                                                 for r in results) + f"; {frames} frames")
