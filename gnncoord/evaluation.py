"""Score a policy against exact labels: per-instance rows, per-(nodes, agents) groups, report files."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from statistics import median

import numpy as np

from .datasets import label_all
from .dynamics import joint_step
from .files import atomic_write_bytes
from .instance import Instance
from .methods import solve_job
from .policy.decoding import PolicyOutcome, best_of, optimality, run_policy
from .solvers import solve
from .solvers.tables import DETOUR_TOLERANCE, detour_costs


def ensure_labels(instances: list[Instance], engine=2) -> list[Instance]:
    """Instances without ``optimal_cost`` are solved with ``astar`` first, on ``engine`` (an executor
    or a number of local processes)."""
    missing = [i for i, inst in enumerate(instances) if "optimal_cost" not in inst.meta]
    if not missing:
        return instances

    labelled = label_all([instances[i] for i in missing], engine, desc="labelling with astar")
    out = list(instances)
    for i, inst in zip(missing, labelled):
        out[i] = inst
    return out


#: A policy plan counts as worse than naive when its cost exceeds the naive cost by more than this.
WORSE_TOL = 1e-9


def naive_result(inst: Instance):
    return solve(inst, "naive")


def naive_cost_and_time(inst: Instance) -> tuple[float, float | None]:
    """The naive baseline's cost (and time): from the line's ``naive_cost`` label when it has one
    (``naive_time_s`` then too, or None), else from running the naive solver (instant)."""
    if inst.meta.get("naive_cost") is not None:
        return float(inst.meta["naive_cost"]), inst.meta.get("naive_time_s")
    run = naive_result(inst)
    return run.cost, run.time_s


def worse_than_naive(policy_cost: float | None, naive_cost: float) -> bool:
    """A failure (no cost) or a cost above the naive one (beyond :data:`WORSE_TOL`) is worse than naive."""
    return policy_cost is None or not np.isfinite(policy_cost) or policy_cost > naive_cost + WORSE_TOL


def detours(inst: Instance, plan) -> list[dict]:
    """The moves of ``plan`` that cost more than the way they bring the mover home, ``c + d(u, g) - d(v, g) > 0``
    (``c`` as paid: reduced where a teammate supports; ``d`` nominal), with their ``step``, ``agent``, whether the
    edge is ``risky``, whether the move was ``supported``, and that ``extra`` cost. A helper's walk to a support node
    is one; it pays only through the support it gives later. Where a plan costs more than naive, these and the
    supports' ``c'`` are what it spent beyond the naive plan (``experiments/naive_losses.py``)."""
    risky_edge = inst.edge_reduced_cost < inst.edge_cost
    positions = np.asarray(inst.starts, dtype=np.int64)
    found = []
    for t, step in enumerate(plan):
        actions = np.asarray(step, dtype=np.int64)
        out = joint_step(inst, positions, actions)
        extra = detour_costs(inst, positions, actions, out.agent_costs)
        k = np.flatnonzero(extra > DETOUR_TOLERANCE)
        edges = inst.edge_between(positions[k], actions[k])
        found += [{"step": t, "agent": int(a), "risky": bool(risky_edge[e]), "supported": bool(out.supported[a]),
                   "extra": float(extra[a])} for a, e in zip(k, edges)]
        positions = out.next_positions
    return found


def evaluate_policy(policy, instances: list[Instance], *, decode: str = "greedy", samples: int = 1,
                    seed: int = 0, sets: list[str] | None = None, checkpoint=None,
                    time_limit: float = 1.0, engine=None, decisions: str = "all",
                    risky_guard: bool = False, cut_walks: bool = False,
                    support_pass: bool = False) -> tuple[dict, list[dict]]:
    """``(summary, rows)``: SPEC section 6's summary keys plus per-group detail, one row per instance.

    ``decode``: ``greedy`` (the policy alone), ``sample`` (best of ``samples``), or ``beam`` / ``lns``:
    ``solve --method gnn --search ...`` with ``checkpoint`` and ``time_limit`` seconds per instance
    (the search starts from the naive plan, so it is never worse than naive by construction), one
    task per instance on ``engine`` (an executor; None: this process) when the policy is on the CPU.
    ``sets`` names the set (file) of every instance; with it, the summary also has ``sets``, one
    summary per set in order of first appearance. ``decisions`` (greedy only): who the decode asks the
    policy for, :data:`~gnncoord.policy.decoding.DECISIONS`; ``risky_guard`` (greedy only): every joint action
    passes :func:`~gnncoord.policy.decoding.guard_risky_detours`; ``cut_walks`` (greedy only): every plan passes
    :func:`~gnncoord.solvers.walk_pass.cut_unpaid_walks`; ``support_pass`` (greedy only): then
    :func:`~gnncoord.solvers.support_pass.improve_support`."""
    if sets is not None and len(sets) != len(instances):
        raise ValueError(f"sets: {len(sets)} names for {len(instances)} instances")
    if decisions != "all" and decode != "greedy":
        raise ValueError(f"decisions={decisions!r} applies to the greedy decode only (got decode={decode!r})")
    for name, on in (("risky_guard", risky_guard), ("cut_walks", cut_walks), ("support_pass", support_pass)):
        if on and decode != "greedy":
            raise ValueError(f"{name} applies to the greedy decode only (got decode={decode!r})")
    if decode == "greedy":
        outcomes = run_policy(policy, instances, decisions=decisions, risky_guard=risky_guard, cut_walks=cut_walks,
                              support_pass=support_pass)
    elif decode in ("beam", "lns"):
        outcomes = searched(instances, decode, checkpoint, time_limit, seed, str(policy.device), engine)
    else:
        outcomes = best_of(policy, instances, samples=max(1, samples), seed=seed)
    rows = []
    for i, (inst, out) in enumerate(zip(instances, outcomes)):
        opt = float(inst.meta["optimal_cost"])
        naive, naive_time = naive_cost_and_time(inst)
        cost = out.cost if out.reached else None
        rows.append({
            "index": i, "name": inst.name, "nodes": inst.num_nodes, "agents": inst.num_agents,
            "density": inst.meta.get("density", ""), "optimal_cost": opt, "policy_cost": out.cost,
            "reached": out.reached, "optimality": optimality(opt, out.cost), "steps": len(out.plan),
            "naive_cost": naive, "naive_optimality": optimality(opt, naive),
            "worse_than_naive": worse_than_naive(cost, naive),
            "set": "" if sets is None else sets[i], "family": inst.meta.get("family", ""),
            "policy_time_s": out.time_s, "exact_time_s": inst.meta.get("solve_time_s"),
            "naive_time_s": naive_time,
            "plan": out.plan,
        })
    summary = summarise(rows, by_set=sets is not None, decode=decode, samples=samples)
    summary["time_limit_s"] = time_limit if decode in ("beam", "lns") else None
    summary["decisions"] = decisions
    summary["risky_guard"] = risky_guard
    summary["cut_walks"] = cut_walks
    summary["support_pass"] = support_pass
    return summary, rows


def searched(instances: list[Instance], search: str, checkpoint, time_limit: float, seed: int,
             device: str = "cpu", engine=None) -> list[PolicyOutcome]:
    """``solve --method gnn --search`` on every instance, as decode outcomes (always a plan that arrives);
    on ``engine``'s workers if given and the device is the CPU (a GPU stays with this process)."""
    # imported on use: torch loads only on learned paths
    from .policy.solver import solve_gnn_many

    options = {"checkpoint": None if checkpoint is None else str(Path(checkpoint).resolve()), "device": device,
               "time_limit": time_limit, "seed": seed, "search": search}
    if engine is None or engine.slots == 1 or device != "cpu":
        results = solve_gnn_many(instances, **options)
    else:

        results = engine.map(solve_job, [(inst.to_dict(), "gnn", options) for inst in instances],
                             desc=f"--decode {search}")
        error = next((r for r in results if isinstance(r, Exception)), None)
        if error is not None:
            raise error
    return [PolicyOutcome(r.plan, r.cost, True, r.time_s) for r in results]


