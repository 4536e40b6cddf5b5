"""The benchmark suite (``data/bench/``): versioned cells of instances from 50 x 8 to 2,000 x 128, labelled with bounds.

A *cell* is (nodes, agents). Each holds :data:`PER_FAMILY` instances of every family of
:data:`SUITE_FAMILIES`, interleaved (instance ``i`` is family ``i mod 4``, so any prefix of a cell is
balanced), each drawn from its own seed ``(SUITE_SEED_BASE, nodes, agents, index, attempt)``: one
instance can be rebuilt alone. The *calibration* cell (:data:`CALIBRATION_CELL`) is small enough for
``astar`` to prove every optimum under a work limit, so the tightness of the lower bound is measured
where it can be: a draw that ``astar`` cannot prove within :data:`CALIBRATION_WORK` expansions is
replaced by the next attempt (recorded as ``attempt``; the cell is thereby a little easier than its
family, which the docs say).

Every line is a SPEC section 4 instance plus: ``suite``, ``suite_version``, ``cell``, ``role``
(``calibration`` or ``main``), ``family``, ``index``, ``seed``, ``attempt``; the labels ``naive_cost``,
``baseline_bound`` (SPEC section 7), ``lower_bound`` and ``lower_bound_method`` (``astar`` where it
proved the optimum, else ``baseline``), and on the calibration cell ``optimal_cost``,
``optimal_plan``, ``solver`` and ``label_work_limit``. Every label is computed under work limits
alone, so a rebuild gives byte-identical files on any machine (the files are gzip-compressed with
a zero timestamp).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .executor import Executor, as_executor
from .families import generate_family
from .files import atomic_write_text
from .instance import Instance, InstanceError, load_instances, save_instances
from .solvers import BudgetExceeded, solve
from .solvers.bounds import baseline_lower_bound

SUITE_NAME = "tcgre-bench"
#: Raised whenever a change alters any instance or label: results name the version they were measured on.
SUITE_VERSION = 1
#: (nodes, agents) of the main cells, smallest first.
MAIN_CELLS = ((50, 8), (100, 16), (200, 32), (500, 32), (500, 64), (1000, 64), (1000, 128), (2000, 128))
#: Small instances whose optima ``astar`` proves: 30 nodes x 4 agents take 0.04 s on average (at 50 x 6, up
#: to 7 s each; at 8 agents x 100 nodes astar proves 1 in 12 within 60 s, docs/results/astar_frontier.md).
CALIBRATION_CELL = (30, 4)
#: Family label -> (generator family, options): the three of data/hard and the Voronoi family.
SUITE_FAMILIES: dict[str, tuple[str, dict]] = {
    "roadmap": ("roadmap", {}),
    "grid": ("grid", {}),
    "random-paid": ("random", {"density": "moderate", "support_cost": 0.2}),
    "voronoi": ("voronoi", {}),
}
PER_FAMILY = 8
SUITE_SEED_BASE = 50_000
#: Node expansions ``astar`` may make to prove a calibration optimum (the largest draw of 32 tried needed
#: about 3,300); a draw it cannot prove within them is replaced by the next attempt.
CALIBRATION_WORK = 2_000_000
#: Attempts per calibration instance before the build gives up (never reached at the shipped cell).
MAX_ATTEMPTS = 20


def cell_name(nodes: int, agents: int) -> str:
    return f"{nodes}x{agents}"


def suite_cells() -> list[tuple[str, int, int]]:
    """``(role, nodes, agents)`` of every cell, the calibration cell first."""
    return [("calibration", *CALIBRATION_CELL)] + [("main", n, k) for n, k in MAIN_CELLS]


def cell_path(out_dir: str | Path, role: str, nodes: int, agents: int) -> Path:
    prefix = "calibration_" if role == "calibration" else ""
    return Path(out_dir) / f"{SUITE_NAME}_v{SUITE_VERSION}_{prefix}n{nodes}_a{agents}.jsonl.gz"


def draw(nodes: int, agents: int, index: int, attempt: int = 0) -> Instance:
    """Instance ``index`` of the cell (its family ``index mod 4``), from its own seed."""
    kind = list(SUITE_FAMILIES)[index % len(SUITE_FAMILIES)]
    family, options = SUITE_FAMILIES[kind]
    seed = [SUITE_SEED_BASE, nodes, agents, index, attempt]
    inst = generate_family(family, nodes, agents, np.random.default_rng(seed), **options)
    return inst.with_meta(suite=SUITE_NAME, suite_version=SUITE_VERSION, cell=cell_name(nodes, agents),
                          family=kind, index=index, seed=seed, attempt=attempt)


def label(inst: Instance, role: str) -> Instance | None:
    """``inst`` with its labels (module docstring); None for a calibration draw ``astar`` cannot prove."""
    naive = solve(inst, "naive")
    baseline = baseline_lower_bound(inst)
    extra = {"role": role, "naive_cost": naive.cost, "baseline_bound": baseline, "lower_bound": baseline,
             "lower_bound_method": "baseline"}
    if role == "calibration":
        try:
            exact = solve(inst, "astar", work_limit=CALIBRATION_WORK)
        except BudgetExceeded:
            return None
        extra.update(lower_bound=exact.cost, lower_bound_method="astar", optimal_cost=exact.cost,
                     optimal_plan=exact.plan, solver="astar", label_work_limit=CALIBRATION_WORK)
    return inst.with_meta(**extra)


def label_task(job: tuple[str, int, int, int]) -> dict:
    """Executor task ``(role, nodes, agents, index)`` -> the labelled line (calibration draws retried)."""
    role, nodes, agents, index = job
    for attempt in range(MAX_ATTEMPTS if role == "calibration" else 1):
        labelled = label(draw(nodes, agents, index, attempt), role)
        if labelled is not None:
            return labelled.to_dict()
    raise RuntimeError(f"calibration cell {cell_name(nodes, agents)}: no provable draw for instance {index} in "
                       f"{MAX_ATTEMPTS} attempts (raise CALIBRATION_WORK or shrink the cell)")


def load_suite(folder: str | Path) -> list[Instance]:
    """Every instance of the suite in ``folder``, cell by cell (an :class:`InstanceError` if none)."""
    files = sorted(Path(folder).glob(f"{SUITE_NAME}_v*_*.jsonl.gz"))
    if not files:
        raise InstanceError(f"{folder}: no {SUITE_NAME} files (build them with gnncoord make-eval-set --bench)")
    return [inst for f in files for inst in load_instances(f)]


def make_suite(out_dir: str | Path = "data/bench", per_family: int = PER_FAMILY, engine: Executor | int = 2,
               resume: bool = False) -> Iterator[Path]:
    """Generate and label every cell (one task per instance on ``engine``), writing each cell's file
    atomically once its last line is labelled, then the folder's README; yields each path written.
    With ``resume``, cells whose files hold every instance are kept."""
    per_cell = per_family * len(SUITE_FAMILIES)
    cells = suite_cells()
    paths = {cell: cell_path(out_dir, *cell) for cell in cells}
    todo = cells
    if resume:
        todo = [c for c in cells if not (paths[c].exists() and len(load_instances(paths[c])) == per_cell)]
    jobs = [(role, n, k, i) for role, n, k in todo for i in range(per_cell)]
    lines: dict[tuple, list] = {cell: [None] * per_cell for cell in todo}
    left = {cell: per_cell for cell in todo}
    with as_executor(engine) as executor:
        for job, line in zip(jobs, executor.imap(label_task, jobs, desc=f"building {SUITE_NAME} v{SUITE_VERSION}")):
            cell = job[:3]
            lines[cell][job[3]] = Instance.from_dict(line)
            left[cell] -= 1
            if not left[cell]:
                save_instances(paths[cell], lines[cell])
                yield paths[cell]
    readme = Path(out_dir) / "README.md"
    atomic_write_text(readme, suite_readme([load_instances(paths[c]) for c in cells if paths[c].exists()]))
    yield readme


def suite_readme(cells: list[list[Instance]]) -> str:
    """The folder's README: what the suite is and a table of its cells, from the files themselves."""
    out = [f"# data/bench: the benchmark suite `{SUITE_NAME}` version {SUITE_VERSION}", "",
           "Built by `gnncoord make-eval-set --bench` (`gnncoord/bench_suite.py`, which documents every key); run "
           "by `experiments/bench.py` (`docs/benchmark.md`). One gzip-compressed JSON Lines file per cell; every "
           "line names the suite, its version, cell, family, index and seed. Families are interleaved (instance "
           "`i` is family `i mod 4`: roadmap, obstacle grid, random graph with paid support c' = 0.2, Voronoi "
           "diagram), all with per-agent starts and goals, half of the agents heading for shared goal hubs.", "",
           "| cell (nodes x agents) | role | instances | per family | mean naive / bound | labels |",
           "|---|---|---|---|---|---|"]
    for insts in cells:
        first = insts[0].meta
        families = sorted({i.meta["family"] for i in insts})
        per = {f: sum(i.meta["family"] == f for i in insts) for f in families}
        ratio = float(np.mean([i.meta["naive_cost"] / i.meta["lower_bound"] for i in insts]))
        labels = ("proved optima (astar, work limit)" if first["role"] == "calibration"
                  else "naive cost, baseline bound")
        out.append(f"| {first['cell']} | {first['role']} | {len(insts)} | "
                   f"{', '.join(f'{f} {c}' for f, c in per.items())} | {ratio:.3f} | {labels} |")
    if cells and cells[0][0].meta["role"] == "calibration":
        tight = [i.meta["optimal_cost"] / i.meta["baseline_bound"] for i in cells[0]]
        out += ["", f"On the calibration cell the optimum lies on average {np.mean(tight):.3f} x the baseline bound "
                f"(worst {max(tight):.3f}): the bound's looseness where it can be measured."]
    return "\n".join(out) + "\n"


__all__ = ["SUITE_NAME", "SUITE_VERSION", "MAIN_CELLS", "CALIBRATION_CELL", "SUITE_FAMILIES", "PER_FAMILY",
           "suite_cells", "cell_path", "draw", "label", "load_suite", "make_suite", "suite_readme"]
