"""The benchmark's runs and statistics: one task per (instance, method, budget), result rows, per-cell summaries.

A *budget* is a wall-clock limit in seconds (kind ``time``) or a named set of work limits, one per
method in its own unit (kind ``work``; SPEC section 7): under a work budget a row is a function of the
instance, the method, the seed and the limit, identical on any machine and engine apart from its timing
fields (:data:`TIMING_FIELDS`). Rows carry the suite and version, the commit, the machine and the
budget kind, so a results file says what it measured.

Per cell and budget (:func:`summarise`, :func:`pairs`): the mean gap with its 95% bootstrap interval,
the primal integral, the share of runs that kept their time limit, and for any two methods the paired
cost ratio with its interval and the win / tie / loss counts (:mod:`gnncoord.stats`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import statistics
import time
from pathlib import Path

from .instance import Instance, load_instances
from .methods import WORK_UNITS, BudgetExceeded, SolverInputError, solve
from .stats import Interval, bootstrap_mean, paired_ratio, primal_integral, win_tie_loss

#: Benchmark method -> (``solve`` method, options): the classical solvers and the learned policy's searches
#: (``gnn`` = its greedy decode alone; ``gnn-points`` = the same asking only agents at decision points; ``gnn-alns`` =
#: ``alns`` with the policy's decodes of a neighbourhood (on its local region) as one more repair arm, decisions at
#: points; ``gnn-alns-whole`` = the same arm decoding on the whole graph, its ablation; ``gnn-alns-destroy`` = ``alns``
#: with the policy's disputes of the plan as one more destroy arm instead, ``gnn-alns-both`` = with both arms;
#: ``lns-without-policy`` = gnn-lns's code with the policy switched off, the ablation that says what the policy adds;
#: ``alns-draws`` / ``gnn-alns-draws`` = the two with the bandit's earlier draw rule, to measure both rules in one run;
#: ``alns-eager`` / ``gnn-alns-eager`` = the two offering every kept plan at once, the rule before ``OFFER_OVERHEAD``;
#: ``alns-offer-N`` = ``alns`` with offers taking at most N% of its time, the variants that chose the default;
#: ``gnn-nocut`` / ``gnn-points-nocut`` = the greedy decodes without the walk cut, its ablation; ``gnn-alns-cut`` =
#: ``gnn-alns`` with it, which it is off for by default).
BENCH_METHODS: dict[str, tuple[str, dict]] = {
    "naive": ("naive", {}), "astar": ("astar", {}), "focal": ("focal", {}), "subteam": ("subteam", {}),
    "alns": ("alns", {}), "mip": ("mip", {}),
    "gnn": ("gnn", {"search": "greedy"}), "gnn-points": ("gnn", {"search": "greedy", "decisions": "points"}),
    "gnn-nocut": ("gnn", {"search": "greedy", "cut_walks": False}),
    "gnn-points-nocut": ("gnn", {"search": "greedy", "decisions": "points", "cut_walks": False}),
    "gnn-sample": ("gnn", {"search": "sample"}),
    "gnn-beam": ("gnn", {"search": "beam"}), "gnn-lns": ("gnn", {"search": "lns"}),
    "gnn-alns": ("gnn", {"search": "alns", "decisions": "points"}),
    "gnn-alns-cut": ("gnn", {"search": "alns", "decisions": "points", "cut_walks": True}),
    "gnn-alns-whole": ("gnn", {"search": "alns", "decisions": "points", "repair_view": "whole"}),
    "gnn-alns-destroy": ("gnn", {"search": "alns", "decisions": "points", "alns_arms": "destroy"}),
    "gnn-alns-both": ("gnn", {"search": "alns", "decisions": "points", "alns_arms": "both"}),
    "alns-draws": ("alns", {"bandit": "draws"}),
    "gnn-alns-draws": ("gnn", {"search": "alns", "decisions": "points", "alns_bandit": "draws"}),
    "lns-without-policy": ("gnn", {"search": "lns-without-policy"}),
    "alns-eager": ("alns", {"offer_overhead": 0.0}),
    "gnn-alns-eager": ("gnn", {"search": "alns", "decisions": "points", "alns_offer_overhead": 0.0}),
    **{f"alns-offer-{pct}": ("alns", {"offer_overhead": pct / 100}) for pct in (2, 5, 10, 25)},
}
#: Row fields that measure time (or the machine): everything else repeats exactly under a work budget.
TIMING_FIELDS = ("time_s", "wall_s", "load_s", "time_to_first_s", "time_to_best_s", "trace", "kept_limit",
                 "machine", "commit", "engine")
#: SPEC section 7: a method returns within its time limit plus this share plus :data:`LIMIT_SLACK_S`.
LIMIT_SHARE = 0.05
LIMIT_SLACK_S = 0.05


def kept_limit(time_s: float, limit: float) -> bool:
    """Whether a run of ``time_s`` seconds (loading excluded) kept a time limit of ``limit`` (SPEC section 7)."""
    return time_s <= limit * (1 + LIMIT_SHARE) + LIMIT_SLACK_S


@dataclasses.dataclass(frozen=True)
class Budget:
    """A time limit (``kind`` ``time``, ``seconds``) or work limits per method (``kind`` ``work``)."""

    label: str
    kind: str
    seconds: float | None = None
    work: tuple[tuple[str, float], ...] = ()

    def applies_to(self, method: str) -> bool:
        return method != "naive" and (self.kind == "time" or method in dict(self.work))

    def options(self, method: str) -> dict:
        if self.kind == "none":
            return {}
        if self.kind == "time":
            return {"time_limit": self.seconds}
        return {"work_limit": dict(self.work)[method]}


def time_budget(seconds: float) -> Budget:
    return Budget(f"{seconds:g}s", "time", seconds=float(seconds))


def parse_work_budget(text: str) -> Budget:
    """``LABEL:METHOD=N,METHOD=N`` (e.g. ``w1:subteam=200,gnn-lns=200``); a ``ValueError`` saying what is wrong."""
    label, sep, spec = text.partition(":")
    if not sep or not label or not spec:
        raise ValueError(f"a work budget is LABEL:METHOD=N,..., e.g. w1:subteam=200,gnn-lns=200; got {text!r}")
    work = []
    for part in spec.split(","):
        method, eq, value = part.partition("=")
        if not eq or method not in BENCH_METHODS:
            raise ValueError(f"work budget {label}: {part!r} is not METHOD=N with a method of "
                             f"{', '.join(BENCH_METHODS)}")
        if BENCH_METHODS[method][0] not in WORK_UNITS:
            raise ValueError(f"work budget {label}: {method} takes no work limit")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not (number > 0 and math.isfinite(number)):
            raise ValueError(f"work budget {label}: {method}'s limit must be a finite number > 0, got {value!r}")
        work.append((method, number))
    return Budget(label, "work", work=tuple(work))


NAIVE_BUDGET = Budget("-", "none")


@dataclasses.dataclass(frozen=True)
class Run:
    """One task: an instance (as its dict), where it comes from, a method and a budget."""

    line: dict
    source: str
    position: int
    method: str
    budget: Budget
    checkpoint: str | None
    commit: str
    machine: str
    seed: int = 0

    def key(self) -> tuple:
        return run_key(self.source, self.position, self.method, self.budget.label)


def run_key(source: str, position, method: str, budget: str) -> tuple:
    return (source, int(position), method, budget)


#: The fields of an instance line that make the problem (SPEC section 4); its labels and metadata aside.
PROBLEM_FIELDS = ("num_nodes", "edges", "risky_edges", "support_cost", "starts", "goals")


def instance_fingerprint(line: dict) -> str:
    """A digest of the problem an instance line states: equal for equal problems, whatever their labels."""
    problem = {k: line.get(k) for k in PROBLEM_FIELDS}
    return hashlib.sha1(json.dumps(problem, sort_keys=True).encode()).hexdigest()[:16]


def instance_fields(line: dict, source: str, position: int) -> dict:
    """The row fields that say which instance a run measured."""
    nodes, agents = line["num_nodes"], len(line["starts"])
    return {"suite": line.get("suite", ""), "suite_version": line.get("suite_version", ""), "source": source,
            "position": position, "cell": line.get("cell", f"{nodes}x{agents}"), "nodes": nodes, "agents": agents,
            "role": line.get("role", "main"), "family": line.get("family", ""), "index": line.get("index", position),
            "instance": line.get("name", ""), "fingerprint": instance_fingerprint(line)}


def run_one(run: Run) -> dict:
    """Solve one instance once; the result row (an error row for an input or budget error, never an exception)."""
    solver, options = BENCH_METHODS[run.method]
    options = {**options, **run.budget.options(run.method), "seed": run.seed}
    if solver == "gnn" and run.checkpoint:
        options["checkpoint"] = run.checkpoint
    row = {**instance_fields(run.line, run.source, run.position), "method": run.method, "budget": run.budget.label,
           "budget_kind": run.budget.kind, "time_limit_s": options.get("time_limit"),
           "work_limit": options.get("work_limit"), "work_unit": WORK_UNITS.get(solver) if "work_limit" in options
           else None, "seed": run.seed, "checkpoint": run.checkpoint if solver == "gnn" else None,
           "commit": run.commit, "machine": run.machine}
    started = time.perf_counter()
    try:
        result = solve(Instance.from_dict(run.line), solver, **options)
    except (BudgetExceeded, SolverInputError) as exc:
        bound = getattr(exc, "lower_bound", None)
        return {**row, "cost": None, "lower_bound": bound, "optimal": False, "work_used": None,
                "time_s": None, "wall_s": round(time.perf_counter() - started, 4), "load_s": None,
                "time_to_first_s": None, "time_to_best_s": None, "trace": [], "kept_limit": None, "error": str(exc)}
    wall = time.perf_counter() - started
    trace = result.stats.get("trace") or [(round(result.time_to_best_s, 4), result.cost)]
    load = result.stats.get("load_s", result.stats.get("import_s"))
    limit = options.get("time_limit")
    return {**row, "cost": result.cost, "lower_bound": result.lower_bound, "optimal": bool(result.optimal),
            "work_used": result.stats.get("work_used"), "time_s": round(result.time_s, 4), "wall_s": round(wall, 4),
            "load_s": load, "time_to_first_s": round(float(trace[0][0]), 4),
            "time_to_best_s": round(result.time_to_best_s, 4), "trace": [[float(t), float(c)] for t, c in trace],
            "kept_limit": None if limit is None else kept_limit(result.time_s, limit), "error": None}


# ---------------------------------------------------------------------- statistics
def instance_key(row: dict) -> tuple:
    return (row["source"], int(row["position"]))


def best_bounds(rows: list[dict], labelled: dict[tuple, float]) -> dict[tuple, float]:
    """Per instance, the strongest lower bound proved anywhere: its label (or baseline) or any run's."""
    best = dict(labelled)
    for r in rows:
        if r["lower_bound"] is not None and r["lower_bound"] > best.get(instance_key(r), -math.inf):
            best[instance_key(r)] = float(r["lower_bound"])
    return best


