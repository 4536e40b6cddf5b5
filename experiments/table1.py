"""The seed's Table I and Fig. 2 on its own graphs: time and optimality of jsg, astar, qlearning and ppo-mlp."""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from gnncoord import load_instances
from gnncoord.arguments import add_engine_arguments, executor_from_args, stops_on_interrupt
from gnncoord.executor import ExecutorError
from gnncoord.files import atomic_write_bytes, atomic_write_text
from gnncoord.instance import InstanceError
from gnncoord.methods import BudgetExceeded, solve

ROOT = Path(__file__).resolve().parents[1]
GRAPHS = ROOT.parent / "shared" / "benchmarks" / "paper_graphs.jsonl"
OUT = ROOT / "docs" / "results"
METHODS = ("naive", "jsg", "astar", "qlearning", "ppo-mlp")
LEARNED = ("qlearning", "ppo-mlp")
FIELDS = ("density", "nodes", "agents", "method", "status", "time_s", "cost", "optimal_cost", "optimality",
          "published_time_s")

#: The seed's Table I (seconds on the authors' machine; None = "--", no solution), from
#: ../shared/benchmarks/README.md: (density, nodes) -> {agents: (JSG, Q, PPO)}.
PUBLISHED = {
    ("sparse", 5): {2: (0.001, 1.228, 58.39), 3: (0.037, 2.863, 83.66), 4: (1.093, 9.978, 88.74)},
    ("sparse", 10): {2: (0.014, 3.654, 81.39), 3: (1.494, 10.35, 226.2), 4: (157.7, 102.7, 355.8)},
    ("sparse", 15): {2: (0.057, 5.922, 201.02), 3: (14.88, 27.88, 326.4), 4: (3652, None, 962.2)},
    ("sparse", 20): {2: (0.172, 13.86, 560.3), 3: (80.16, 45.31, 701.5), 4: (None, None, 1045)},
    ("sparse", 25): {2: (0.394, None, 730.5), 3: (281.0, None, 1432), 4: (None, None, None)},
    ("moderate", 5): {2: (0.002, 0.293, 56.97), 3: (0.052, 3.469, 74.03), 4: (1.689, 14.34, 88.21)},
    ("moderate", 10): {2: (0.022, 2.362, 66.17), 3: (3.007, 20.36, 146.3), 4: (600.5, 751.0, 352.2)},
    ("moderate", 15): {2: (0.088, 2.389, 189.6), 3: (25.49, 22.79, 317.7), 4: (9492, None, 949.4)},
    ("moderate", 20): {2: (0.277, 3.587, 531.0), 3: (160.04, 58.26, 683.3), 4: (None, None, 1032)},
    ("moderate", 25): {2: (0.641, 5.720, 677.5), 3: (571.1, 181.8, 1372), 4: (None, None, None)},
    ("dense", 5): {2: (0.002, 0.874, 57.32), 3: (0.072, 1.855, 72.44), 4: (0.072, 6.921, 89.71)},
    ("dense", 10): {2: (0.035, 1.963, 64.35), 3: (7.927, 15.11, 142.3), 4: (4312, 696.9, 344.8)},
    ("dense", 15): {2: (0.109, 6.671, 186.4), 3: (39.49, 129.1, 317.7), 4: (46455, None, 944.1)},
    ("dense", 20): {2: (0.433, 2.616, 646.2), 3: (481.4, 65.22, 677.5), 4: (None, None, 1018)},
    ("dense", 25): {2: (0.915, 5.192, 700.9), 3: (1660, 7821, 1349), 4: (None, None, None)},
}
PUBLISHED_COLUMN = {"jsg": 0, "qlearning": 1, "ppo-mlp": 2}
#: Table columns in order, with their short labels (naive is in the CSV and the figure only).
COLUMNS = (("jsg", "JSG"), ("astar", "A*"), ("qlearning", "Q"), ("ppo-mlp", "PPO"))


