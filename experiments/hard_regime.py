"""Every method at fixed wall-clock budgets on data/hard: gaps to the best proved bound, a table and a figure.

A run is one (instance, method, budget). Besides the classical solvers, the learned policy runs as
``gnn`` (its greedy decode alone), ``gnn-sample``, ``gnn-beam`` and ``gnn-lns`` (``solve --method gnn
--search ...``), each stopped at the budget and never worse than naive, from ``--checkpoint``
(default ``models/default``; recorded in every gnn row). Its gap is ``cost / LB``, where ``LB`` is the instance's
strongest proof: the larger of the bound stored in its data/hard line and every bound any run of
this experiment proved on it. A method without a plan (``astar`` out of budget) counts as a
failure: it is not in the mean gap, and it is never "no worse than naive". Rows are appended to a
CSV as runs finish, so an interrupted run resumes where it stopped (``--resume``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

# experiments/ is on sys.path when a script here runs
from table1 import current_commit, machine

from gnncoord.arguments import add_engine_arguments, executor_from_args, stops_on_interrupt
from gnncoord.benchmarking import BENCH_METHODS
from gnncoord.executor import ExecutorError
from gnncoord.files import atomic_write_text
from gnncoord.instance import InstanceError, load_instances
from gnncoord.methods import METHODS as REGISTRY
from gnncoord.methods import BudgetExceeded, solve

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "hard"
OUT = ROOT / "docs" / "results"
#: The learned policy's methods: ``solve --method gnn`` with this ``search`` (``greedy``: the greedy decode alone;
#: ``lns-without-policy``: the ablation), as the benchmark names them.
GNN_METHODS = {name: options["search"] for name, (solver, options) in BENCH_METHODS.items() if solver == "gnn"}
METHODS = ("naive", "astar", "focal", "subteam", "mip", *GNN_METHODS)
DEFAULT_CHECKPOINT = "models/default"
#: ``checkpoint`` came last, so a CSV written before it still resumes (rows follow the file's own header).
FIELDS = ("cell", "nodes", "agents", "family", "index", "method", "budget_s", "cost", "lower_bound", "optimal",
          "time_s", "time_to_best_s", "trace", "error", "commit", "checkpoint")


def parse_cell(text: str) -> tuple[int, int]:
    try:
        nodes, agents = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"a cell is NODESxAGENTS, e.g. 100x16, got {text!r}") from None
    return nodes, agents


def parse_only(text: str) -> tuple[float, list[tuple[int, int]]]:
    budget, _, cells = text.partition("=")
    try:
        value = float(budget)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--only takes BUDGET=CELL,CELL..., got {text!r}") from None
    return value, [parse_cell(c) for c in cells.split(",") if c]


def run_one(job: tuple[dict, str, float, str, str]) -> dict:
    """One (instance, method, budget) run, as a CSV row that names the commit (and checkpoint) it measured."""
    from gnncoord.instance import Instance

    line, method, budget, commit, checkpoint = job
    inst = Instance.from_dict(line)
    row = {"cell": f"{inst.num_nodes}x{inst.num_agents}", "nodes": inst.num_nodes, "agents": inst.num_agents,
           "family": line.get("family", ""), "index": line.get("index", ""), "method": method, "budget_s": budget,
           "commit": commit, "checkpoint": checkpoint if method in GNN_METHODS else ""}
    started = time.perf_counter()
    try:
        if method in GNN_METHODS:
            result = solve(inst, "gnn", time_limit=budget, search=GNN_METHODS[method],
                           checkpoint=checkpoint_path(checkpoint))
        else:
            result = solve(inst, method, time_limit=budget)
    except BudgetExceeded as exc:
        return {**row, "cost": "", "lower_bound": "" if exc.lower_bound is None else exc.lower_bound,
                "optimal": False, "time_s": round(time.perf_counter() - started, 3), "time_to_best_s": "",
                "trace": "", "error": str(exc)}
    trace = result.stats.get("trace") or [(round(result.time_to_best_s, 4), result.cost)]
    return {**row, "cost": result.cost, "lower_bound": result.lower_bound, "optimal": result.optimal,
            "time_s": round(result.time_s, 3), "time_to_best_s": round(result.time_to_best_s, 3),
            "trace": json.dumps(trace), "error": ""}


def checkpoint_path(text: str) -> Path:
    """``--checkpoint`` as a path: relative ones from the current folder, else from the repository root."""
    path = Path(text)
    return path if path.is_absolute() or path.exists() else ROOT / path


def key(row: dict) -> tuple:
    return (row["cell"], str(row["index"]), row["method"], float(row["budget_s"]))


def job_key(job: tuple) -> tuple:
    """:func:`key` of the row a job will write."""
    line, method, budget = job[:3]
    return key({"cell": f"{line['num_nodes']}x{len(line['starts'])}", "index": line.get("index", ""),
                "method": method, "budget_s": budget})


def load_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def append_row(path: Path, row: dict) -> None:
    """Append ``row``; an existing file keeps its own columns (one from before a column was added resumes)."""
    new = not path.exists()
    fields = FIELDS
    if not new:
        with path.open() as f:
            fields = next(csv.reader(f), None) or FIELDS
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
        if new:
            writer.writeheader()
        writer.writerow(row)


# ---------------------------------------------------------------------- summaries
def number(x) -> float | None:
    return None if x in ("", None) else float(x)


def best_bounds(rows: list[dict], lines: dict) -> dict:
    """Per instance, the strongest lower bound proved anywhere (data/hard line or any run)."""
    best = {k: float(line["lower_bound"]) for k, line in lines.items()}
    for r in rows:
        lb = number(r["lower_bound"])
        k = (r["cell"], str(r["index"]))
        if lb is not None and lb > best.get(k, -math.inf):
            best[k] = lb
    return best


def summarise(rows: list[dict], bounds: dict, naive: dict) -> dict:
    """``(cell, method, budget) -> stats`` over the instances of the cell."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["cell"], r["method"], float(r["budget_s"])), []).append(r)
    out = {}
    for k, mine in groups.items():
        gaps, no_worse, best_times = [], 0, []
        for r in mine:
            cost = number(r["cost"])
            inst = (r["cell"], str(r["index"]))
            if cost is None:
                continue
            gaps.append(cost / bounds[inst])
            no_worse += cost <= naive[inst] + 1e-9
            best_times.append(float(r["time_to_best_s"]))
        out[k] = {"instances": len(mine), "solved": len(gaps),
                  "mean_gap": statistics.fmean(gaps) if gaps else None, "worst_gap": max(gaps) if gaps else None,
                  "no_worse": no_worse / len(mine), "time_to_best": statistics.median(best_times) if best_times else None,
                  "optimal": sum(r["optimal"] in (True, "True") for r in mine)}
    return out


