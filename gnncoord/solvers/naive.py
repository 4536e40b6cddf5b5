"""The naive baseline: every agent walks its own nominal shortest path and nobody supports."""

from __future__ import annotations

import time

from ..instance import Instance
from .base import SolveResult, finish, nominal_shortest_paths, path_nodes, walk_plan


def solve_naive(inst: Instance, **_ignored) -> SolveResult:
    started = time.perf_counter()
    dist, pred = nominal_shortest_paths(inst)
    paths = [path_nodes(pred, s, g) for s, g in zip(inst.starts, inst.goals)]
    claimed = float(sum(dist[s, g] for s, g in zip(inst.starts, inst.goals)))
    return finish(inst, "naive", walk_plan(paths), optimal=False, started=started, claimed_cost=claimed)
