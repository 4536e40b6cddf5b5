"""The trained GNN policy as an anytime solver (``solve --method gnn``): greedy first, then sampled improvements."""

from __future__ import annotations

import time
from pathlib import Path

import torch

from ..instance import Instance
from ..solvers.base import BudgetExceeded, SolveResult, SolverInputError, finish
from ..threads import single_thread
from .decoding import PolicyOutcome, run_policy

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[2] / "models" / "default"
#: Sampled decodes per round of improvement (one batch of copies of the instance).
SAMPLES_PER_ROUND = 8

_LOADED: dict[tuple[str, str], object] = {}


def load_policy(checkpoint: str | Path | None = None, device: str = "cpu"):
    """The policy of ``checkpoint`` (default ``models/default``) on ``device``, loaded once per process."""
    from ..training.ppo import CheckpointError, load_checkpoint
    from .device import DeviceError, resolve_device

    path = str(checkpoint or DEFAULT_CHECKPOINT)
    try:
        where = str(resolve_device(device))
    except DeviceError as exc:
        raise SolverInputError(str(exc)) from None
    key = (str(Path(path).resolve()), where)
    if key not in _LOADED:
        try:
            _LOADED[key] = load_checkpoint(path, where)[0].eval()
        except CheckpointError as exc:
            raise SolverInputError(f"--checkpoint {exc}") from None
    return _LOADED[key]


def solve_gnn(inst: Instance, **options) -> SolveResult:
    """One instance; see :func:`solve_gnn_many`."""
    return solve_gnn_many([inst], **options)[0]


def solve_gnn_many(instances: list[Instance], *, checkpoint: str | Path | None = None, device: str = "cpu",
                   time_limit: float | None = None, seed: int = 0, **_ignored) -> list[SolveResult]:
    """Greedy decoding of every instance in batches; with ``time_limit`` (seconds per instance), sampled
    decodes of each instance until its time is up, keeping the cheapest plan that reached the goals.

    Without a time limit the answer is the greedy plan (deterministic, with cycle breaking). An
    instance with no plan that reaches the goals raises :class:`BudgetExceeded` (exit 3).
    Learned plans never claim optimality; the bound is the baseline lower bound.
    """
    policy = load_policy(checkpoint, device)
    generator = torch.Generator().manual_seed(seed)
    started = time.perf_counter()
    with single_thread():
        greedy = run_policy(policy, instances, greedy=True)
        share = (time.perf_counter() - started) / max(len(instances), 1)
        results = []
        for inst, first in zip(instances, greedy):
            inst_started = time.perf_counter() - share
            best, best_at, samples = first, share, 0
            if time_limit is not None:
                deadline = inst_started + time_limit
                while time.perf_counter() < deadline:
                    trials = run_policy(policy, [inst] * SAMPLES_PER_ROUND, greedy=False, generator=generator,
                                        deadline=deadline)
                    samples += len(trials)
                    for t in trials:
                        if t.reached and (not best.reached or t.cost < best.cost - 1e-12):
                            best, best_at = t, time.perf_counter() - inst_started
            results.append(_result(inst, best, best_at, inst_started, samples, first))
    return results


def _result(inst: Instance, best: PolicyOutcome, best_at: float, started: float, samples: int,
            greedy: PolicyOutcome) -> SolveResult:
    if not best.reached:
        raise BudgetExceeded(f"gnn: no decode reached the goals ({samples} sampled after greedy)")
    return finish(inst, "gnn", best.plan, optimal=False, started=started, claimed_cost=best.cost, proves=False,
                  time_to_best=best_at, stats={"samples": samples, "greedy_cost": greedy.cost,
                                               "greedy_reached": greedy.reached})