def fmt(stats: dict | None) -> str:
    if stats is None:
        return ""
    if stats["mean_gap"] is None:
        return f"no plan (0/{stats['instances']})"
    fail = "" if stats["solved"] == stats["instances"] else f", {stats['solved']}/{stats['instances']} with a plan"
    return (f"{stats['mean_gap']:.3f} / {stats['worst_gap']:.3f} / {100 * stats['no_worse']:.0f}% / "
            f"{stats['time_to_best']:.2f}{fail}")


def markdown(rows, summary, cells, methods, budgets, args, elapsed, commit) -> str:
    lines = ["# The hard regime: every method at 1, 10 and 60 s on data/hard", "",
             "Generated by `experiments/hard_regime.py`; numbers from one run, nothing edited by hand.", "",
             f"- Report written by `python experiments/hard_regime.py {' '.join(sys.argv[1:])}` at commit {commit} "
             f"({elapsed / 60:.1f} min of wall time for the runs it made). Rows by the commit that measured them: "
             + ", ".join(f"{c}: {k}" for c, k in sorted(Counter(r.get("commit") or "unknown" for r in rows).items()))
             + " (`--resume` keeps earlier rows).",
             f"- Machine: {machine()}; runs on {args.engine}, each method single-threaded.",
             "- Instances: `data/hard/` (`gnncoord make-eval-set --hard`): per cell one roadmap, one obstacle grid "
             "and one random graph with paid support (c' = 0.2); per-agent starts and goals with shared hubs.",
             "- Gap = cost / LB, LB the instance's strongest proved lower bound (its data/hard label or any bound "
             "proved in this run). A method with no plan (astar out of budget) is a failure, left out of the gap "
             "and never counted as no worse than naive.",
             "- Each entry: **mean gap / worst gap / share of instances no worse than naive / median time to best "
             "(s)**.", ""]
    if any(m in GNN_METHODS for m in methods):
        lines[-1:-1] = [f"- GNN methods (`gnn` = the greedy decode, `gnn-sample` / `gnn-beam` / `gnn-lns` = `solve "
                        f"--method gnn --search ...`): checkpoint `{args.checkpoint}`, CPU inference (the policy's "
                        "loading is not timed); each starts from the naive plan, and a decode the budget stops is "
                        "completed naively."]
    for budget in budgets:
        shown = [c for c in cells if any((c, m, budget) in summary for m in methods)]
        if not shown:
            continue
        lines += [f"## Budget {budget:g} s", "", "| cell (nodes x agents) | " + " | ".join(methods) + " | best method |",
                  "|---|" + "---|" * (len(methods) + 1)]
        for c in shown:
            entries = [summary.get((c, m, budget if m != "naive" else 0.0)) for m in methods]
            ranked = [(s["mean_gap"], m) for s, m in zip(entries, methods)
                      if s and s["mean_gap"] is not None and s["solved"] == s["instances"]]
            best = min(ranked)[1] if ranked else ""
            lines.append(f"| {c} | " + " | ".join(fmt(s) for s in entries) + f" | {best} |")
        lines.append("")
    return "\n".join(lines) + "\n"