def published(density: str, nodes: int, agents: int, method: str):
    """The seed's time for this cell; "n/a" where the seed's table has no such graph or method."""
    row = PUBLISHED.get((density, nodes))
    if row is None or method not in PUBLISHED_COLUMN:
        return "n/a"
    return row[agents][PUBLISHED_COLUMN[method]]


def parse_overrides(text: str, method: str) -> dict:
    """A learner's config fields from a JSON object (ablations); ``ValueError`` naming what is wrong."""
    if not text:
        return {}
    overrides = json.loads(text)
    if not isinstance(overrides, dict):
        raise ValueError(f"expected a JSON object of {method} config fields, got {text!r}")
    if method == "ppo-mlp":
        from gnncoord.seed_learners.ppo_mlp import Args as config_class  # torch: imported only when asked for
    elif method == "sb3":
        from gnncoord.seed_learners.sb3_maskable import Args as config_class
    else:
        from gnncoord.seed_learners.qlearning import QLearningConfig as config_class
    try:
        config_class(**overrides)
    except TypeError as exc:
        raise ValueError(str(exc)) from None
    return overrides


#: The learners' ablation flags: (flag, method, an example value).
OVERRIDE_FLAGS = (("--qlearning-overrides", "qlearning", '{"initial_values": "flat"}'),
                  ("--ppo-overrides", "ppo-mlp", '{"exploring_starts": 0}'),
                  ("--sb3-overrides", "sb3", '{"ent_coef": 0.01}'))


def add_override_flags(parser: argparse.ArgumentParser, methods=("qlearning", "ppo-mlp")) -> None:
    for flag, method, example in OVERRIDE_FLAGS:
        if method in methods:
            parser.add_argument(flag, default="", help=f"{method} config fields as JSON, e.g. '{example}' (ablations)")


def read_override_flags(args: argparse.Namespace) -> dict | None:
    """``{method: overrides}`` from the flags :func:`add_override_flags` added; None after one ``error:`` line."""
    overrides = {}
    for flag, method, _ in OVERRIDE_FLAGS:
        text = getattr(args, flag[2:].replace("-", "_"), None)
        if text is None:
            continue
        try:
            overrides[method] = parse_overrides(text, method)
        except ValueError as exc:
            print(f"error: {flag}: {exc}", file=sys.stderr)
            return None
    return overrides


def run_cell(inst, method: str, cap: float, seed: int, overrides: dict | None = None) -> dict:
    try:
        extra = {"overrides": overrides} if overrides else {}
        result = solve(inst, method, time_limit=cap, seed=seed, **extra)
    except BudgetExceeded as exc:
        # time or memory budget: the seed's "--"; the message says which
        return {"status": "budget", "time_s": None, "cost": None, "note": str(exc)}
    if not result.reached:
        return {"status": "failed", "time_s": result.time_s, "cost": None}
    return {"status": "ok", "time_s": result.time_s, "cost": result.cost}


def run_cell_job(job: tuple) -> dict:
    """:func:`run_cell` on one (instance line, method, cap, seed, overrides) job, on any engine."""
    from gnncoord.instance import Instance

    line, method, cap, seed, overrides = job
    return run_cell(Instance.from_dict(line), method, cap, seed, overrides)


def load_done(path: Path) -> dict:
    if not path.exists():
        return {}
    with path.open() as f:
        return {(r["density"], int(r["nodes"]), int(r["agents"]), r["method"]): r for r in csv.DictReader(f)}


