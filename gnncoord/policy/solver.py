"""The trained GNN policy as an anytime solver (``solve --method gnn``): naive and greedy first, then a search.

The searches (``--search``: ``sample``, ``beam``, ``lns``, ``alns``) live in :mod:`gnncoord.policy.search`.
"""

from __future__ import annotations

import contextlib
import math
import time
from pathlib import Path

from ..dynamics import default_max_steps
from ..families import generate_family
from ..instance import Instance
from ..solvers.alns import OFFER_OVERHEAD
from ..solvers.alns import check_options as check_alns_options
from ..solvers.anytime import DEFAULT_TIME_LIMIT, validate_time_limit
from ..solvers.base import SolveResult, SolverInputError
from ..solvers.clock import BudgetExceeded
from ..solvers.tables import CostTables
from .decoding import DECISIONS, PolicyOutcome, run_policy
from .incumbent import WORK_UNIT, PolicyIncumbent, completed_cost  # noqa: F401  (WORK_UNIT re-exported)
from .numpy_policy import NumpyPolicy
from .weights import WeightsUnreadable

#: ``--search`` values of ``solve --method gnn``; ``greedy`` (one time-boxed greedy decode) and
#: ``lns-without-policy`` (the same LNS with no greedy seed, no policy proposals or re-plans: the ablation
#: that measures what the policy adds) serve experiments.
SEARCHES = ("sample", "beam", "lns", "alns", "greedy", "lns-without-policy")
#: ``--inference`` values: ``torch`` runs :class:`~.network.GNNPolicy`; ``numpy`` the same weights in
#: :class:`~.numpy_policy.NumpyPolicy` (greedy, GINE, CPU; no torch import, about 2 s less start-up);
#: ``auto`` takes numpy where it can run the whole job (no time or work limit, ``sample`` / ``greedy``, CPU).
INFERENCE = ("auto", "torch", "numpy")

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[2] / "models" / "default"
#: Share of the time limit the first greedy decode may take before the search starts (it is completed
#: naively where the clock stops it, and run again if the search leaves time). Sampling and greedy let it
#: run to the end; beam and LNS keep time back. On data/hard the team's greedy decode rarely finishes in
#: time and LNS's exact sub-team solves matter more (1 s on 100x16 and 200x32: mean gap 1.141 with 0.1,
#: 1.167 with 0.3). ``alns`` gives it none (docs/learning_from_search.md).
GREEDY_SHARE = {"greedy": 1.0, "sample": 1.0, "beam": 0.5, "lns": 0.1, "alns": 0.0, "lns-without-policy": 0.0}

_LOADED: dict[tuple[str, str], object] = {}
#: The outcome of a decode the budget left no step for: the empty plan (its naive completion is the naive plan).
NO_DECODE = PolicyOutcome([], None, False, 0.0)


def load_policy(checkpoint: str | Path | None = None, device: str = "cpu"):
    """The torch :class:`~.network.GNNPolicy` of ``checkpoint`` (default ``models/default``) on ``device``, loaded
    once per process, with ``policy.objective`` its training signal."""
    # imported on use: torch loads only where the torch engine runs
    from .checkpoint import CheckpointError, load_checkpoint
    from .device import DeviceError, resolve_device

    path = str(checkpoint or DEFAULT_CHECKPOINT)
    try:
        where = str(resolve_device(device))
    except DeviceError as exc:
        raise SolverInputError(str(exc)) from None
    key = (str(Path(path).resolve()), where)
    if key not in _LOADED:
        try:
            policy, _ = load_checkpoint(path, where)
        except CheckpointError as exc:
            raise SolverInputError(f"--checkpoint {exc}") from None
        _LOADED[key] = _warmed(policy.eval())
    return _LOADED[key]


def load_numpy_policy(checkpoint: str | Path | None = None) -> NumpyPolicy | None:
    """The :class:`~.numpy_policy.NumpyPolicy` of ``checkpoint`` (loaded once per process), or None where the
    numpy engine cannot run it (another layer type, a file it cannot read: :func:`load_policy` then says why)."""
    path = str(checkpoint or DEFAULT_CHECKPOINT)
    key = (str(Path(path).resolve()), "numpy")
    if key not in _LOADED:
        try:
            policy = NumpyPolicy.from_checkpoint(path)
        except WeightsUnreadable:
            return None
        _LOADED[key] = _warmed(policy)
    return _LOADED[key]