#: Issue 14's targets: (cell, budget, mean gap at most).
TARGETS = (("100x16", 10.0, 1.10), ("200x32", 10.0, 1.15), ("100x16", 1.0, 1.20))


def _best(summary: dict, cell: str, budget: float, methods) -> tuple[float, str] | None:
    """The lowest mean gap among ``methods`` that planned every instance of the cell at the budget."""
    ranked = sorted((s["mean_gap"], m) for m in methods for s in [summary.get((cell, m, budget))]
                    if s and s["mean_gap"] is not None and s["solved"] == s["instances"])
    return ranked[0] if ranked else None


def target_report(summary: dict, methods: list[str]) -> list[str]:
    """Each target against the best single method of its cell and budget."""
    out = ["## Targets (issue 14)", "", "| cell | budget | target mean gap | best method | its mean gap | met | "
           "no worse than naive |", "|---|---|---|---|---|---|---|"]
    for cell, budget, target in TARGETS:
        best = _best(summary, cell, budget, [m for m in methods if m != "naive"])
        if best is None:
            out.append(f"| {cell} | {budget:g} s | {target:.2f} | not run | | | |")
            continue
        gap, method = best
        stats = summary[(cell, method, budget)]
        out.append(f"| {cell} | {budget:g} s | {target:.2f} | {method} | {gap:.3f} | {'yes' if gap <= target else 'no'} "
                   f"| {100 * stats['no_worse']:.0f}% |")
    return out + [""]


def policy_report(summary: dict, methods: list[str], cells: list[str], budgets: list[float]) -> list[str]:
    """The learned methods against the classical ones per cell and budget, and issue 16's targets."""
    learned = [m for m in methods if m.startswith("gnn")]
    classical = [m for m in methods if not m.startswith("gnn") and m != "naive"]
    if not learned or not classical:
        return []
    out = ["## The policy against the classical methods", "",
           "Per cell and budget: the best learned method (`gnn*`) and the best classical one (`naive` aside), by mean gap.",
           "", "| cell | budget | best learned | its gap | best classical | its gap | learned / classical |",
           "|---|---|---|---|---|---|---|"]
    for cell in cells:
        for budget in budgets:
            a, b = _best(summary, cell, budget, learned), _best(summary, cell, budget, classical)
            if a and b:
                out.append(f"| {cell} | {budget:g} s | {a[1]} | {a[0]:.3f} | {b[1]} | {b[0]:.3f} | {a[0] / b[0]:.3f} |")
    out += ["", "## Targets (issue 16)", "", "| target | measured | met |", "|---|---|---|"]
    greedy = summary.get(("100x16", "gnn", 0.5))
    if greedy and greedy["mean_gap"] is not None:
        out.append(f"| 100x16: greedy policy mean gap <= 1.15 within 0.5 s | {greedy['mean_gap']:.3f} (median time to best "
                   f"{greedy['time_to_best']:.2f} s) | {'yes' if greedy['mean_gap'] <= 1.15 else 'no'} |")
    for budget, strict in ((10.0, False), (1.0, True)):
        a, b = _best(summary, "100x16", budget, learned), _best(summary, "100x16", budget, classical)
        if a and b:
            met = a[0] < b[0] - 1e-9 if strict else a[0] <= b[0] + 1e-9
            want = "strictly better than" if strict else "at least as good as"
            out.append(f"| 100x16 at {budget:g} s: policy with search {want} every classical method | {a[1]} {a[0]:.3f} "
                       f"against {b[1]} {b[0]:.3f} | {'yes' if met else 'no'} |")
    for budget in budgets:
        team = summary.get(("500x64", "gnn", budget))
        if team and team["mean_gap"] is not None:
            met = team["mean_gap"] <= 1.20 and team["no_worse"] == 1.0
            out.append(f"| 500x64 (trained on <= 16 agents) at {budget:g} s: greedy mean gap <= 1.20, never worse than "
                       f"naive | {team['mean_gap']:.3f}, no worse than naive on {100 * team['no_worse']:.0f}% | "
                       f"{'yes' if met else 'no'} |")
    return out + [""]