@dataclasses.dataclass
class CellStats:
    """One (cell, method, budget): how many runs, which planned, and the statistics over those."""

    runs: int
    planned: int
    gap: Interval | None
    worst_gap: float | None
    primal_integral: float | None
    kept: int | None  # runs that kept their time limit (time budgets)
    median_time_to_best: float | None
    median_time_to_first: float | None
    optimal: int


def groups(rows: list[dict]) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault((r["cell"], r["method"], r["budget"]), []).append(r)
    return out


def summarise(rows: list[dict], bounds: dict[tuple, float]) -> dict[tuple, CellStats]:
    """``(cell, method, budget) -> CellStats``."""
    out = {}
    for k, mine in groups(rows).items():
        ok = [r for r in mine if r["cost"] is not None]
        gaps = [r["cost"] / bounds[instance_key(r)] for r in ok]
        integrals = [primal_integral(r["trace"], bounds[instance_key(r)], r["time_limit_s"]) for r in ok
                     if r["time_limit_s"] and r["trace"]]
        timed = [r for r in mine if r["kept_limit"] is not None]
        out[k] = CellStats(
            runs=len(mine), planned=len(ok), gap=bootstrap_mean(gaps) if gaps else None,
            worst_gap=max(gaps) if gaps else None,
            primal_integral=statistics.fmean(integrals) if integrals else None,
            kept=sum(bool(r["kept_limit"]) for r in timed) if timed else None,
            median_time_to_best=statistics.median(r["time_to_best_s"] for r in ok) if ok else None,
            median_time_to_first=statistics.median(r["time_to_first_s"] for r in ok) if ok else None,
            optimal=sum(bool(r["optimal"]) for r in mine))
    return out


