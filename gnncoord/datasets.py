"""JSG-labelled evaluation sets: seeded instances solved exactly with ``astar``, one file per cell.

A cell is (nodes, agents, density); its file is ``n{nodes}_a{agents}_{density}_s{seed}.jsonl``, with
the seed that reproduces it in the name. Each line is an instance plus ``optimal_cost``,
``optimal_plan``, ``solver`` and ``solve_time_s`` (SPEC section 4).

The shifted small-family sets (``data/shifted``, :func:`make_shifted_sets`) are one file per
:data:`SHIFTED_FAMILIES` entry, 5-30 nodes and 1-4 agents drawn per instance, labelled the same way
plus ``naive_cost``. ``astar`` labels all of them in seconds (slowest line about 2 s), so no family
bounds its sizes or redraws instances.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .executor import Executor, as_executor
from .generator import DENSITIES, generate, generate_grid
from .instance import Instance, InstanceError, is_finite_number, save_instances
from .seed_distribution import ENUMERATE_MAX_NODES, ladder_instances, sample_seed_instance, seed_instances
from .solvers import solve
from .solvers.bounds import baseline_lower_bound

#: Eval seeds start here; training streams are drawn from ``default_rng(train seed)`` and never use them.
EVAL_SEED_BASE = 10_000


#: Cost labels an eval-set line may carry; each must be a finite number >= 0.
COST_LABELS = ("optimal_cost", "best_cost", "naive_cost")
#: Relative slack when comparing a label with the proved lower bound (both are float sums of edge costs).
LABEL_TOLERANCE = 1e-9


def check_labels(instances: list[Instance], where: list[str]) -> None:
    """Raise :class:`InstanceError` naming ``where[i]`` for a cost label that is not a finite number >= 0, or an
    ``optimal_cost`` below the instance's proved lower bound (no plan can cost less: the label is wrong)."""

    for inst, place in zip(instances, where):
        for key in COST_LABELS:
            if key not in inst.meta:
                continue
            value = inst.meta[key]
            if key == "naive_cost" and value is None:
                continue
            if not is_finite_number(value) or value < 0:
                raise InstanceError(f"{place}: {key}: must be a finite number >= 0, got {value!r}")
        if "optimal_cost" in inst.meta:
            bound = baseline_lower_bound(inst)
            if inst.meta["optimal_cost"] < bound - LABEL_TOLERANCE * max(1.0, bound):
                raise InstanceError(f"{place}: optimal_cost {inst.meta['optimal_cost']!r} is below the instance's "
                                 f"proved lower bound {bound:.6g}: the label cannot be a plan's cost")


def cell_seed(base: int, nodes: int, agents: int, density: str) -> int:
    return base + 1000 * DENSITIES.index(density) + 10 * nodes + agents


def cell_path(out_dir: str | Path, nodes: int, agents: int, density: str, seed: int) -> Path:
    return Path(out_dir) / f"n{nodes}_a{agents}_{density}_s{seed}.jsonl"


def label(inst: Instance, time_limit: float | None = None) -> Instance:
    """``inst`` with the exact solver's cost and plan in its ``meta``."""

    result = solve(inst, "astar", time_limit=time_limit)
    return inst.with_meta(optimal_cost=result.cost, optimal_plan=result.plan, solver="astar",
                          solve_time_s=result.time_s)


def _label_line(args: tuple[dict, float | None]) -> dict:
    inst = Instance.from_dict(args[0])
    return label(inst, args[1]).to_dict()


def label_all(instances: list[Instance], engine: Executor | int = 2, time_limit: float | None = None,
              desc: str = "labelling") -> list[Instance]:
    """Label instances on ``engine`` (an executor, or a number of local processes), in order, with a
    progress bar."""
    jobs = [(inst.to_dict(), time_limit) for inst in instances]
    with as_executor(engine, tasks=len(jobs)) as executor:
        lines = executor.map(_label_line, jobs, desc=desc)
    return [Instance.from_dict(d) for d in lines]