def bound_report(rows: list[dict], lines: dict, baseline: dict) -> list[str]:
    """Which proofs beat the baseline bound, and whether the exact answers agree."""
    out = ["## Lower bounds and proofs", "",
           "Per method: instances on which some run proved a bound above the baseline bound (by how much, "
           "at most), instances proved optimal, and whether proved optima agree across methods.", "",
           "| method | bound above baseline | largest gain | proved optimal |", "|---|---|---|---|"]
    proved: dict[tuple, dict[str, float]] = {}
    for method in sorted({r["method"] for r in rows}):
        above, gain, optimal = set(), 1.0, set()
        for r in rows:
            if r["method"] != method:
                continue
            k = (r["cell"], str(r["index"]))
            lb = number(r["lower_bound"])
            if lb is not None and lb > baseline[k] * (1 + 1e-9):
                above.add(k)
                gain = max(gain, lb / baseline[k])
            if r["optimal"] in (True, "True"):
                optimal.add(k)
                proved.setdefault(k, {})[method] = float(r["cost"])
        out.append(f"| {method} | {len(above)} | {gain:.3f}x | {len(optimal)} |")
    label_above = sum(float(line["lower_bound"]) > baseline[k] * (1 + 1e-9) for k, line in lines.items())
    disagree = [k for k, costs in proved.items() if max(costs.values()) - min(costs.values()) > 1e-6]
    both = [k for k, costs in proved.items() if len(costs) > 1]
    out += ["", f"data/hard's own labels hold a bound above the baseline on {label_above} of {len(lines)} instances. "
            f"Instances proved optimal by two or more methods: {len(both)}, with different optima on "
            f"{len(disagree)}{': ' + ', '.join(f'{c} #{i}' for c, i in disagree) if disagree else ''}.", ""]
    return out


