"""Hard-regime suites (``data/hard/``): instances past exact search, labelled with bounds and best plans.

A cell is (nodes, agents); its file ``hard_n{nodes}_a{agents}_s{seed}.jsonl`` holds, for every family
of :data:`HARD_FAMILIES`, :data:`PER_FAMILY` instances drawn from one seeded stream. Each line is
the instance plus its labels, all found within ``label_budget_s`` seconds per method:

- ``lower_bound`` (and ``lower_bound_method``): the best proved bound: the baseline bound of SPEC
  section 7, ``astar``'s largest expanded ``f`` when its budget ran out, a ``focal`` or ``mip``
  proof;
- ``naive_cost``; ``best_cost``, ``best_method``, ``best_budget_s`` and ``best_plan``: the cheapest
  plan any labelling method found (replayed through the dynamics);
- ``optimal_cost`` and ``optimal_plan`` only where optimality is proved;
- ``label_budget_s`` and ``labels``: every method's cost, bound and time, so a line says how it
  was made.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .executor import Executor, as_executor
from .families import generate_family
from .files import atomic_write_text
from .instance import Instance, load_instances
from .solvers import BudgetExceeded, solve
from .solvers.bounds import baseline_lower_bound

HARD_NODES = (50, 100, 200, 500)
HARD_AGENTS = (8, 16, 32, 64)
#: Family and generator options per instance kind: paid support is the random family's.
HARD_FAMILIES: dict[str, tuple[str, dict]] = {
    "roadmap": ("roadmap", {}),
    "grid": ("grid", {}),
    "random-paid": ("random", {"density": "moderate", "support_cost": 0.2}),
}
PER_FAMILY = 1
HARD_SEED_BASE = 40_000
DEFAULT_LABEL_BUDGET = 5.0
#: Work limits of a reproducible labelling (``make-eval-set --hard --label-work``), each in the method's own
#: unit (SPEC section 7), with ``label_budget_s`` as a time cap only where a method cannot do that work in it.
LABEL_WORK = {"astar": 200_000, "focal": 200_000, "subteam": 100, "mip": 5.0}
#: The time cap of a work-limited labelling when none is given.
LABEL_WORK_CAP_S = 60.0
#: Methods that label a line, in order; ``astar`` first, since a proof makes the rest unnecessary.
LABEL_METHODS = ("naive", "astar", "focal", "subteam", "mip")


def hard_cell_seed(nodes: int, agents: int, base: int = HARD_SEED_BASE) -> int:
    return base + 10 * nodes + agents


def hard_cell_path(out_dir: str | Path, nodes: int, agents: int, seed: int) -> Path:
    return Path(out_dir) / f"hard_n{nodes}_a{agents}_s{seed}.jsonl"


def hard_instances(nodes: int, agents: int, seed: int, per_family: int = PER_FAMILY) -> list[Instance]:
    """The cell's unlabelled instances, in family order, tagged with their family and seed."""

    rng = np.random.default_rng(seed)
    out = []
    for kind, (family, options) in HARD_FAMILIES.items():
        for _ in range(per_family):
            inst = generate_family(family, nodes, agents, rng, **options)
            out.append(inst.with_meta(family=kind, seed=seed, index=len(out), nodes=nodes, agents=agents))
    return out


def label_hard(inst: Instance, budget: float = DEFAULT_LABEL_BUDGET, work: dict[str, float] | None = None) -> Instance:
    """``inst`` with the labels of the module docstring, each method run for ``budget`` seconds, or with
    ``work`` (method -> work limit) under those work limits and ``budget`` as a time cap."""

    labels: dict[str, dict] = {}
    bound, bound_method = baseline_lower_bound(inst), "baseline"
    best = None
    for method in LABEL_METHODS:
        limits = {"time_limit": budget}
        if work is not None and method in work:
            limits["work_limit"] = work[method]
        try:
            result = solve(inst, method, **limits)
        except BudgetExceeded as exc:
            labels[method] = {"cost": None, "lower_bound": exc.lower_bound, "error": str(exc)}
            if exc.lower_bound is not None and exc.lower_bound > bound:
                bound, bound_method = exc.lower_bound, method
            continue
        labels[method] = {"cost": result.cost, "lower_bound": result.lower_bound, "optimal": result.optimal,
                          "time_s": round(result.time_s, 4), "time_to_best_s": round(result.time_to_best_s, 4)}
        if "work_limit" in limits:
            labels[method].update(work_limit=limits["work_limit"], work_used=result.stats.get("work_used"))
        if result.lower_bound > bound:
            bound, bound_method = result.lower_bound, method
        if best is None or result.cost < best.cost - 1e-9:
            best = result
        if result.optimal:
            bound, bound_method = result.cost, method
            break  # proved: nothing left to find
    extra = {"lower_bound": bound, "lower_bound_method": bound_method, "naive_cost": labels["naive"]["cost"],
             "best_cost": best.cost, "best_method": best.method, "best_budget_s": budget,
             "best_plan": best.plan, "label_budget_s": budget, "labels": labels}
    if work is not None:
        extra["label_work"] = dict(work)
    if best.cost <= bound * (1 + 1e-9) + 1e-9:
        extra.update(optimal_cost=best.cost, optimal_plan=best.plan, solver=best.method)
    return inst.with_meta(**extra)


def label_hard_task(job: tuple[dict, float]) -> dict:
    """Executor task: ``(instance dict, budget[, work])`` -> the labelled line (:func:`label_hard`)."""
    return label_hard(Instance.from_dict(job[0]), *job[1:]).to_dict()


def make_hard_suite(out_dir: str | Path = "data/hard", nodes=HARD_NODES, agents=HARD_AGENTS,
                    per_family: int = PER_FAMILY, budget: float = DEFAULT_LABEL_BUDGET, engine: Executor | int = 2,
                    seed_base: int = HARD_SEED_BASE, resume: bool = False,
                    work: dict[str, float] | None = None) -> list[Path]:
    """Generate and label every cell (one task per instance, on ``engine``: an executor or a number of
    local processes), writing each cell's file atomically as soon as its last line is labelled; with
    ``resume``, cells whose files are complete are kept."""

    cells = [(n, k, hard_cell_seed(n, k, seed_base)) for n in nodes for k in agents]
    per_cell = per_family * len(HARD_FAMILIES)
    paths = {cell: hard_cell_path(out_dir, *cell) for cell in cells}
    if resume:
        cells = [c for c in cells if not (paths[c].exists() and len(load_instances(paths[c])) == per_cell)]
    jobs, owners = [], []
    for cell in cells:
        for inst in hard_instances(cell[0], cell[1], cell[2], per_family):
            jobs.append((inst.to_dict(), budget, work))
            owners.append(cell)
    lines: list[dict | None] = [None] * len(jobs)
    left = {cell: per_cell for cell in cells}

    def done(i: int, line: dict) -> None:
        lines[i] = line
        cell = owners[i]
        left[cell] -= 1
        if not left[cell]:
            text = "".join(json.dumps(x) + "\n" for x, owner in zip(lines, owners) if owner == cell)
            atomic_write_text(paths[cell], text)

    with as_executor(engine) as executor:
        for i, line in enumerate(executor.imap(label_hard_task, jobs,
                                               desc=f"labelling data/hard ({'work limits, ' if work else ''}"
                                                    f"{budget:g} s per method)")):
            done(i, line)
    return list(paths.values())