def make_eval_set(nodes: int, agents: int, density: str, count: int, seed: int, out_dir: str | Path,
                  engine: Executor | int = 2, **generator_options) -> Path:
    """Generate, label and atomically write one cell; returns its path."""
    rng = np.random.default_rng(seed)
    instances = [generate(None, rng, num_nodes=nodes, num_agents=agents, density=density, **generator_options)
                 for _ in range(count)]
    instances = [inst.with_meta(seed=seed, index=i, density=density) for i, inst in enumerate(instances)]
    labelled = label_all(instances, engine, desc=f"n{nodes} a{agents} {density}")
    path = cell_path(out_dir, nodes, agents, density, seed)
    save_instances(path, labelled)
    return path


# ---------------------------------------------------------------------- shifted small-family sets
#: Seeds of the shifted sets: ``SHIFTED_SEED_BASE + family offset``, away from the exact cells
#: (10_000-12_999), ``data/generalization`` (20_000, 20_001) and the hard suites (40_000 and up).
SHIFTED_SEED_BASE = 30_000
SHIFTED_NODES = (5, 30)
SHIFTED_AGENTS = (1, 4)
SHIFTED_COUNT = 40
#: Grid shapes ``rows x cols`` with ``2 <= rows <= cols`` and 5-30 cells (starts on the left column,
#: goals on the right one, so ``cols >= rows`` keeps them far apart).
GRID_SHAPES = tuple((r, c) for r in range(2, 6) for c in range(r, 16) if 5 <= r * c <= 30)

#: The shifted families. Every instance draws its size (``nodes`` in :data:`SHIFTED_NODES`, or a
#: :data:`GRID_SHAPES` shape for grids; ``agents`` in :data:`SHIFTED_AGENTS`) and its options from
#: the family's seeded stream. An option's value is fixed, or drawn: a list is a uniform choice, an
#: ``(int, int)`` pair a uniform integer in the closed range, a ``(float, float)`` pair a uniform
#: float rounded to 2 decimals. ``kind`` is ``random`` (:func:`gnncoord.generator.generate`) or
#: ``grid`` (:func:`gnncoord.generator.generate_grid`); ``offset`` gives the family's seed.
SHIFTED_FAMILIES: dict[str, dict] = {
    # random trees (the generator's "sparse"), per-agent starts and goals, irregular costs,
    # support from the edge's ends and their neighbours
    "tree": {"offset": 0, "kind": "random", "density": "sparse", "common_endpoints": False,
             "cost_jitter": 0.3, "support": "neighbors"},
    # moderate graphs whose risky edges are supported from 1-3 nodes anywhere in the graph
    "any_support": {"offset": 10, "kind": "random", "density": "moderate", "support": "any",
                    "support_size": (1, 3)},
    # dense graphs where supporting costs c' in [0.1, 0.5] per step
    "dense_paid": {"offset": 20, "kind": "random", "density": "dense", "support_cost": (0.1, 0.5)},
    # 4-neighbour grids, jittered costs, per-agent starts (left column) and goals (right column)
    "grid": {"offset": 30, "kind": "grid", "cost_jitter": 0.5, "support": "neighbors", "common_endpoints": False},
    # moderate graphs, costs jittered by +-50%, per-agent starts and goals
    "jitter_own_goals": {"offset": 40, "kind": "random", "density": "moderate", "cost_jitter": 0.5,
                         "common_endpoints": False},
    # everything drawn at random per instance
    "mixed": {"offset": 50, "kind": ["random", "random", "random", "grid"], "density": list(DENSITIES),
              "support": ["endpoints", "neighbors", "any"], "support_size": (1, 3), "risky_ratio": (0.2, 0.5),
              "cost_jitter": [0.0, (0.1, 0.6)], "support_cost": [0.0, (0.05, 0.5)],
              "common_endpoints": [True, False]},
}
#: Options :func:`gnncoord.generator.generate_grid` takes (``common_endpoints`` becomes ``per_agent_goals``).
_GRID_OPTIONS = ("risky_ratio", "cost_jitter", "support", "support_cost")


