"""The naive baseline: every agent walks its own nominal shortest path and nobody supports."""

from __future__ import annotations

import time

from ..instance import Instance
from .base import SolveResult, finish, nominal_shortest_paths, path_from_row, walk_plan


def solve_naive(inst: Instance, **_ignored) -> SolveResult:
    started = time.perf_counter()
    sources = sorted(set(inst.starts))  # one Dijkstra per distinct start: O(k (m + n log n)), k x n memory
    row = {s: i for i, s in enumerate(sources)}
    dist, pred = nominal_shortest_paths(inst, sources=sources)
    paths = [path_from_row(pred[row[s]], s, g) for s, g in zip(inst.starts, inst.goals)]
    claimed = float(sum(dist[row[s], g] for s, g in zip(inst.starts, inst.goals)))
    return finish(inst, "naive", walk_plan(paths), optimal=False, started=started, claimed_cost=claimed)