@dataclasses.dataclass
class Pair:
    """Method ``a`` against ``b`` on the instances where both planned: geometric-mean cost ratio a / b."""

    a: str
    b: str
    ratio: Interval
    wins: int
    ties: int
    losses: int


def pairs(rows: list[dict], cell: str, budget: str, methods: list[str]) -> list[Pair]:
    """Every pair of ``methods`` on ``cell`` at ``budget`` (``naive`` is its one run at any budget)."""
    costs: dict[str, dict[tuple, float]] = {}
    for r in rows:
        if r["cell"] == cell and r["cost"] is not None and (r["budget"] == budget or r["method"] == "naive"):
            costs.setdefault(r["method"], {})[instance_key(r)] = float(r["cost"])
    out = []
    present = [m for m in methods if m in costs]
    for i, a in enumerate(present):
        for b in present[i + 1:]:
            common = sorted(set(costs[a]) & set(costs[b]))
            if not common:
                continue
            x, y = [costs[a][k] for k in common], [costs[b][k] for k in common]
            out.append(Pair(a, b, paired_ratio(x, y), *win_tie_loss(x, y)))
    return out


def ranking(summary: dict[tuple, CellStats], cell: str, budget: str, methods: list[str]) -> list[tuple[float, str]]:
    """``(mean gap, method)`` of the methods that planned every instance of the cell at the budget, best first."""
    ranked = []
    for m in methods:
        s = summary.get((cell, m, "-" if m == "naive" else budget))
        if s and s.gap is not None and s.planned == s.runs:
            ranked.append((s.gap.estimate, m))
    return sorted(ranked)