def _group(rows: list[dict]) -> dict:
    ratios = [r["optimality"] for r in rows]
    worst = min(rows, key=lambda r: r["optimality"])
    exact = [r["exact_time_s"] for r in rows if r["exact_time_s"] is not None]
    return {
        "n_instances": len(rows),
        "mean_optimality": float(np.mean(ratios)),
        "success_rate": float(np.mean([r["reached"] for r in rows])),
        "worse_than_naive_rate": float(np.mean([r["worse_than_naive"] for r in rows])),
        "median_optimality": float(median(ratios)),
        "worst": {"index": worst["index"], "name": worst["name"], "optimality": worst["optimality"]},
        "naive_optimality": float(np.mean([r["naive_optimality"] for r in rows])),
        "median_policy_time_s": float(median(r["policy_time_s"] for r in rows)),
        "median_exact_time_s": float(median(exact)) if exact else None,
    }


def summarise(rows: list[dict], by_set: bool = False, **extra) -> dict:
    """The overall summary, ``groups`` per (nodes, agents) and, with ``by_set``, ``sets`` per row ``set``."""
    summary = {**_group(rows), **extra, "groups": []}
    for key in sorted({(r["nodes"], r["agents"]) for r in rows}):
        members = [r for r in rows if (r["nodes"], r["agents"]) == key]
        summary["groups"].append({"nodes": key[0], "agents": key[1], **_group(members)})
    if by_set:
        names = list(dict.fromkeys(r["set"] for r in rows))
        summary["sets"] = [{"set": name, **_group([r for r in rows if r["set"] == name])} for name in names]
    return summary


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def markdown_table(summary: dict) -> str:
    """One row per (nodes, agents) group and the total; then, where the summary has ``sets``, one
    row per set. "worse than naive": share of instances whose plan costs more than the naive one
    (failures included)."""
    lines = ["| nodes | agents | instances | mean optimality | median | success | naive | worst | "
             "policy time (ms) | astar time (ms) | worse than naive |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in summary["groups"]:
        exact = "--" if g["median_exact_time_s"] is None else f"{1e3 * g['median_exact_time_s']:.2f}"
        lines.append(f"| {g['nodes']} | {g['agents']} | {g['n_instances']} | {g['mean_optimality']:.3f} | "
                     f"{g['median_optimality']:.3f} | {_pct(g['success_rate'])} | {g['naive_optimality']:.3f} | "
                     f"{g['worst']['optimality']:.3f} | {1e3 * g['median_policy_time_s']:.2f} | {exact} | "
                     f"{_pct(g['worse_than_naive_rate'])} |")
    lines.append(f"| **all** | | {summary['n_instances']} | **{summary['mean_optimality']:.3f}** | "
                 f"{summary['median_optimality']:.3f} | {_pct(summary['success_rate'])} | "
                 f"{summary['naive_optimality']:.3f} | {summary['worst']['optimality']:.3f} | | | "
                 f"{_pct(summary['worse_than_naive_rate'])} |")
    if summary.get("sets"):
        lines += ["", "| set | instances | mean optimality | success | worse than naive | naive | worst |",
                  "|---|---|---|---|---|---|---|"]
        for g in summary["sets"]:
            lines.append(f"| {g['set']} | {g['n_instances']} | {g['mean_optimality']:.3f} | {_pct(g['success_rate'])} | "
                         f"{_pct(g['worse_than_naive_rate'])} | {g['naive_optimality']:.3f} | "
                         f"{g['worst']['optimality']:.3f} |")
        lines.append(f"| **all** | {summary['n_instances']} | **{summary['mean_optimality']:.3f}** | "
                     f"{_pct(summary['success_rate'])} | {_pct(summary['worse_than_naive_rate'])} | "
                     f"{summary['naive_optimality']:.3f} | {summary['worst']['optimality']:.3f} |")
    return "\n".join(lines) + "\n"


def rows_csv(rows: list[dict]) -> str:
    keys = [k for k in rows[0] if k != "plan"]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def write_report(out_dir: str | Path, summary: dict, rows: list[dict], instances: list[Instance],
                 train_range: tuple[int, int] | None = None, examples: int = 3) -> list[Path]:
    """``summary.json``, ``table.md``, ``results.csv`` and figures; every file written atomically.

    Everything is rendered in memory first (the figures take seconds), then written in one quick pass:
    an interrupt while drawing leaves the folder as it was, not half a report."""
    # imported on use: matplotlib loads only for figures
    from . import plots

    out = Path(out_dir)
    files = [("summary.json", (json.dumps(summary, indent=2) + "\n").encode("utf-8")),
             ("table.md", markdown_table(summary).encode("utf-8")), ("results.csv", rows_csv(rows).encode("utf-8"))]
    files += list(plots.report_figures(summary, rows, instances, train_range=train_range, examples=examples))
    for name, data in files:
        atomic_write_bytes(out / name, data)
    return [out / name for name, _ in files]
