"""JSG-labelled evaluation sets: seeded instances solved exactly with ``astar``, one file per cell.

A cell is (nodes, agents, density); its file is ``n{nodes}_a{agents}_{density}_s{seed}.jsonl``, with
the seed that reproduces it in the name. Each line is an instance plus ``optimal_cost``,
``optimal_plan``, ``solver`` and ``solve_time_s`` (SPEC section 4).
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from .generator import DENSITIES, generate
from .instance import Instance, atomic_write_text

#: Eval seeds start here; training streams are drawn from ``default_rng(train seed)`` and never use them.
EVAL_SEED_BASE = 10_000


def cell_seed(base: int, nodes: int, agents: int, density: str) -> int:
    return base + 1000 * DENSITIES.index(density) + 10 * nodes + agents


def cell_path(out_dir: str | Path, nodes: int, agents: int, density: str, seed: int) -> Path:
    return Path(out_dir) / f"n{nodes}_a{agents}_{density}_s{seed}.jsonl"


def label(inst: Instance, time_limit: float | None = None) -> Instance:
    """``inst`` with the exact solver's cost and plan in its ``meta``."""
    from .solvers import solve

    result = solve(inst, "astar", time_limit=time_limit)
    return inst.with_meta(optimal_cost=result.cost, optimal_plan=result.plan, solver="astar",
                          solve_time_s=result.time_s)


def _label_line(args: tuple[dict, float | None]) -> dict:
    inst = Instance.from_dict(args[0])
    return label(inst, args[1]).to_dict()


def label_all(instances: list[Instance], workers: int = 2, time_limit: float | None = None,
              desc: str = "labelling") -> list[Instance]:
    """Label instances in a process pool, in order, with a progress bar."""
    from tqdm import tqdm

    jobs = [(inst.to_dict(), time_limit) for inst in instances]
    if workers <= 1 or len(jobs) < 4:
        lines = [_label_line(j) for j in tqdm(jobs, desc=desc, leave=False)]
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            lines = list(tqdm(pool.map(_label_line, jobs, chunksize=4), total=len(jobs), desc=desc, leave=False))
    return [Instance.from_dict(d) for d in lines]


def make_eval_set(nodes: int, agents: int, density: str, count: int, seed: int, out_dir: str | Path,
                  workers: int = 2, **generator_options) -> Path:
    """Generate, label and atomically write one cell; returns its path."""
    rng = np.random.default_rng(seed)
    instances = [generate(None, rng, num_nodes=nodes, num_agents=agents, density=density, **generator_options)
                 for _ in range(count)]
    instances = [inst.with_meta(seed=seed, index=i, density=density) for i, inst in enumerate(instances)]
    labelled = label_all(instances, workers, desc=f"n{nodes} a{agents} {density}")
    path = cell_path(out_dir, nodes, agents, density, seed)
    atomic_write_text(path, "".join(json.dumps(inst.to_dict()) + "\n" for inst in labelled))
    return path