def figure(rows, bounds, naive, methods, budget: float, path: Path) -> None:
    """Mean gap of the incumbent against wall time (log axis), one panel per team size, from the trace of
    every instance's run at ``budget`` (so each curve averages the same instances throughout); before its
    first plan a method counts at the naive cost."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    mine = [r for r in rows if float(r["budget_s"]) == budget]
    teams = sorted({int(r["agents"]) for r in mine})
    if not teams:
        return
    fig, axes = plt.subplots(1, len(teams), figsize=(4 * len(teams), 3.4), squeeze=False, sharey=True)
    grid = np.logspace(-2, math.log10(budget), 60)
    for ax, team in zip(axes[0], teams):
        for method in methods:
            runs = [r for r in mine if r["method"] == method and int(r["agents"]) == team]
            if method == "naive" or not runs:
                continue
            curves = []
            for r in runs:
                k = (r["cell"], str(r["index"]))
                gap = np.full(len(grid), naive[k] / bounds[k])
                for t, cost in json.loads(r["trace"]) if r["trace"] else []:
                    gap[grid >= t] = np.minimum(gap[grid >= t], cost / bounds[k])
                curves.append(gap)
            ax.plot(grid, np.mean(np.array(curves), axis=0), label=method)
        team_naive = [naive[k] / bounds[k] for k in naive if int(k[0].split("x")[1]) == team]
        ax.axhline(statistics.fmean(team_naive), color="grey", linestyle="--", label="naive")
        ax.set_xscale("log")
        ax.set_title(f"{team} agents ({len(team_naive)} instances)")
        ax.set_xlabel(f"wall time (s), runs with a {budget:g} s limit")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("mean gap (cost / best lower bound)")
    axes[0][-1].legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------- main
@stops_on_interrupt("the finished runs are kept in the CSV; continue with --resume")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DATA), help="folder of hard_*.jsonl suites")
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated methods")
    parser.add_argument("--budgets", type=float, nargs="+", default=[1.0, 10.0, 60.0], help="seconds per run")
    parser.add_argument("--only", type=parse_only, action="append", default=[],
                        help="BUDGET=CELL,CELL: run that budget on these cells only (e.g. 60=100x8,100x16)")
    parser.add_argument("--cells", type=parse_cell, nargs="+", default=None, help="cells to run (default all)")
    add_engine_arguments(parser, default_workers=2, what="runs (each single-threaded)")
    parser.add_argument("--figure-budget", type=float, default=10.0,
                        help="the figure plots the anytime traces of the runs with this budget")
    parser.add_argument("--name", default="hard_regime", help="output name under docs/results/")
    parser.add_argument("--out", default=str(OUT))
    parser.add_argument("--resume", action="store_true", help="keep the rows of an earlier run of this --name")
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT),
                        help="GNN checkpoint of the gnn methods (default models/default)")
    args = parser.parse_args(argv)

    methods = [m for m in args.methods.split(",") if m]
    known = [*REGISTRY, *(m for m in GNN_METHODS if m not in REGISTRY)]
    unknown = [m for m in methods if m not in known]
    if unknown:
        print(f"error: --methods: unknown method {unknown[0]!r}; choose from {', '.join(known)}", file=sys.stderr)
        return 2
    if any(m in GNN_METHODS for m in methods) and not checkpoint_path(args.checkpoint).exists():
        print(f"error: --checkpoint {args.checkpoint}: no such checkpoint", file=sys.stderr)
        return 2
    if any(not (b > 0 and math.isfinite(b)) for b in args.budgets):
        print("error: --budgets must be finite numbers > 0", file=sys.stderr)
        return 2
    files = sorted(Path(args.data).glob("hard_*.jsonl"))
    if not files:
        print(f"error: --data {args.data}: no hard_*.jsonl files (build them with gnncoord make-eval-set --hard)",
              file=sys.stderr)
        return 2
    lines: dict[tuple, dict] = {}
    for f in files:
        try:
            for inst in load_instances(f):
                d = inst.to_dict()
                cell = (inst.num_nodes, inst.num_agents)
                if args.cells is None or cell in args.cells:
                    lines[(f"{cell[0]}x{cell[1]}", str(d.get("index", "")))] = d
        except InstanceError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    only = {budget: set(cells) for budget, cells in args.only}
    commit = current_commit()
    jobs = []
    for (cell, _), line in lines.items():
        nodes, agents = parse_cell(cell)
        for method in methods:
            for budget in ([0.0] if method == "naive" else args.budgets):
                if budget in only and (nodes, agents) not in only[budget]:
                    continue
                jobs.append((line, method, budget, commit, args.checkpoint))

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / f"{args.name}.csv"
    if csv_path.exists() and not args.resume:
        csv_path.unlink()
    done = {key(r) for r in load_rows(csv_path)}
    todo = [j for j in jobs if job_key(j) not in done]
    todo.sort(key=lambda j: -j[2])  # longest first: the pool ends with short runs
    try:
        engine = executor_from_args(args)
    except ExecutorError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    started = time.perf_counter()
    print(f"{len(todo)} runs to make ({len(jobs) - len(todo)} kept) on {engine.description}, about "
          f"{sum(j[2] for j in todo) / engine.slots / 60:.0f} min at most", file=sys.stderr)
    with engine:
        for row in engine.imap(run_one, todo, desc="hard regime"):
            append_row(csv_path, row)  # one row per finished run: an interrupted run keeps them (--resume)
    args.engine = engine.description
    elapsed = time.perf_counter() - started

    rows = load_rows(csv_path)
    bounds = best_bounds(rows, lines)
    # the naive cost from each data/hard label, or from a naive run where this run made one
    naive = {k: float(line["naive_cost"]) for k, line in lines.items()}
    naive.update({(r["cell"], str(r["index"])): float(r["cost"]) for r in rows if r["method"] == "naive"})
    summary = summarise(rows, bounds, naive)
    cells = sorted({r["cell"] for r in rows}, key=lambda c: parse_cell(c))
    from gnncoord.instance import Instance
    from gnncoord.solvers.bounds import baseline_lower_bound

    baseline = {k: baseline_lower_bound(Instance.from_dict(line)) for k, line in lines.items()}
    text = markdown(rows, summary, cells, methods, args.budgets, args, elapsed, commit)
    text += "\n".join(policy_report(summary, methods, cells, sorted(float(b) for b in args.budgets))
                      + target_report(summary, methods) + bound_report(rows, lines, baseline)) + "\n"
    atomic_write_text(out / f"{args.name}.md", text)
    atomic_write_text(out / f"{args.name}.json", json.dumps(
        {f"{c}|{m}|{b:g}": s for (c, m, b), s in summary.items()}, indent=1) + "\n")
    figure(rows, bounds, naive, methods, args.figure_budget, out / f"{args.name}.png")
    print(text)
    print(f"wrote {out / args.name}.md, .csv, .json and .png", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