def _warmed(policy):
    """``policy`` after one decode step of a tiny instance, so that the first timed decode pays no first-call costs."""
    run_policy(policy, [generate_family("grid", 9, 2, seed=0)], greedy=True, max_steps=1)
    return policy


def numpy_runs_it(time_limit: float | None, work_limit: float | None, search: str, device: str) -> bool:
    """Whether ``--inference auto`` can take the numpy engine: one greedy decode per instance, on the CPU."""
    return time_limit is None and work_limit is None and search in ("sample", "greedy") and device == "cpu"


def critic_in_cost_units(policy) -> bool:
    """Whether the policy's critic estimates ``-(cost to go - LB) / scale`` (trained with the cost signal)."""
    return getattr(policy, "objective", "spec") == "cost"


def solve_gnn(inst: Instance, **options) -> SolveResult:
    """One instance; see :func:`solve_gnn_many`."""
    return solve_gnn_many([inst], **options)[0]


def solve_gnn_many(instances: list[Instance], *, checkpoint: str | Path | None = None, device: str = "cpu",
                   time_limit: float | None = None, seed: int = 0, search: str | None = None,
                   beam_max_width: int | None = None, work_limit: float | None = None,
                   decisions: str = "all", inference: str = "auto", repair_view: str = "local",
                   alns_arms: str = "repair", alns_bandit: str = "effort",
                   alns_offer_overhead: float = OFFER_OVERHEAD, cut_walks: bool | None = None,
                   **_ignored) -> list[SolveResult]:
    """Every instance's best plan: the naive plan, the greedy decode (completed naively if it stops short of
    the goals) and what ``search`` finds within ``time_limit`` seconds per instance.

    ``search``: ``sample`` (default; sampled decodes), ``beam`` (critic-scored beam search), ``lns``
    (policy-guided sub-team LNS), ``alns`` (the adaptive LNS with the policy's decodes as a repair arm), or
    ``greedy`` (the greedy decode alone, stopped at ``time_limit``);
    see :mod:`gnncoord.policy.search`. The greedy decode first gets :data:`GREEDY_SHARE` of the time.
    Time a search leaves (beam past its widest round, LNS out of proposals) goes to the greedy decode
    again if the clock had stopped it, then (LNS) to sampling; beam ends there, so a seed gives one
    answer whenever the widest round finishes in time. Without a time limit ``sample`` and ``greedy``
    return the greedy plan (decoded in batches, deterministic) and ``beam`` / ``lns`` get the anytime
    default of :data:`~gnncoord.solvers.anytime.DEFAULT_TIME_LIMIT` seconds. There is always a plan
    (never worse than naive); ``stats["source"]`` says which step found it, ``greedy_cost`` /
    ``greedy_reached`` / ``greedy_completed_cost`` what the greedy decode did alone. Learned plans never
    claim optimality; the bound is the baseline lower bound.

    ``work_limit`` (SPEC section 7) counts :data:`~.search.WORK_UNIT`: every decode and search step draws
    on it as on the clock (the greedy decode at most its :data:`GREEDY_SHARE`), so under a work limit
    alone the answer is a function of the instance, the seed and the limit.

    ``decisions`` (:data:`~.decoding.DECISIONS`): who the greedy decode asks the policy for: every agent
    (``all``, the default) or only agents at decision points (``points``, :mod:`.decision_points`: complete
    plans at 1,000+ nodes in seconds, but it loses coordination the policy finds when asked for everyone,
    docs/decision_points.md); ``stats["decisions"]`` says which.

    ``repair_view`` (``--search alns``): what the policy's repair arm decodes on, :data:`.search.REPAIR_VIEWS`;
    ``alns_arms``: the arms the policy adds to the search, :data:`.search.ALNS_ARMS` (its repair by default);
    ``alns_bandit``: the search's draw rule, :data:`~gnncoord.solvers.alns.BANDIT_RULES`; ``alns_offer_overhead``:
    the share of its time that offering kept plans may take, :data:`~gnncoord.solvers.alns.OFFER_OVERHEAD`.

    ``cut_walks``: the greedy decode's plan, completed, passes :func:`~gnncoord.solvers.walk_pass.cut_unpaid_walks`
    before it is offered (an agent whose walk helps nobody after some step goes home from there by its shortest
    path where that lowers the cost); ``source`` then ends in ``+cut``. None (the default) is on for every search
    but ``alns``, whose own repairs left it no measured gain at 1 s while it spends the search's time
    (docs/decision_points.md, "The walk cut"); ``gnn-nocut`` / ``gnn-points-nocut`` / ``gnn-alns-cut`` in the
    benchmark are the other settings.

    ``inference`` (:data:`INFERENCE`): which implementation of the same weights decides; ``stats["inference"]``
    says which ran. ``auto`` (the default) takes numpy for the greedy decode without limits on the CPU
    (:func:`numpy_runs_it`): the same plans as torch except where two options' scores tie to float rounding
    (docs/decision_points.md, "Start-up"), and no torch import.
    """
    search = search or "sample"
    if search not in SEARCHES:
        raise SolverInputError(f"--search: unknown search {search!r}; choose from {', '.join(SEARCHES)}")
    if decisions not in DECISIONS:
        raise SolverInputError(f"--decisions: unknown mode {decisions!r}; choose from {', '.join(DECISIONS)}")
    if inference not in INFERENCE:
        raise SolverInputError(f"--inference: unknown engine {inference!r}; choose from {', '.join(INFERENCE)}")
    if alns_arms != "repair":
        from .search import ALNS_ARMS  # imported on use: it imports torch, which only the searches need
        if alns_arms not in ALNS_ARMS:
            raise SolverInputError(f"alns_arms: unknown arms {alns_arms!r}; choose from {', '.join(ALNS_ARMS)}")
    check_alns_options(alns_bandit, alns_offer_overhead, prefix="alns_")
    if cut_walks is None:
        cut_walks = search != "alns"
    alns_options = {"view": repair_view, "arms": alns_arms, "bandit": alns_bandit,
                    "offer_overhead": alns_offer_overhead}
    try:
        validate_time_limit(time_limit)
        if work_limit is not None:
            validate_time_limit(work_limit, "--work-limit")
    except ValueError as exc:
        raise SolverInputError(str(exc)) from None
    fits_numpy = numpy_runs_it(time_limit, work_limit, search, device)
    if inference == "numpy" and not fits_numpy:
        raise SolverInputError("--inference numpy: the numpy engine runs one greedy decode on the CPU; drop "
                               "--time-limit, --work-limit and --device, and use --search sample or greedy")
    loading = time.perf_counter()  # outside the time limit (SPEC section 7), reported as ``load_s``
    policy = load_numpy_policy(checkpoint) if inference != "torch" and fits_numpy else None
    if policy is None and inference == "numpy":
        # the torch loader names what is wrong with the file; a file it reads has a layer numpy lacks
        conv = load_policy(checkpoint, device).config.conv
        why = f"its layers are {conv}, and numpy runs gine only" if conv != "gine" else \
            "its file holds data the numpy reader does not take"
        raise SolverInputError(f"--inference numpy: cannot run {checkpoint or DEFAULT_CHECKPOINT} without torch: {why}")
    policy = policy or load_policy(checkpoint, device)
    if search.startswith("lns") or search == "alns":
        import networkx  # noqa: F401  (the LNS's matching library, imported outside the limit as subteam does)
    load_s = round(time.perf_counter() - loading, 4)
    critic = critic_in_cost_units(policy)
    with _torch_threads(policy):
        results = _solve_all(policy, instances, search, time_limit, work_limit, seed, critic, beam_max_width,
                             decisions, alns_options, cut_walks)
    for result in results:
        result.stats.update(load_s=load_s, inference="numpy" if isinstance(policy, NumpyPolicy) else "torch")
    return results