def write_csv(path: Path, rows: list[dict], fields: tuple[str, ...] = FIELDS) -> None:
    """``rows`` as CSV with the columns ``fields`` (extra keys ignored), written atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def optimality(cost: float, optimal: float) -> float:
    """Optimal cost / achieved cost, 4 decimals (1 for a zero-cost plan, which is then optimal)."""
    return 1.0 if cost == 0 else round(optimal / cost, 4)


def fmt_time(t) -> str:
    if t is None or t == "" or t == "n/a":
        return "n/a" if t == "n/a" else "--"
    t = float(t)
    return f"{t:.3f}" if t < 10 else f"{t:.1f}" if t < 1000 else f"{t:.0f}"


def cell_text(row: dict) -> str:
    """Our time; learned methods add their optimality when below 1 (the seed's "--" on no solution)."""
    if row["status"] != "ok":
        return "--"
    text = fmt_time(row["time_s"])
    opt = row["optimality"]
    if opt not in ("", None) and float(opt) < 0.995:
        text += f" ({float(opt):.2f})"
    return text


def markdown(rows: list[dict], args, elapsed: float) -> str:
    by_cell = {(r["density"], int(r["nodes"]), int(r["agents"]), r["method"]): r for r in rows}
    graphs = sorted({(r["density"], int(r["nodes"])) for r in rows},
                    key=lambda g: (("sparse", "moderate", "dense").index(g[0]), g[1]))
    agents = sorted({int(r["agents"]) for r in rows})
    present = {r["method"] for r in rows}
    columns = [(m, label, m in PUBLISHED_COLUMN) for m, label in COLUMNS if m in present]
    header = ["graph", "nodes"]
    for N in agents:
        for _, label, pub in columns:
            header += [f"{label} {N}", *([f"{label} {N} pub"] if pub else [])]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for density, nodes in graphs:
        cells = [density, str(nodes)]
        for N in agents:
            for method, _, pub in columns:
                row = by_cell.get((density, nodes, N, method))
                cells.append(cell_text(row) if row else "")
                if pub:
                    cells.append(fmt_time(published(density, nodes, N, method)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary(rows: list[dict]) -> list[str]:
    """Counts of solved cells, cells the seed solved that we did not, and faster/slower than published."""
    out = []
    present = {r["method"] for r in rows}
    for method in [m for m, _ in COLUMNS if m in present]:
        mine = [r for r in rows if r["method"] == method]
        solved = [r for r in mine if r["status"] == "ok"]
        line = f"- **{method}**: {len(solved)}/{len(mine)} cells solved"
        if method in LEARNED and solved:
            opts = [float(r["optimality"]) for r in solved if r["optimality"] not in ("", None)]
            exact = sum(o >= 0.995 for o in opts)
            line += f", {exact} of them at the optimum, mean optimality over solved cells {sum(opts) / len(opts):.3f}"
        if method in PUBLISHED_COLUMN:
            pub = [(r, r["published_time_s"]) for r in mine if r["published_time_s"] not in ("n/a", "", "None", None)]
            seed_solved = [(r, float(p)) for r, p in pub]
            missed = [r for r, _ in seed_solved if r["status"] != "ok"]
            both = [(float(r["time_s"]), p) for r, p in seed_solved if r["status"] == "ok"]
            faster = sum(t < p for t, p in both)
            extra = sum(1 for r in mine if r["status"] == "ok" and r["published_time_s"] in ("None", "", None))
            line += (f"; the seed solved {len(seed_solved)} of these cells, we solved {len(both)} of those "
                     f"({faster} faster, {len(both) - faster} slower than published)")
            if missed:
                line += ", missed: " + ", ".join(f"{r['density']}-{r['nodes']}/{r['agents']}" for r in missed)
            if extra:
                line += f"; we solved {extra} cell(s) the seed reported as \"--\""
        out.append(line + ".")
    return out


def current_commit(tree: Path | None = None) -> str:
    """The short commit of the checkout at ``tree`` (this one by default), read when a run starts (the code it
    measures), with ``+uncommitted`` when tracked files differ from it (the run measured code no commit holds);
    "unknown" outside git."""
    tree = ROOT if tree is None else tree
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True,
                              text=True).stdout.strip()
        changed = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=tree,
                                 capture_output=True, text=True).stdout.strip()
    except OSError:
        return "unknown"
    return (head + "+uncommitted" if changed else head) if head else "unknown"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} logical cores, Python {platform.python_version()}, {platform.system()}"


