"""The naive baseline: every agent walks its own nominal shortest path and nobody supports."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..instance import Instance
from .base import SolveResult, finish, walk_plan
from .clock import NO_DEADLINE, Deadline
from .tables import nominal_shortest_paths, path_from_row


@dataclass
class AgentPaths:
    """Every agent's nominal shortest path and its cost, with the Dijkstra rows they came from."""

    paths: list[list[int]]
    costs: np.ndarray  # (N,)
    dist: np.ndarray  # (distinct starts, n): nominal distances from each distinct start
    row: dict[int, int]  # start node -> its row of ``dist``, in node order

    def plan(self) -> list[list[int]]:
        """The naive plan: every agent walks its path at once, nobody supports."""
        return walk_plan(self.paths)

    @property
    def cost(self) -> float:
        return float(sum(self.costs.tolist()))


def agent_paths(inst: Instance, deadline: Deadline = NO_DEADLINE) -> AgentPaths:
    """The naive baseline's paths; ``deadline.check()`` between Dijkstra chunks and agents."""
    sources = sorted(set(inst.starts))  # one Dijkstra per distinct start: O(k (m + n log n)), k x n memory
    row = {s: i for i, s in enumerate(sources)}
    dist, pred = nominal_shortest_paths(inst, sources=sources, deadline=deadline)
    paths = []
    for k, (s, g) in enumerate(zip(inst.starts, inst.goals)):
        if not k % 256:
            deadline.check()
        paths.append(path_from_row(pred[row[s]], s, g))
    costs = np.array([dist[row[s], g] for s, g in zip(inst.starts, inst.goals)])
    return AgentPaths(paths, costs, dist, row)


def solve_naive(inst: Instance, **_ignored) -> SolveResult:
    started = time.perf_counter()
    paths = agent_paths(inst)
    return finish(inst, "naive", paths.plan(), optimal=False, started=started, claimed_cost=paths.cost)
