"""What every solver returns and the checks every answer passes: replayed cost, budgets, errors."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..dynamics import Replay, replay
from ..instance import Instance
from .bounds import baseline_lower_bound, proved_gap


class BudgetExceeded(RuntimeError):
    """A solver ran out of its time or memory budget; it returns nothing partial.

    ``lower_bound`` is what the search had proved by then (e.g. the largest ``f`` that ``astar``
    expanded), or None.
    """

    def __init__(self, message: str, lower_bound: float | None = None):
        super().__init__(message)
        self.lower_bound = lower_bound


class SolverInputError(ValueError):
    """The instance is outside what this method handles (e.g. ``cjsg`` with 3 agents)."""


@dataclass
class SolveResult:
    """A solver's answer. ``cost`` is always the replayed cost of ``plan``.

    ``lower_bound`` is proved <= the optimal cost (SPEC section 7): the cost itself for an exact
    answer, otherwise the best bound the method proved, never below the baseline bound.
    ``time_to_best_s`` is when the returned plan was found (anytime methods; ``time_s`` otherwise).
    """

    method: str
    cost: float | None  # None only when reached is False
    steps: int
    plan: list[list[int]]
    optimal: bool
    time_s: float
    stats: dict = field(default_factory=dict)
    reached: bool = True
    lower_bound: float | None = None
    time_to_best_s: float | None = None

    @property
    def proved_gap(self) -> float | None:
        """``cost / lower_bound`` (>= 1; 1 proves optimality), None without both."""
        return proved_gap(self.cost, self.lower_bound)

    def to_dict(self) -> dict:
        return {"method": self.method, "cost": self.cost, "steps": self.steps, "plan": self.plan,
                "optimal": self.optimal, "time_s": self.time_s, "reached": self.reached,
                "lower_bound": self.lower_bound, "proved_gap": self.proved_gap,
                "time_to_best_s": self.time_to_best_s, "stats": self.stats}


#: Relative slack under which a cost equal to a proved bound counts as proved optimal.
PROOF_TOLERANCE = 1e-9


def finish(inst: Instance, method: str, plan, *, optimal: bool, started: float,
           claimed_cost: float | None = None, stats: dict | None = None,
           lower_bound: float | None = None, time_to_best: float | None = None,
           proves: bool = True, baseline: float | None = None, replayed: Replay | None = None) -> SolveResult:
    """Replay ``plan`` and package it; a claimed cost that the replay contradicts is a bug.

    The result's bound is the cost when ``optimal``, else the larger of ``lower_bound`` and the
    baseline bound. With ``proves`` (classical methods) a cost that meets its bound is reported as
    proved optimal; learned methods pass False and never claim optimality (their ``proved_gap``
    still shows 1). ``baseline``: the baseline bound when the caller holds it (computed here otherwise:
    thousands of Dijkstra rows on a large team). ``replayed``: the replay of ``plan`` (a list of lists
    of ints) when the caller holds it, as anytime methods do (a large team's plan takes long to replay).
    """
    if replayed is None:
        plan = [[int(a) for a in step] for step in plan]
        rep = replay(inst, plan)
    else:
        rep = replayed
    if claimed_cost is not None and not math.isclose(rep.cost, claimed_cost, rel_tol=1e-9, abs_tol=1e-9):
        raise AssertionError(f"{method}: claimed cost {claimed_cost} but the plan replays to {rep.cost}")
    if not rep.reached:
        raise AssertionError(f"{method}: plan does not bring every agent to its goal")
    if optimal:
        bound = rep.cost
    else:
        baseline = baseline_lower_bound(inst) if baseline is None else baseline
        bound = max(baseline, -math.inf if lower_bound is None else lower_bound)
        if bound > rep.cost * (1 + PROOF_TOLERANCE) + PROOF_TOLERANCE:
            raise AssertionError(f"{method}: lower bound {bound} exceeds the cost {rep.cost} of a valid plan")
        if proves and rep.cost <= bound * (1 + PROOF_TOLERANCE) + PROOF_TOLERANCE:
            optimal, bound = True, rep.cost
    elapsed = time.perf_counter() - started
    return SolveResult(method, rep.cost, rep.steps, plan, optimal, elapsed, stats or {}, True,
                       lower_bound=bound, time_to_best_s=elapsed if time_to_best is None else time_to_best)


class Deadline:
    """A wall-clock budget shared by every phase of a method; ``check()`` raises :class:`BudgetExceeded`
    once it has passed.

    Every loop whose iteration can take long (per agent, per goal, per chunk of Dijkstra rows, per
    search expansion) calls ``check()`` or ``expired()``: a ``perf_counter`` call, far below any
    iteration's own cost, so no phase runs on past the end. ``seconds`` is the budget that messages
    name; ``end`` (a ``time.perf_counter()`` value) defaults to now plus ``seconds`` and may be set
    earlier, as anytime methods do to keep time back for wrapping up.
    """

    def __init__(self, seconds: float | None, what: str, end: float | None = None):
        self.seconds = seconds
        self.what = what
        if end is None:
            end = math.inf if seconds is None else time.perf_counter() + seconds
        self.end = end

    def expired(self) -> bool:
        return time.perf_counter() > self.end

    def remaining(self) -> float:
        return max(0.0, self.end - time.perf_counter())

    def check(self) -> None:
        if time.perf_counter() > self.end:
            budget = "time budget" if self.seconds is None else f"time budget of {self.seconds:g} s"
            raise BudgetExceeded(f"{self.what}: {budget} exceeded")


#: A deadline that never passes (the default of helpers that take one).
NO_DEADLINE = Deadline(None, "unbounded")
#: Dijkstra rows computed per call between two deadline checks (~50 ms on 5,000 nodes).
_ROWS_PER_CHECK = 2**18


def cost_graph(inst: Instance, costs: np.ndarray | None = None) -> csr_matrix:
    """The EG as a scipy CSR matrix, both directions of every edge weighted by ``costs`` (default nominal).

    scipy's csgraph keeps explicitly stored zeros as zero-cost edges (reduced costs may be 0).
    """
    w = np.asarray(inst.edge_cost if costs is None else costs, dtype=np.float64)
    n = inst.num_nodes
    return csr_matrix((np.concatenate([w, w]), (np.concatenate([inst.edge_u, inst.edge_v]),
                                                 np.concatenate([inst.edge_v, inst.edge_u]))), shape=(n, n))


def nominal_shortest_paths(inst: Instance, costs: np.ndarray | None = None, sources: list[int] | None = None,
                           deadline: Deadline = NO_DEADLINE):
    """Shortest paths over the EG with per-edge ``costs`` (default: nominal), from every node or
    only from ``sources``.

    Returns ``(dist, predecessors)`` as scipy's ``dijkstra`` gives them: ``(n, n)`` each, or one row
    per source in ``sources`` order. Computed in chunks of sources with ``deadline.check()`` between
    them (thousands of sources on thousands of nodes take seconds).
    """
    graph = cost_graph(inst, costs)
    n = inst.num_nodes
    sources = list(range(n)) if sources is None else list(sources)
    dist = np.empty((len(sources), n))
    pred = np.empty((len(sources), n), dtype=np.int32)
    for lo, chunk in source_chunks(n, sources, deadline):
        dist[lo:lo + len(chunk)], pred[lo:lo + len(chunk)] = dijkstra(graph, directed=True, indices=chunk,
                                                                      return_predecessors=True)
    return dist, pred


def source_chunks(n: int, sources: list[int], deadline: Deadline | None = None):
    """``(offset, sources)`` chunks for batched Dijkstra calls on ``n`` nodes, ``deadline.check()`` before each."""
    step = max(1, _ROWS_PER_CHECK // max(n, 1))
    for lo in range(0, len(sources), step):
        if deadline is not None:
            deadline.check()
        yield lo, sources[lo:lo + step]


def path_nodes(pred: np.ndarray, source: int, target: int) -> list[int]:
    """Node sequence ``source .. target`` from a predecessor matrix."""
    return path_from_row(pred[source], source, target)


def path_from_row(pred_row: np.ndarray, source: int, target: int) -> list[int]:
    """Node sequence ``source .. target`` from the predecessor row of ``source``."""
    path = [target]
    while path[-1] != source:
        p = int(pred_row[path[-1]])
        if p < 0:
            raise ValueError(f"node {target} is unreachable from {source}")
        path.append(p)
    return path[::-1]


def walk_plan(paths: list[list[int]]) -> list[list[int]]:
    """Joint actions moving every agent along its node path at once; arrived agents stay.

    One index table instead of a loop per step and agent: a team of thousands has millions of entries.
    """
    lengths = np.array([len(p) for p in paths], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    steps = np.arange(1, int(lengths.max()))
    nodes = np.concatenate(paths).astype(np.int64)
    return nodes[offsets[None, :] + np.minimum(steps[:, None], lengths[None, :] - 1)].tolist()