def shifted_seed(family: str, base: int = SHIFTED_SEED_BASE) -> int:
    return base + SHIFTED_FAMILIES[family]["offset"]


def shifted_path(out_dir: str | Path, family: str, count: int, seed: int) -> Path:
    (n_lo, n_hi), (a_lo, a_hi) = SHIFTED_NODES, SHIFTED_AGENTS
    return Path(out_dir) / f"shifted_{family}_n{n_lo}-{n_hi}_a{a_lo}-{a_hi}_x{count}_s{seed}.jsonl"


def _draw(value, rng: np.random.Generator):
    """A family option's value for one instance (see :data:`SHIFTED_FAMILIES`)."""
    if isinstance(value, list):
        return _draw(value[int(rng.integers(len(value)))], rng)
    if isinstance(value, tuple):
        lo, hi = value
        if isinstance(lo, int) and isinstance(hi, int):
            return int(rng.integers(lo, hi + 1))
        return round(float(rng.uniform(lo, hi)), 2)
    return value


def shifted_instance(family: str, seed: int, index: int) -> Instance:
    """Instance ``index`` of a family: drawn from ``default_rng([seed, index])`` alone, so each line is
    reproducible on its own. ``meta`` carries ``family``, ``seed``, ``index``, ``density`` (``grid``
    for grids) and ``family_options``, the options it was drawn with."""

    spec = SHIFTED_FAMILIES[family]
    rng = np.random.default_rng([seed, index])
    options = {key: _draw(value, rng) for key, value in spec.items() if key != "offset"}
    kind = options.pop("kind")
    agents = int(rng.integers(SHIFTED_AGENTS[0], SHIFTED_AGENTS[1] + 1))
    if kind == "grid":
        rows, cols = GRID_SHAPES[int(rng.integers(len(GRID_SHAPES)))]
        grid_options = {k: v for k, v in options.items() if k in _GRID_OPTIONS}
        per_agent = not options.get("common_endpoints", True)
        inst = generate_grid(rows, cols, agents, rng, per_agent_goals=per_agent, **grid_options)
        drawn = {"rows": rows, "cols": cols, **grid_options, "common_endpoints": not per_agent}
        density = "grid"
    else:
        nodes = int(rng.integers(SHIFTED_NODES[0], SHIFTED_NODES[1] + 1))
        inst = generate(None, rng, num_nodes=nodes, num_agents=agents, **options)
        drawn, density = options, options["density"]
    return inst.with_meta(family=family, seed=seed, index=index, density=density,
                          family_options={"kind": kind, **drawn})


def shifted_instances(family: str, count: int = SHIFTED_COUNT, seed: int | None = None) -> list[Instance]:
    """The family's first ``count`` unlabelled instances."""
    if family not in SHIFTED_FAMILIES:
        raise ValueError(f"unknown shifted family {family!r} (one of {', '.join(SHIFTED_FAMILIES)})")
    seed = shifted_seed(family) if seed is None else seed
    return [shifted_instance(family, seed, i) for i in range(count)]


def with_naive(inst: Instance) -> Instance:
    """``inst`` with ``naive_cost`` and ``naive_time_s`` (SPEC section 3's naive baseline) in its ``meta``."""

    result = solve(inst, "naive")
    return inst.with_meta(naive_cost=result.cost, naive_time_s=result.time_s)