def _torch_threads(policy):
    """One torch thread around a torch policy's work (:func:`gnncoord.threads.single_thread`); nothing for numpy."""
    if isinstance(policy, NumpyPolicy):
        return contextlib.nullcontext()
    from ..threads import single_thread  # imported on use: it imports torch
    return single_thread()


def _solve_all(policy, instances: list[Instance], search: str, time_limit: float | None, work_limit: float | None,
               seed: int, critic: bool, beam_max_width: int | None, decisions: str,
               alns_options: dict | None = None, cut_walks: bool = True) -> list[SolveResult]:
    """:func:`solve_gnn_many` with the policy loaded."""
    if time_limit is None and work_limit is None and search in ("sample", "greedy"):
        started = time.perf_counter()
        greedy = run_policy(policy, instances, greedy=True, decisions=decisions)
        share = (time.perf_counter() - started) / max(len(instances), 1)
        results = []
        for inst, first in zip(instances, greedy):
            best, tables = PolicyIncumbent(inst, float("inf"), time.perf_counter() - share), CostTables(inst)
            best.offer_naive()
            best.offer_prefix(first.plan, tables, "greedy", cut_walks)
            results.append(best.result_of_policy({"search": search, **_greedy_stats(inst, first, tables),
                                                  "samples": 0, "decisions": decisions, "cut_walks": cut_walks}))
        return results
    if time_limit is None:  # a work limit alone runs without a clock
        limit = math.inf if work_limit is not None else DEFAULT_TIME_LIMIT
    else:
        limit = float(time_limit)
    return [_solve_one(policy, inst, search, limit, work_limit, seed, critic, beam_max_width, decisions,
                       alns_options, cut_walks) for inst in instances]


