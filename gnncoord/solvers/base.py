"""What every solver returns and the checks every answer passes (replayed cost, proved bound), its errors, and
the helpers of the method registries."""

from __future__ import annotations

import importlib
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..dynamics import Replay, replay
from ..instance import Instance
from .bounds import baseline_lower_bound, proved_gap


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


def walk_plan(paths: list[list[int]]) -> list[list[int]]:
    """Joint actions moving every agent along its node path at once; arrived agents stay.

    One index table instead of a loop per step and agent: a team of thousands has millions of entries.
    """
    lengths = np.array([len(p) for p in paths], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    steps = np.arange(1, int(lengths.max()))
    nodes = np.concatenate(paths).astype(np.int64)
    return nodes[offsets[None, :] + np.minimum(steps[:, None], lengths[None, :] - 1)].tolist()


def imported_on_use(module: str, name: str):
    """The solver function ``module.name``, imported at its first call: for methods whose imports are slow
    (torch, the learners) and must not load for the other methods."""
    def solve_on_use(inst: Instance, **options) -> SolveResult:
        return getattr(importlib.import_module(module), name)(inst, **options)

    solve_on_use.__name__ = solve_on_use.__qualname__ = name
    solve_on_use.__doc__ = f"``{module}.{name}``, imported on first use."
    return solve_on_use


def registered(registry: dict, method: str):
    """``registry[method]``; an unknown method is a :class:`SolverInputError` listing the known ones."""
    try:
        return registry[method]
    except KeyError:
        raise SolverInputError(f"unknown method {method!r}; choose from {', '.join(registry)}") from None