def make_shifted_sets(out_dir: str | Path = "data/shifted", count: int = SHIFTED_COUNT, engine: Executor | int = 2,
                      families=None, seed_base: int = SHIFTED_SEED_BASE) -> list[Path]:
    """Generate, label with ``astar`` (plus the naive cost) and atomically write one file per family.

    Files are :func:`shifted_path`; each line is a SPEC section 4 instance whose ``meta`` holds
    ``optimal_cost``, ``optimal_plan``, ``solver``, ``solve_time_s``, ``naive_cost``,
    ``naive_time_s`` and the tags of :func:`shifted_instance`. Everything but the two measured
    times depends on the seed alone.
    """
    families = list(SHIFTED_FAMILIES) if families is None else list(families)
    paths = []
    for family in families:
        seed = shifted_seed(family, seed_base)
        instances = shifted_instances(family, count, seed)
        labelled = [with_naive(inst) for inst in label_all(instances, engine, desc=f"shifted {family}")]
        path = shifted_path(out_dir, family, count, seed)
        save_instances(path, labelled)
        paths.append(path)
    return paths


# ---------------------------------------------------------------------- the seed's distribution
#: Seeds of the seed-distribution eval sets: ``SEED_DIST_SEED_BASE + nodes``. Training draws from
#: ``default_rng(train seed)`` streams (small integers), never from these.
SEED_DIST_SEED_BASE = 50_000
SEED_DIST_NODES = (5, 10)
SEED_DIST_COUNT = 200


def seed_dist_path(out_dir: str | Path, nodes: int, agents: int, count: int, seed: int) -> Path:
    return Path(out_dir) / f"seeddist_n{nodes}_a{agents}_x{count}_s{seed}.jsonl"


def seed_dist_instances(nodes: int, count: int, seed: int, agents: int = 2) -> list[Instance]:
    """``count`` draws of :mod:`gnncoord.seed_distribution` at ``nodes`` nodes: distinct members of the
    enumeration where it is enumerable (all of it if ``count`` exceeds its size), else samples."""

    rng = np.random.default_rng(seed)
    if nodes <= ENUMERATE_MAX_NODES:
        pool = seed_instances(nodes, agents)
        picked = [pool[i] for i in sorted(rng.choice(len(pool), size=min(count, len(pool)), replace=False))]
    else:
        picked = [sample_seed_instance(nodes, rng, agents) for _ in range(count)]
    return [inst.with_meta(seed=seed, index=i, density="seeddist", family="seeddist")
            for i, inst in enumerate(picked)]


def make_ladder_set(out_dir: str | Path = "data/seeddist", agents: int = 2, engine: Executor | int = 2) -> Path:
    """The seed's public 10-node training set (:func:`gnncoord.seed_distribution.ladder_instances`, all
    715), astar-labelled with ``naive_cost``: ``ladder_n10_a{agents}_x715.jsonl``."""

    instances = [inst.with_meta(index=i, density="ladder", family="ladder")
                 for i, inst in enumerate(ladder_instances(agents))]
    labelled = [with_naive(inst) for inst in label_all(instances, engine, desc="seed ladder n10")]
    path = Path(out_dir) / f"ladder_n10_a{agents}_x{len(labelled)}.jsonl"
    save_instances(path, labelled)
    return path


def make_seed_dist_sets(out_dir: str | Path = "data/seeddist", nodes=SEED_DIST_NODES, count: int = SEED_DIST_COUNT,
                        agents: int = 2, engine: Executor | int = 2, seed_base: int = SEED_DIST_SEED_BASE) -> list[Path]:
    """One astar-labelled file (with ``naive_cost``) per node count of the seed's distribution, plus, where
    10 is among ``nodes``, the seed's public 10-node ladder set (:func:`make_ladder_set`)."""
    paths = []
    if 10 in nodes:
        paths.append(make_ladder_set(out_dir, agents, engine))
    for n in nodes:
        seed = seed_base + n
        labelled = [with_naive(inst) for inst in label_all(seed_dist_instances(n, count, seed, agents), engine,
                                                             desc=f"seed distribution n{n}")]
        path = seed_dist_path(out_dir, n, agents, len(labelled), seed)
        save_instances(path, labelled)
        paths.append(path)
    return paths