def _greedy_stats(inst: Instance, first, tables: CostTables) -> dict:
    """What the greedy decode did alone: its cost (None unless it reached the goals) and its naive completion's."""
    return {"greedy_cost": first.cost, "greedy_reached": first.reached, "greedy_steps": len(first.plan),
            "greedy_completed_cost": completed_cost(inst, first.plan, tables)[0]}


def _solve_one(policy, inst: Instance, search: str, limit: float, work_limit: float | None, seed: int, critic: bool,
               beam_max_width: int | None, decisions: str, alns_options: dict | None = None,
               cut_walks: bool = True) -> SolveResult:
    """One instance under a limit; ``alns_options``: :func:`.search.alns_search`'s ``view``, ``arms``, ``bandit``,
    ``offer_overhead``."""
    # imported on use: the searches sample with torch, the greedy decode without limits needs none of them
    import torch

    from .search import alns_search, beam_search, lns_search, sample_search

    started = time.perf_counter()
    best = PolicyIncumbent(inst, limit, started, work_limit)
    best.offer_naive()
    stats: dict = {"search": search, "decisions": decisions, "cut_walks": cut_walks}
    try:  # on a team of thousands the tables alone may outlast the limit: the naive plan is then the answer
        tables = CostTables(inst, best.clock)
        share = GREEDY_SHARE[search]
        greedy_deadline = started + share * (best.deadline - started) if share and best.timed() else \
            (best.deadline if share else started)
        # a share of 0 (the ablation) decodes no step: the empty prefix's naive completion never beats naive
        first = (best.decode(policy, [inst], greedy=True, deadline=greedy_deadline, share=share,
                             decisions=decisions) or [NO_DECODE])[0]
        best.offer_prefix(first.plan, tables, "greedy", cut_walks)
        stats.update({**_greedy_stats(inst, first, tables), "greedy_s": round(time.perf_counter() - started, 4)})
        generator = torch.Generator().manual_seed(seed)
        if search == "beam":
            width = {} if beam_max_width is None else {"max_width": beam_max_width}
            stats.update(beam_search(policy, inst, best, tables, seed=seed, score="critic" if critic else "naive",
                                     **width))
        elif search in ("lns", "lns-without-policy"):
            stats.update(lns_search(policy, inst, best, tables, seed=seed, policy_plans=[first.plan],
                                    generator=generator, use_policy=search == "lns"))
        elif search == "alns":
            stats.update(alns_search(policy, inst, best, seed=seed, generator=generator, decisions=decisions,
                                     **(alns_options or {})))
        if search in ("beam", "lns") and not first.reached and len(first.plan) < default_max_steps(inst) \
                and not best.expired() and not best.solved():
            # the search left time and the clock had stopped the greedy decode: it runs again with the rest
            again = best.decode(policy, [inst], greedy=True, deadline=best.deadline, decisions=decisions)
            if again is not None:
                best.offer_prefix(again[0].plan, tables, "greedy", cut_walks)
                stats.update({**_greedy_stats(inst, again[0], tables), "greedy_rerun": True})
        if search in ("sample", "lns"):  # sampling, or the time LNS left once out of proposals
            stats.update(sample_search(policy, inst, best, tables, generator))
    except BudgetExceeded as exc:
        stats["stopped"] = str(exc)
    return best.result_of_policy(stats)