def leader(summary, pair_list: list[Pair], cell: str, budget: str, methods: list[str]) -> tuple[str, str]:
    """The cell's best method and how sure: ``("subteam", "clear")`` when the paired interval of it against the
    runner-up excludes 1, ``("a = b", "tie")`` otherwise; ``("", "")`` with fewer than two methods."""
    ranked = ranking(summary, cell, budget, methods)
    if len(ranked) < 2:
        return (ranked[0][1], "alone") if ranked else ("", "")
    best, second = ranked[0][1], ranked[1][1]
    for p in pair_list:
        if {p.a, p.b} == {best, second}:
            ratio = p.ratio if p.a == best else Interval(1 / p.ratio.estimate, 1 / p.ratio.high, 1 / p.ratio.low,
                                                         p.ratio.level, p.ratio.n)
            return (best, "clear") if ratio.high < 1 else (f"{best} = {second}", "tie")
    return best, "unpaired"


def read_instances(path: Path):
    """``(source name, position, line)`` of every instance of a file, labels kept."""
    return [(path.name, i, inst.to_dict()) for i, inst in enumerate(load_instances(path))]


__all__ = ["BENCH_METHODS", "TIMING_FIELDS", "Budget", "time_budget", "parse_work_budget", "NAIVE_BUDGET", "Run",
           "run_one", "run_key", "kept_limit", "best_bounds", "summarise", "pairs", "ranking", "leader", "CellStats",
           "Pair", "instance_key", "read_instances", "instance_fingerprint", "PROBLEM_FIELDS"]
