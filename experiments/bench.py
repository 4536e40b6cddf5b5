"""The benchmark runner: every (instance, method, budget) of the suite (or of any file) as one task, with paired statistics.

Runs go to local processes (``--workers``) or Ray (``--ray``); rows are appended to
``docs/results/NAME.jsonl`` as runs finish, so an interrupted run resumes (``--resume``). The report
(``NAME.md``) gives per cell and budget the mean gap with its 95% bootstrap interval, the primal
integral, the runs that kept their time limit, the paired cost ratios of every two methods with
their intervals and win / tie / loss counts, and a leaderboard whose "best" is a method whose paired
interval against the runner-up excludes 1. Figures (``NAME_BUDGET.png``): mean gap against time per
cell, one line per method with its 95% band. ``docs/benchmark.md`` documents the protocol.

Gap = cost / LB, LB the instance's strongest proof: its label (``lower_bound``; the baseline bound of
SPEC section 7 for an unlabelled file) or any bound a run proved. ``naive`` runs once per instance
and is every budget's reference.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

# experiments/ is on sys.path when a script here runs
from table1 import current_commit, machine

from gnncoord.arguments import add_engine_arguments, executor_from_args, stops_on_interrupt
from gnncoord.bench_suite import SUITE_NAME
from gnncoord.benchmarking import (
    BENCH_METHODS,
    NAIVE_BUDGET,
    Run,
    best_bounds,
    instance_fingerprint,
    leader,
    pairs,
    parse_work_budget,
    ranking,
    read_instances,
    run_key,
    run_one,
    summarise,
    time_budget,
)
from gnncoord.executor import ExecutorError
from gnncoord.files import atomic_write_text, unwritable_reason
from gnncoord.instance import Instance, InstanceError
from gnncoord.solvers.bounds import baseline_lower_bound

ROOT = Path(__file__).resolve().parents[1]
SUITE = ROOT / "data" / "bench"
OUT = ROOT / "docs" / "results"
DEFAULT_METHODS = ("naive", "focal", "subteam", "gnn", "gnn-lns", "lns-without-policy")
DEFAULT_CHECKPOINT = "models/default"


def fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def parse_cell(text: str) -> str:
    try:
        nodes, agents = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"a cell is NODESxAGENTS, e.g. 100x16, got {text!r}") from None
    return f"{nodes}x{agents}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--suite", default=str(SUITE), help=f"folder of the {SUITE_NAME} files (default data/bench)")
    where.add_argument("--instances", nargs="+", default=None, metavar="FILE",
                       help="score these instance files instead (.json, .jsonl or .jsonl.gz; labelled or not)")
    parser.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                        help=f"comma-separated, of {', '.join(BENCH_METHODS)} (naive always runs)")
    parser.add_argument("--budgets", type=float, nargs="*", default=[1.0, 10.0], help="time limits in seconds")
    parser.add_argument("--work", action="append", default=[], metavar="LABEL:METHOD=N,...",
                        help="a work budget: each named method's work limit in its own unit (repeatable)")
    parser.add_argument("--only", action="append", default=[], metavar="BUDGET=CELL,CELL",
                        help="run that budget (1s, 10s or a work label) on these cells only")
    parser.add_argument("--cells", type=parse_cell, nargs="+", default=None, help="cells to run (default all)")
    parser.add_argument("--per-cell", type=int, default=None,
                        help="the first K instances of each cell (the suite interleaves its families)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the randomised methods")
    parser.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help="the gnn methods' checkpoint")
    parser.add_argument("--name", default="bench", help="output name under --out")
    parser.add_argument("--out", default=str(OUT))
    parser.add_argument("--resume", action="store_true", help="keep the rows of an earlier run of this --name")
    add_engine_arguments(parser, default_workers=2, what="runs (each single-threaded)")
    return parser


def load_lines(args) -> list[tuple[str, int, dict]]:
    if args.instances:
        files = [Path(f) for f in args.instances]
    else:
        files = sorted(Path(args.suite).glob(f"{SUITE_NAME}_v*_*.jsonl.gz"))
        if not files:
            raise InstanceError(f"--suite {args.suite}: no {SUITE_NAME} files (build them with gnncoord "
                                "make-eval-set --bench)")
    lines = [entry for f in files for entry in read_instances(f)]
    if args.cells:
        lines = [e for e in lines if e[2].get("cell", f"{e[2]['num_nodes']}x{len(e[2]['starts'])}") in args.cells]
    if args.per_cell:
        seen: dict[tuple, int] = {}
        kept = []
        for e in lines:
            k = (e[0], e[2].get("cell", f"{e[2]['num_nodes']}x{len(e[2]['starts'])}"))
            seen[k] = seen.get(k, 0) + 1
            if seen[k] <= args.per_cell:
                kept.append(e)
        lines = kept
    return lines


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line cut by an interruption: its run is made again
    return rows


def labelled_bounds(lines) -> tuple[dict, dict]:
    """Per instance, its labelled bound (the baseline bound when it has none) and labelled naive cost."""
    bounds, naive = {}, {}
    for source, position, line in lines:
        k = (source, position)
        bounds[k] = float(line["lower_bound"]) if line.get("lower_bound") is not None else \
            baseline_lower_bound(Instance.from_dict(line))
        if line.get("naive_cost") is not None:
            naive[k] = float(line["naive_cost"])
    return bounds, naive


# ---------------------------------------------------------------------- report
def fmt_interval(iv) -> str:
    return "" if iv is None else f"{iv.estimate:.3f} [{iv.low:.3f}, {iv.high:.3f}]"


def report(rows, summary, bounds, methods, budgets, cells, header: list[str]) -> str:
    out = ["# Benchmark", "", *header, ""]
    for b in budgets:
        kind = "time limit" if b.kind == "time" else "work limits " + ", ".join(f"{m} {n:g}" for m, n in b.work)
        out += [f"## Budget {b.label} ({kind})",
                "", "Per cell and method: mean gap [95% bootstrap interval], worst gap, primal integral (time "
                "budgets), runs that kept the time limit, median time to first / best plan (s).", "",
                "| cell | method | runs | mean gap [95% CI] | worst | primal integral | kept limit | first / best (s) |",
                "|---|---|---|---|---|---|---|---|"]
        for cell in cells:
            for m in methods:
                s = summary.get((cell, m, "-" if m == "naive" else b.label))
                if s is None or (m != "naive" and not b.applies_to(m)):
                    continue
                planned = "" if s.planned == s.runs else f" ({s.planned} planned)"
                pi = "" if s.primal_integral is None else f"{s.primal_integral:.4f}"
                kept = "" if s.kept is None else f"{s.kept}/{s.runs}"
                times = ("" if s.median_time_to_best is None
                         else f"{s.median_time_to_first:.2f} / {s.median_time_to_best:.2f}")
                worst = "" if s.worst_gap is None else f"{s.worst_gap:.3f}"
                out.append(f"| {cell} | {m} | {s.runs}{planned} | {fmt_interval(s.gap)} | {worst} | {pi} | {kept} "
                           f"| {times} |")
        out += ["", f"### Paired cost ratios at {b.label}", "",
                "Geometric mean over the cell's instances of cost(A) / cost(B) with its paired 95% bootstrap "
                "interval, and A's wins / ties / losses against B (ties within 1e-6). Bold: the interval excludes 1.",
                "", "| cell | A | B | A / B [95% CI] | W / T / L |", "|---|---|---|---|---|"]
        leaders = []
        for cell in cells:
            shown = [m for m in methods if m == "naive" or b.applies_to(m)]
            pl = pairs(rows, cell, b.label, shown)
            for p in pl:
                text = fmt_interval(p.ratio)
                text = f"**{text}**" if p.ratio.excludes(1.0) else text
                out.append(f"| {cell} | {p.a} | {p.b} | {text} | {p.wins} / {p.ties} / {p.losses} |")
            best, sure = leader(summary, pl, cell, b.label, [m for m in shown if m != "naive"])
            ranked = ranking(summary, cell, b.label, [m for m in shown if m != "naive"])
            leaders.append((cell, best, sure, ranked))
        out += ["", f"### Leaderboard at {b.label}", "",
                "Methods by mean gap; the leader is named alone only when its paired interval against the "
                "runner-up excludes 1.", "", "| cell | best | ranking (mean gap) |", "|---|---|---|"]
        for cell, best, sure, ranked in leaders:
            out.append(f"| {cell} | {best}{' (no difference shown)' if sure == 'tie' else ''} | "
                       + ", ".join(f"{m} {g:.3f}" for g, m in ranked) + " |")
        out.append("")
    return "\n".join(out) + "\n"


def figure(rows, bounds, naive, methods, budget, cells, path: Path) -> None:
    """Mean gap of the incumbent against time (log axis), one panel per cell, one line per method with its
    95% bootstrap band over the cell's instances; before its first plan a method counts at the naive cost."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    mine = [r for r in rows if r["budget"] == budget.label and r["cost"] is not None]
    shown = [c for c in cells if any(r["cell"] == c for r in mine)]
    if not shown:
        return
    cols = min(3, len(shown))
    rows_n = math.ceil(len(shown) / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(4.2 * cols, 3.3 * rows_n), squeeze=False)
    grid = np.logspace(-2, math.log10(budget.seconds), 50)
    rng = np.random.default_rng(0)
    for ax, cell in zip(axes.flat, shown):
        for method in methods:
            runs = [r for r in mine if r["cell"] == cell and r["method"] == method]
            if not runs:
                continue
            curves = []
            for r in runs:
                k = (r["source"], int(r["position"]))
                gap = np.full(len(grid), naive.get(k, r["trace"][0][1]) / bounds[k])
                for t, cost in r["trace"]:
                    gap[grid >= t] = np.minimum(gap[grid >= t], cost / bounds[k])
                curves.append(gap)
            curves = np.array(curves)
            mean = curves.mean(axis=0)
            boot = curves[rng.integers(0, len(curves), size=(400, len(curves)))].mean(axis=1)
            low, high = np.quantile(boot, [0.025, 0.975], axis=0)
            (line,) = ax.plot(grid, mean, label=method)
            ax.fill_between(grid, low, high, color=line.get_color(), alpha=0.2)
        ax.set_xscale("log")
        ax.set_title(f"{cell} ({len({(r['source'], r['position']) for r in mine if r['cell'] == cell})} instances)")
        ax.set_xlabel("seconds")
        ax.set_ylabel("mean gap")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(shown):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"gap against time at a {budget.label} limit (95% bands)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------- main
