"""What every solver returns and the checks every answer passes: replayed cost, budgets, errors."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..dynamics import replay
from ..instance import Instance


class BudgetExceeded(RuntimeError):
    """A solver ran out of its time or memory budget; it returns nothing partial."""


class SolverInputError(ValueError):
    """The instance is outside what this method handles (e.g. ``cjsg`` with 3 agents)."""


@dataclass
class SolveResult:
    """A solver's answer. ``cost`` is always the replayed cost of ``plan``."""

    method: str
    cost: float | None  # None only for a failed learned method (reached is False)
    steps: int
    plan: list[list[int]]
    optimal: bool
    time_s: float
    stats: dict = field(default_factory=dict)
    reached: bool = True

    def to_dict(self) -> dict:
        return {"method": self.method, "cost": self.cost, "steps": self.steps, "plan": self.plan,
                "optimal": self.optimal, "time_s": self.time_s, "reached": self.reached,
                "stats": self.stats}


def finish(inst: Instance, method: str, plan, *, optimal: bool, started: float,
           claimed_cost: float | None = None, stats: dict | None = None) -> SolveResult:
    """Replay ``plan`` and package it; a claimed cost that the replay contradicts is a bug."""
    elapsed = time.perf_counter() - started
    plan = [[int(a) for a in step] for step in plan]
    rep = replay(inst, plan)
    if claimed_cost is not None and not math.isclose(rep.cost, claimed_cost, rel_tol=1e-9, abs_tol=1e-9):
        raise AssertionError(f"{method}: claimed cost {claimed_cost} but the plan replays to {rep.cost}")
    if not rep.reached:
        raise AssertionError(f"{method}: plan does not bring every agent to its goal")
    return SolveResult(method, rep.cost, rep.steps, plan, optimal, elapsed, stats or {}, True)


def failure(inst: Instance, method: str, *, started: float, stats: dict | None = None) -> SolveResult:
    """A learned method whose greedy rollout never reached the goals: no plan, no cost."""
    return SolveResult(method, None, 0, [], False, time.perf_counter() - started, stats or {}, False)


class Deadline:
    """Wall-clock budget; ``check()`` raises :class:`BudgetExceeded` once it has passed."""

    def __init__(self, seconds: float | None, what: str):
        self.seconds = seconds
        self.what = what
        self.end = math.inf if seconds is None else time.perf_counter() + seconds

    def check(self) -> None:
        if time.perf_counter() > self.end:
            raise BudgetExceeded(f"{self.what}: time budget of {self.seconds:g} s exceeded")


def nominal_shortest_paths(inst: Instance, costs: np.ndarray | None = None):
    """All-pairs shortest paths over the EG with per-edge ``costs`` (default: nominal).

    Returns ``(dist, predecessors)`` as scipy's ``dijkstra`` gives them (``(n, n)`` each).
    """
    costs = inst.edge_cost if costs is None else costs
    n = inst.num_nodes
    # scipy's csgraph keeps explicitly stored zeros as zero-cost edges (reduced costs may be 0).
    w = np.asarray(costs, dtype=np.float64)
    graph = csr_matrix((np.concatenate([w, w]), (np.concatenate([inst.edge_u, inst.edge_v]),
                                                  np.concatenate([inst.edge_v, inst.edge_u]))), shape=(n, n))
    return dijkstra(graph, directed=True, return_predecessors=True)


def path_nodes(pred: np.ndarray, source: int, target: int) -> list[int]:
    """Node sequence ``source .. target`` from a predecessor matrix."""
    path = [target]
    while path[-1] != source:
        p = int(pred[source, path[-1]])
        if p < 0:
            raise ValueError(f"node {target} is unreachable from {source}")
        path.append(p)
    return path[::-1]


def walk_plan(paths: list[list[int]]) -> list[list[int]]:
    """Joint actions moving every agent along its node path at once; arrived agents stay."""
    horizon = max(len(p) for p in paths) - 1
    return [[p[min(t + 1, len(p) - 1)] for p in paths] for t in range(horizon)]