def figure2(rows: list[dict], path: Path) -> None:
    """Optimality versus 1 / solution time (log x), 4 agents, 10- and 15-node graphs, one panel each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    markers = {"sparse": "o", "moderate": "s", "dense": "^"}
    colours = {"naive": "tab:gray", "jsg": "tab:blue", "astar": "tab:green", "qlearning": "tab:orange",
               "ppo-mlp": "tab:red"}
    for ax, nodes in zip(axes, (10, 15)):
        for r in rows:
            if int(r["nodes"]) != nodes or int(r["agents"]) != 4 or r["method"] not in colours:
                continue
            if r["status"] == "budget" or r["time_s"] in ("", None):
                continue  # no answer and no time: nothing to place
            ax.scatter(1.0 / max(float(r["time_s"]), 1e-6), float(r["optimality"] or 0.0), s=60,
                       color=colours[r["method"]], marker=markers[r["density"]], alpha=0.85, edgecolors="k")
        ax.set_xscale("log")
        ax.set_title(f"{nodes}-node graphs, 4 agents")
        ax.set_xlabel("1 / solution time (1/s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("optimality (optimal cost / cost)")
    handles = [plt.Line2D([], [], color=c, marker="o", linestyle="", label=m) for m, c in colours.items()]
    handles += [plt.Line2D([], [], color="k", marker=mk, linestyle="", markerfacecolor="none", label=d)
                for d, mk in markers.items()]
    fig.legend(handles=handles, loc="lower center", ncol=8, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


@stops_on_interrupt("the finished graphs are kept in the CSV; continue with --resume")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--graphs", default=str(GRAPHS), help="JSON Lines of the seed's graphs")
    parser.add_argument("--cap", type=float, default=30.0, help="per-cell time cap (s) for jsg and the learners")
    parser.add_argument("--astar-cap", type=float, default=60.0, help="per-cell time cap (s) for astar")
    parser.add_argument("--ppo-cap", type=float, default=None, help="per-cell time cap (s) for ppo-mlp (default: --cap)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the learned methods")
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset")
    parser.add_argument("--max-nodes", type=int, default=None, help="only graphs up to this size (quick runs)")
    parser.add_argument("--out", default=str(OUT))
    parser.add_argument("--resume", action="store_true", help="keep cells already in the CSV")
    parser.add_argument("--redo", default="", help="with --resume: comma-separated methods measured again anyway")
    add_override_flags(parser)
    add_engine_arguments(parser, default_workers=1, what="cells (default 1: the table is of times, measured one "
                         "at a time)")
    parser.add_argument("--note", default="", help="a sentence added to table1.md (e.g. how a resumed table was measured)")
    args = parser.parse_args(argv)
    overrides = read_override_flags(args)
    if overrides is None:
        return 2
    out = Path(args.out)
    csv_path = out / "table1.csv"
    redo = {m for m in args.redo.split(",") if m}
    existing = load_done(csv_path) if args.resume else {}
    done = {k: v for k, v in existing.items() if k[3] not in redo}
    methods = [m for m in args.methods.split(",") if m]
    started, commit = time.perf_counter(), current_commit()
    rows: list[dict] = []
    try:
        graphs = [inst for inst in load_instances(args.graphs)
                  if args.max_nodes is None or inst.num_nodes <= args.max_nodes]
    except InstanceError as exc:
        print(f"error: --graphs {exc}", file=sys.stderr)
        return 2
    keys = [(inst.meta.get("density"), inst.num_nodes, inst.num_agents) for inst in graphs]
    measured_methods = ("astar", *[m for m in methods if m != "astar"])  # astar first: its cost is the optimum
    todo = [(g, method) for g, key in enumerate(keys) for method in measured_methods if (*key, method) not in done]
    jobs = [(graphs[g].to_dict(), method, {"astar": args.astar_cap, "ppo-mlp": args.ppo_cap or args.cap}.get(
        method, args.cap), args.seed, overrides.get(method)) for g, method in todo]
    try:
        engine = executor_from_args(args)
    except ExecutorError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    measured_cells = iter(zip(todo, engine.imap(run_cell_job, jobs, desc="table1", progress=False)))
    with engine:
        for g, (density, nodes, agents) in enumerate(keys):
            cell_rows = {}
            for method in measured_methods:
                key = (density, nodes, agents, method)
                if key in done:
                    cell_rows[method] = done[key]
                    continue
                (job_graph, job_method), res = next(measured_cells)  # results arrive in job order
                assert (job_graph, job_method) == (g, method)
                cell_rows[method] = {"density": density, "nodes": nodes, "agents": agents, "method": method,
                                     "published_time_s": published(density, nodes, agents, method), **res}
                print(f"{density:8s} n={nodes:2d} N={agents} {method:9s} {res['status']:6s} "
                      f"t={fmt_time(res['time_s'])} cost={res['cost']}", flush=True)
            optimal = next((cell_rows[m]["cost"] for m in ("astar", "jsg") if m in cell_rows
                            and cell_rows[m]["status"] == "ok"), None)
            for method in methods:
                row = cell_rows[method]
                row["optimal_cost"] = "" if optimal in (None, "") else optimal
                if optimal in (None, ""):
                    row["optimality"] = ""
                elif row["status"] != "ok":
                    row["optimality"] = 0.0
                else:
                    row["optimality"] = optimality(float(row["cost"]), float(optimal))
                rows.append(row)
            # After every graph, with the earlier run's cells not yet revisited: an interrupted run loses nothing.
            measured = {(r["density"], int(r["nodes"]), int(r["agents"]), r["method"]) for r in rows}
            write_csv(csv_path, rows + [r for k, r in existing.items() if k not in measured])
    args.engine = engine.description
    elapsed = time.perf_counter() - started
    reused = sum(1 for r in rows if (r["density"], int(r["nodes"]), int(r["agents"]), r["method"]) in done)
    given = sys.argv[1:] if argv is None else argv
    shown = [a for i, a in enumerate(given) if a != "--note" and (i == 0 or given[i - 1] != "--note")]
    command = "python experiments/table1.py " + " ".join(shown) + (" --note ..." if args.note else "")
    text = [
        "# Table I of the seed, reproduced on its own graphs",
        "",
        "Generated by `experiments/table1.py`; numbers from one run, nothing edited by hand.",
        "",
        f"- Command: `{command.strip()}` (commit {commit}, wall time of the run {elapsed / 60:.1f} min).",
        *([f"- {reused} of {len(rows)} cells reused from an earlier run's table1.csv (`--resume`). {args.note}"]
          if reused else ([f"- {args.note}"] if args.note else [])),
        f"- Machine: {machine()}; cells measured on {args.engine}.",
        f"- Time cap per cell: {args.cap:g} s for jsg and qlearning, {args.ppo_cap or args.cap:g} s for ppo-mlp, "
        f"{args.astar_cap:g} s for astar; "
        "\"--\" = no solution within the cap or the memory budget (as the seed's \"--\"), or a greedy "
        "rollout that never reached the goals.",
        "- Learned methods (`qlearning`, `ppo-mlp`, seed "
        f"{args.seed}): time is training plus inference; the figure in parentheses is the optimality "
        "(optimal cost / achieved cost) where below 1. JSG and A* are exact.",
        "- `pub` columns: the seed's published times (seconds) **on the authors' machine, a different "
        "machine**: compare orders of magnitude, not digits. `n/a`: the seed's table has no 30-node rows.",
        "- Optimal costs from astar (jsg where astar ran out of budget). Full data: `table1.csv`.",
        "",
        markdown(rows, args, elapsed),
        "",
        "## Headline",
        "",
        *summary(rows),
        "",
        "Fig. 2 of the seed (optimality versus 1 / solution time, 4 agents, 10- and 15-node graphs): "
        "![fig2](fig2.png). Marker shape = density; a method absent from a panel ran out of budget there.",
        "",
    ]
    atomic_write_text(out / "table1.md", "\n".join(text))
    figure2(rows, out / "fig2.png")
    print(f"wrote {out / 'table1.md'}, {csv_path}, {out / 'fig2.png'} in {elapsed / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