@stops_on_interrupt("the finished runs are kept in the rows file; continue with --resume")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    unknown = [m for m in methods if m not in BENCH_METHODS]
    if unknown:
        return fail(f"--methods: unknown method {unknown[0]!r}; choose from {', '.join(BENCH_METHODS)}")
    if "naive" not in methods:
        methods.insert(0, "naive")
    if any(not (b > 0 and math.isfinite(b)) for b in args.budgets):
        return fail("--budgets: every time limit must be a finite number > 0")
    try:
        budgets = [time_budget(b) for b in args.budgets] + [parse_work_budget(w) for w in args.work]
    except ValueError as exc:
        return fail(f"--work: {exc}")
    labels = [b.label for b in budgets]
    if len(set(labels)) != len(labels):
        return fail(f"--work: budget labels must differ (got {', '.join(labels)})")
    only: dict[str, set[str]] = {}
    for text in args.only:
        label, _, cells = text.partition("=")
        if label not in labels or not cells:
            return fail(f"--only: expected BUDGET=CELL,CELL with a budget of {', '.join(labels)}, got {text!r}")
        try:
            only[label] = {parse_cell(c) for c in cells.split(",") if c}
        except argparse.ArgumentTypeError as exc:
            return fail(f"--only: {exc}")
    if args.per_cell is not None and args.per_cell < 1:
        return fail(f"--per-cell must be >= 1, got {args.per_cell}")
    checkpoint = Path(args.checkpoint)
    checkpoint = checkpoint if checkpoint.is_absolute() or checkpoint.exists() else ROOT / checkpoint
    if any(BENCH_METHODS[m][0] == "gnn" for m in methods) and not checkpoint.exists():
        return fail(f"--checkpoint {args.checkpoint}: no such checkpoint")
    why = unwritable_reason(args.out, folder=True)
    if why:
        return fail(f"--out {args.out}: {why}")
    try:
        lines = load_lines(args)
    except InstanceError as exc:
        return fail(str(exc))
    if not lines:
        return fail("no instances left after --cells / --per-cell")

    commit, host = current_commit(), machine()
    runs = []
    for source, position, line in lines:
        cell = line.get("cell", f"{line['num_nodes']}x{len(line['starts'])}")
        for m in methods:
            for b in ([NAIVE_BUDGET] if m == "naive" else [b for b in budgets if b.applies_to(m)]):
                if b.label in only and cell not in only[b.label]:
                    continue
                runs.append(Run(line, source, position, m, b, str(checkpoint), commit, host, args.seed))
    out = Path(args.out)
    rows_path = out / f"{args.name}.jsonl"
    if rows_path.exists() and not args.resume:
        rows_path.unlink()
    kept_rows = read_rows(rows_path)
    # A kept row measured the instance now at its position only if the problem is the same (the file may have
    # changed since: instances added, reordered or redrawn); rows older than fingerprints are trusted.
    fingerprints = {(source, int(position)): instance_fingerprint(line) for source, position, line in lines}

    def stale(row: dict) -> bool:
        now = fingerprints.get((row["source"], int(row["position"])))
        return now is not None and "fingerprint" in row and row["fingerprint"] != now

    dropped = sum(map(stale, kept_rows))
    if dropped:
        kept_rows = [r for r in kept_rows if not stale(r)]
        atomic_write_text(rows_path, "".join(json.dumps(r) + "\n" for r in kept_rows))
        print(f"{dropped} kept rows measured another instance at their position (the file changed): run again",
              file=sys.stderr)
    done = {run_key(r["source"], r["position"], r["method"], r["budget"]) for r in kept_rows}
    todo = [r for r in runs if r.key() not in done]
    todo.sort(key=lambda r: -(r.budget.seconds or 0))  # longest first: the pool ends with short runs
    try:
        engine = executor_from_args(args)
    except ExecutorError as exc:
        return fail(str(exc))
    started = time.perf_counter()
    print(f"{len(todo)} runs to make ({len(runs) - len(todo)} kept) on {engine.description}; time budgets alone "
          f"take about {sum(r.budget.seconds or 0 for r in todo) / engine.slots / 60:.0f} min", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    with engine, rows_path.open("a") as sink:
        for row in engine.imap(run_one, todo, desc="benchmark"):
            sink.write(json.dumps({**row, "engine": engine.kind}) + "\n")  # one line per finished run (--resume)
            sink.flush()
    elapsed = time.perf_counter() - started

    wanted = {r.key() for r in runs}
    rows = [r for r in read_rows(rows_path) if run_key(r["source"], r["position"], r["method"], r["budget"]) in wanted]
    labelled, naive = labelled_bounds(lines)
    naive.update({(r["source"], int(r["position"])): r["cost"] for r in rows if r["method"] == "naive"})
    bounds = best_bounds(rows, labelled)
    summary = summarise(rows, bounds)
    cells = sorted({r["cell"] for r in rows}, key=lambda c: tuple(int(x) for x in c.split("x")))
    suites = sorted({f"{r['suite']} v{r['suite_version']}" for r in rows if r["suite"]}) or ["unlabelled files"]
    commits = sorted({r["commit"] for r in rows})
    skipped = len(runs) - len(rows)
    errors = sum(r["error"] is not None for r in rows)
    header = [f"Generated by `python experiments/bench.py {' '.join(argv if argv is not None else sys.argv[1:])}`; "
              "nothing edited by hand.", "",
              f"- Instances: {', '.join(suites)}; {len(lines)} instances in {len(cells)} cells "
              f"({', '.join(sorted({s for s, _, _ in lines}))}).",
              f"- Code: commit(s) {', '.join(commits)}; machine: {host}; engine: {engine.description}, each run "
              f"single-threaded; {elapsed / 60:.1f} min of wall time for the {len(todo)} runs made here "
              f"({len(runs) - len(todo)} kept from an earlier run).",
              f"- Runs: {len(rows)} of {len(runs)} planned ({skipped} missing); {errors} ended without a plan "
              "(a failure: out of the mean gap, counted in the runs).",
              "- Gap = cost / LB, LB the instance's strongest proof (label, baseline bound or any run's bound). "
              "Learned methods: checkpoint " + f"`{args.checkpoint}`" + ", CPU, loading not timed. Kept limit: "
              "returned within limit x 1.05 + 0.05 s of the method's own start (SPEC section 7)."]
    text = report(rows, summary, bounds, methods, budgets, cells, header)
    atomic_write_text(out / f"{args.name}.md", text)
    atomic_write_text(out / f"{args.name}.json", json.dumps(
        {f"{c}|{m}|{b}": {"runs": s.runs, "planned": s.planned, "gap": s.gap.to_dict() if s.gap else None,
                          "worst_gap": s.worst_gap, "primal_integral": s.primal_integral, "kept": s.kept,
                          "median_time_to_best": s.median_time_to_best}
         for (c, m, b), s in sorted(summary.items())}, indent=1) + "\n")
    for b in budgets:
        if b.kind == "time":
            figure(rows, bounds, naive, [m for m in methods if m != "naive"], b, cells,
                   out / f"{args.name}_{b.label}.png")
    print(text)
    print(f"wrote {out / args.name}.md, .jsonl, .json and the figures", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
