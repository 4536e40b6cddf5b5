"""Adaptive large-neighbourhood search: destroy heuristics and sizes chosen online, agents re-planned concurrently.

The method starts from the best of the naive plan and ``subteam`` given :data:`START_SHARE` of the
budget, and then improves one time-indexed team plan (:class:`~gnncoord.solvers.timeline.Timeline`)
until the limit. Each step:

1. **Destroy.** A heuristic picks a neighbourhood of agents: ``random``; ``interact`` (a seed agent
   drawn by its excess cost, with the agents that stand on the support nodes of the risky edges it
   crosses or cross risky edges whose support nodes it visits); ``region`` (the agents whose plans
   pass within :data:`REGION_HOPS` hops of a risky crossing of the plan); ``goal`` (the agents whose
   goals lie nearest a random agent's: a goal hub); ``excess`` (the agents whose cost lies furthest
   above their own baseline bound ``d_w(s_k, g_k)``). More heuristics plug in (``destroy_heuristics``:
   name -> size -> agents), each one more arm of the bandit, timed with its repair.
2. **Repair**, concurrently with everyone else: the neighbourhood is taken out and its agents are put
   back one at a time, in random order, each by its best response to the plans of the agents in the
   plan at that moment (:func:`~gnncoord.solvers.timeline.best_response`: time-indexed support, so an
   agent can wait for a supporter, be supported by anyone and support anyone). The ``joint`` repair
   first plans a neighbourhood of up to ``lns.EXACT_GROUP_SIZE`` agents together (``subteam``'s group
   search), lays that plan over the others from the first step, then lets each member respond.
3. **Accept** when the team cost, recomputed by the one-step rule from the timeline's tables
   (:meth:`~gnncoord.solvers.timeline.Timeline.team_cost`, no replay), is lower; otherwise the plan is
   restored. Kept plans are offered to the incumbent (replayed, support pass, replayed again) and the
   search carries on from the incumbent's plan where the support pass bettered it. Under a clock an
   offer costs as much as a few LNS steps on a big team (about 4 ms at 1,000 x 128), so a kept plan
   is offered only once the time since the last offer is at least the last offer's duration times
   ``(1 - OFFER_OVERHEAD) / OFFER_OVERHEAD`` (offers take at most :data:`OFFER_OVERHEAD` of the
   search's time), and the last kept plan is always offered when the search ends. Under a work limit
   alone every kept plan is offered at once, so such a run repeats exactly.

The **bandit** (adaptive weights, as in Ropke and Pisinger's ALNS): one roulette wheel each over the
destroy heuristics, the neighbourhood sizes and the repairs; an arm's weight moves by
:data:`REACTION` towards its last reward, the relative saving of the step per second (under a work
limit alone, per re-planned agent: a function of the plan, so such a run repeats exactly), and an
arm's share is its weight plus :data:`EXPLORATION` of the largest weight. The wheel shares out effort,
not draws (:data:`BANDIT_RULES`): an arm is drawn with probability proportional to its share over its
mean effort per try (seconds; under a work limit alone one step, the budget's unit, so there the
draws follow the shares), so a dear arm that does not pay costs the search its exploration share of
the time, not that share of the draws times its price. The weights,
tries, kept steps, savings and effort of every arm are in ``stats["bandit"]``.

The bound reported is :func:`~gnncoord.solvers.bounds.detour_bound` (the baseline bound with the
supporters' detours priced), proved within :data:`~gnncoord.solvers.bounds.DETOUR_SHARE` of the limit.
One LNS step (a destroy and its repair, or one step of the start's ``subteam``) is the unit of the work
limit.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..instance import Instance
from .anytime import Incumbent
from .base import SolveResult, SolverInputError
from .clock import BudgetExceeded
from .lns import EXACT_GROUP_SIZE, WORK_UNIT, Decomposition, SubteamLNS
from .naive import AgentPaths
from .tables import CostTables
from .timeline import COST_TOLERANCE, Geometry, Timeline, best_response

#: Share of the time limit that the start's ``subteam`` gets.
START_SHARE = 0.25
#: Under a work limit, the start's ``subteam`` gets this many LNS steps per agent (at most the limit): a
#: number independent of the limit, so that a larger limit continues the same run and is never dearer.
START_WORK_PER_AGENT = 10
#: Neighbourhood sizes the bandit chooses from (capped at the team size).
SIZES = (1, 2, 4, 8, 16)
#: Destroy heuristics, by name (module docstring).
DESTROYS = ("random", "interact", "region", "goal", "excess")
#: Repairs: everyone re-inserted by best response, or a joint group plan first (more with ``group_planners``).
REPAIRS = ("prioritized", "joint")
#: How far an arm's weight moves towards its last reward.
REACTION = 0.2
#: Share of the largest weight that every arm gets on top of its own (no arm starves).
EXPLORATION = 0.1
#: What a wheel shares out by its weights: ``effort`` (an arm's odds divided by its mean effort per try; the
#: default) or ``draws`` (odds by weight alone, the rule before; kept to measure the two in one run).
BANDIT_RULES = ("effort", "draws")
#: Hops around a risky crossing that make the ``region`` neighbourhood.
REGION_HOPS = 2
#: A joint repair's group search: at most this many seconds, or expansions under a work limit (a
#: step of the loop should cost about as much as a few best responses, ~5 ms each at 500 nodes).
JOINT_BUDGET_S = 0.05
JOINT_EXPANSIONS = 2_000
#: Seconds per plan entry (a step of one agent) of setting the search up (distance tables, the timeline, its
#: cost): ~1 us on the dev box, with a margin of three; the search starts only when the time left affords it.
SETUP_SECONDS_PER_ENTRY = 3e-6
#: The corridor of a best response, in mean nominal edge costs of detour beyond the agent's shortest path.
CORRIDOR_EDGES = 4.0
#: Under a clock, the share of the search's time that offering kept plans to the incumbent may take (module
#: docstring); 0 offers every kept plan at once, as under a work limit alone. Chosen by measurement
#: (docs/alns.md, "Offering kept plans").
OFFER_OVERHEAD = 0.05


class AdaptiveWeights:
    """A roulette wheel over ``arms`` whose weights follow each arm's rewards, sharing out effort rather than
    choices (module docstring)."""

    def __init__(self, arms, rule: str = "effort"):
        if rule not in BANDIT_RULES:
            raise ValueError(f"rule must be one of {', '.join(BANDIT_RULES)}, got {rule!r}")
        self.arms = list(arms)
        self.rule = rule
        self.weight = np.zeros(len(self.arms))
        self.tries = np.zeros(len(self.arms), dtype=np.int64)
        self.kept = np.zeros(len(self.arms), dtype=np.int64)
        self.saving = np.zeros(len(self.arms))
        self.effort = np.zeros(len(self.arms))

    def choose(self, rng: np.random.Generator):
        top = float(self.weight.max())
        share = self.weight + (EXPLORATION * top if top > 0 else 1.0)
        if self.rule == "draws":
            return self.arms[int(rng.choice(len(self.arms), p=share / share.sum()))]
        # An arm's draws are its share over its mean effort per try, so that each arm's share of the *effort*
        # follows its weight: an arm ten times dearer than the others explores at the same cost, not ten times
        # it. Untried arms count the mean effort of the tried ones.
        tried = self.tries > 0
        mean = np.divide(self.effort, self.tries, out=np.zeros(len(self.arms)), where=tried)
        typical = float(mean[tried].mean()) if tried.any() else 1.0
        mean = np.where(tried, np.maximum(mean, 1e-9), max(typical, 1e-9))
        p = share / mean
        return self.arms[int(rng.choice(len(self.arms), p=p / p.sum()))]

    def update(self, arm, reward: float, saving: float, effort: float = 1.0) -> None:
        i = self.arms.index(arm)
        self.tries[i] += 1
        self.kept[i] += saving > 0
        self.saving[i] += saving
        self.effort[i] += effort
        self.weight[i] += REACTION * (reward - self.weight[i])

    def stats(self) -> dict:
        return {str(a): {"tries": int(t), "kept": int(k), "saving": round(float(s), 6), "weight": float(f"{w:.4g}"),
                         "effort": round(float(e), 6)}
                for a, t, k, s, w, e in zip(self.arms, self.tries, self.kept, self.saving, self.weight, self.effort)}


class AdaptiveLNS:
    """The search over one :class:`Timeline`, from the incumbent's plan (module docstring)."""

    def __init__(self, inst: Instance, incumbent: Incumbent, paths: AgentPaths, seed: int, start_plan=None,
                 group_planners=None, destroy_heuristics=None, bandit: str = "effort",
                 offer_overhead: float = OFFER_OVERHEAD):
        check_options(bandit, offer_overhead)  # a SolverInputError, which is a ValueError, for direct callers too
        self.inst = inst
        self.offer_overhead = offer_overhead
        #: when the next kept plan may be offered (perf_counter seconds), and whether a kept plan awaits its offer
        self.offer_due, self.pending = -math.inf, False
        self.offers = self.offers_deferred = 0
        self.incumbent = incumbent
        self.rng = np.random.default_rng([seed, 1])
        self.tables = CostTables(inst, incumbent.clock)
        self.geo = Geometry.of(inst, self.tables, paths.dist, paths.row)
        self.slack = CORRIDOR_EDGES * self.tables.scale
        self.own_bound = self.tables.bound[np.arange(inst.num_agents), list(inst.starts)]
        self.groups = Decomposition(inst, incumbent, seed, paths)
        if incumbent.timed():  # under a work limit alone the expansions cap it: a clock would break the repeat
            self.groups.budget = min(self.groups.budget, JOINT_BUDGET_S)
        self.groups.max_expansions = min(self.groups.max_expansions, JOINT_EXPANSIONS)
        N = inst.num_agents
        #: destroy name -> size -> the agents to take out (pluggable, beside the built-in :data:`DESTROYS`)
        self.destroy_heuristics = dict(destroy_heuristics or {})
        clash = set(self.destroy_heuristics) & set(DESTROYS)
        if clash:
            raise ValueError(f"destroy heuristics {sorted(clash)} would shadow built-in ones")
        self.destroys = AdaptiveWeights((*DESTROYS, *self.destroy_heuristics), bandit)
        self.sizes = AdaptiveWeights([m for m in SIZES if m <= N] or [1], bandit)
        #: repair name -> agents -> a joint plan of the group (:class:`~gnncoord.solvers.lns.Group`) or None
        self.group_planners = {"joint": lambda agents: self.groups.solve(agents, math.inf), **(group_planners or {})}
        self.repairs = AdaptiveWeights(("prioritized", *self.group_planners), bandit)
        self.adopt(start_plan)
        self.steps = self.kept = self.stopped_in_repair = 0

    def adopt(self, plan=None) -> None:
        """Carry on from ``plan``, by default the incumbent's (the support pass may have improved what was offered)."""
        self.timeline = Timeline.from_plan(self.geo, self.incumbent.plan if plan is None else plan)
        self.timeline.compact()
        self.cost = self.timeline.team_cost()
        self.agent_cost = None  # per agent, replayed only when a destroy heuristic asks (:meth:`excess`)

    # ------------------------------------------------------------------ destroy heuristics
    def neighbourhood(self, how: str, size: int) -> list[int]:
        N = self.inst.num_agents
        if size >= N:
            return list(range(N))
        if how in self.destroy_heuristics:
            return [int(k) for k in self.destroy_heuristics[how](size)]
        if how == "random":
            return self.rng.choice(N, size=size, replace=False).tolist()
        if how == "excess":
            return self.draw(self.excess(), size)
        if how == "interact":
            seed = self.draw(self.excess(), 1)[0]
            return [seed, *self.draw(self.interaction(seed), size - 1, exclude=seed)]
        if how == "region":
            return self.draw(self.region(), size)
        if how == "goal":
            k = int(self.rng.integers(N))
            near = self.tables.naive[k][list(self.inst.goals)]  # d(g_j, g_k)
            ties = self.rng.random(N)
            return [int(j) for j in np.lexsort((ties, near))[:size]]
        raise ValueError(f"unknown destroy heuristic {how!r}")

    def draw(self, weight: np.ndarray, size: int, exclude: int | None = None) -> list[int]:
        """``size`` agents drawn without replacement by ``weight`` (agents of weight 0 last, at random)."""
        weight = np.maximum(np.asarray(weight, dtype=np.float64), 0.0) + 1e-12
        if exclude is not None:
            weight[exclude] = 0.0
        size = min(size, int((weight > 0).sum()))
        return self.rng.choice(len(weight), size=size, replace=False, p=weight / weight.sum()).tolist()

    def excess(self) -> np.ndarray:
        """Each agent's cost in the plan above its own baseline bound."""
        if self.agent_cost is None:
            self.agent_cost = self.timeline.costs()
        return self.agent_cost - self.own_bound

    def interaction(self, k: int) -> np.ndarray:
        """Per agent: how often it stands on the support nodes of ``k``'s risky edges, and how many of its
        risky crossings have a support node that ``k`` visits."""
        timeline = self.timeline
        helps_k = np.isin(timeline.positions, timeline.support_nodes_needed(k)).sum(axis=0)
        reachable = np.zeros(len(self.geo.saving), dtype=bool)
        reachable[self.geo.columns_at(timeline.visited(k))[1]] = True
        _, agents, columns = timeline.crossings()
        helped_by_k = np.bincount(agents[reachable[columns]], minlength=self.inst.num_agents)
        out = (helps_k + helped_by_k).astype(np.float64)
        out[k] = 0.0
        return out

    def region(self) -> np.ndarray:
        """Agents whose plans pass near one risky crossing of the plan (a random node without one)."""
        timeline = self.timeline
        steps, agents, _ = timeline.crossings()
        if len(steps):
            i = int(self.rng.integers(len(steps)))
            centre = int(timeline.positions[steps[i], agents[i]])
        else:
            centre = int(self.rng.integers(self.inst.num_nodes))
        indptr, neighbour, _ = self.inst.csr
        near = {centre}
        frontier = [centre]
        for _ in range(REGION_HOPS):
            frontier = [int(u) for v in frontier for u in neighbour[indptr[v]:indptr[v + 1]] if int(u) not in near]
            near.update(frontier)
        return np.isin(timeline.positions, list(near)).sum(axis=0).astype(np.float64)

    # ------------------------------------------------------------------ repair
    def repair(self, agents: list[int], how: str) -> None:
        """Take ``agents`` out and put them back (module docstring); :class:`BudgetExceeded` on the clock."""
        timeline = self.timeline
        for k in agents:
            timeline.remove(k)
        order = [agents[i] for i in self.rng.permutation(len(agents))]
        if how != "prioritized":
            group = self.group_planners[how](tuple(sorted(agents)))
            if group is not None:
                self.lay_over(group)
        for k in order:
            self.incumbent.clock.check()
            if timeline.active[k]:
                timeline.remove(k)
            answer = best_response(timeline, k, self.slack)
            timeline.insert(k, answer.positions, answer.supporting)
        timeline.compact()

    def lay_over(self, group) -> None:
        """Insert a group's joint plan (its own actions, ``n`` = support) from the first step."""
        n = self.inst.num_nodes
        for i, k in enumerate(group.agents):
            positions = [self.inst.starts[k]]
            supporting = []
            for step in group.plan:
                supporting.append(step[i] == n)
                positions.append(positions[-1] if step[i] == n else int(step[i]))
            self.timeline.insert(k, np.array(positions, dtype=np.int64), np.array(supporting, dtype=bool))

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict:
        incumbent = self.incumbent
        N = self.inst.num_agents
        longest = 0.0  # the longest step so far: a step the time left cannot afford is not started
        while N > 1 and not incumbent.expired() and not incumbent.solved():
            if incumbent.timed() and incumbent.remaining() < longest:
                break
            how, size = self.destroys.choose(self.rng), self.sizes.choose(self.rng)
            repair = self.repairs.choose(self.rng) if 1 < size <= EXACT_GROUP_SIZE else "prioritized"
            before = self.timeline.copy()
            began = time.perf_counter()  # before the destroy: a plugged one may cost as much as a repair
            incumbent.spend()
            self.steps += 1
            try:
                agents = self.neighbourhood(how, size)
                self.repair(agents, repair)
            except BudgetExceeded:
                self.timeline = before
                self.stopped_in_repair += 1
                break
            cost = self.timeline.team_cost()
            saving = self.cost - cost
            # what the budget counts: seconds where a clock runs, one step under a work limit alone (so there
            # every arm's effort is the same and the draws follow the weights, as they always did)
            effort = time.perf_counter() - began if incumbent.timed() else 1.0
            if saving > COST_TOLERANCE * max(1.0, self.cost):
                # per second where a clock runs; per re-planned agent under a work limit alone (repeatable)
                reward = saving / self.cost / max(effort if incumbent.timed() else len(agents), 1e-6)
                self.kept += 1
                self.keep(cost)
            else:
                reward, saving = 0.0, 0.0
                self.timeline = before
            longest = max(longest, time.perf_counter() - began)
            self.destroys.update(how, reward, saving, effort)
            self.sizes.update(size, reward, saving, effort)
            if 1 < size <= EXACT_GROUP_SIZE:
                self.repairs.update(repair, reward, saving, effort)
        if self.pending:  # the last kept plan, whatever ended the search
            self.offer_kept()
        return {"alns_steps": self.steps, "alns_kept": self.kept, "plan_steps": self.timeline.steps,
                "alns_offers": self.offers, "alns_offers_deferred": self.offers_deferred,
                "corridor_slack": round(self.slack, 6), "stopped_in_repair": self.stopped_in_repair,
                "bandit": {"rule": f"roulette over adaptive weights (reaction {REACTION}, exploration {EXPLORATION}), "
                                   + ("each draw's odds divided by the arm's mean effort per try; "
                                      if self.repairs.rule == "effort" else "odds by weight alone; ")
                                   + "reward: relative saving per second (per re-planned agent under a work limit "
                                     "alone)",
                           "destroy": self.destroys.stats(), "size": self.sizes.stats(),
                           "repair": self.repairs.stats()}}

    def keep(self, cost: float) -> None:
        """Keep the improved timeline and offer it, or under a clock defer the offer while offers would take more
        than :data:`OFFER_OVERHEAD` of the time (module docstring)."""
        self.agent_cost, self.cost = None, cost
        if self.incumbent.timed() and time.perf_counter() < self.offer_due:
            self.pending = True
            self.offers_deferred += 1
            return
        self.offer_kept()

    def offer_kept(self) -> None:
        """Offer the kept timeline's plan; carry on from the incumbent's plan when the support pass bettered it."""
        began = time.perf_counter()
        self.pending = False
        plan = self.timeline.plan()
        cost = self.cost
        if self.incumbent.affords(plan):
            self.offers += 1
            if self.incumbent.offer(plan, cost, source="alns") and \
                    self.incumbent.cost < cost - COST_TOLERANCE * max(1.0, cost):
                self.adopt()
        if self.offer_overhead > 0:
            ended = time.perf_counter()
            self.offer_due = ended + (ended - began) * (1 - self.offer_overhead) / self.offer_overhead


def check_options(bandit: str, offer_overhead: float, prefix: str = "") -> None:
    """:class:`SolverInputError` naming the option (``prefix`` + its name) unless ``bandit`` is one of
    :data:`BANDIT_RULES` and ``offer_overhead`` lies in [0, 1): the checks of every solver that runs this search,
    made before any work."""
    if bandit not in BANDIT_RULES:
        raise SolverInputError(f"{prefix}bandit: unknown rule {bandit!r}; choose from {', '.join(BANDIT_RULES)}")
    if not 0.0 <= offer_overhead < 1.0:
        raise SolverInputError(f"{prefix}offer_overhead: must lie in [0, 1), got {offer_overhead!r}")


def search_affordable(incumbent: Incumbent, plan, inst: Instance) -> bool:
    """Whether the time left affords setting the search up on ``plan`` (:data:`SETUP_SECONDS_PER_ENTRY` a plan
    entry; always under a work limit alone, whose time left is unbounded)."""
    return not incumbent.expired() and incumbent.remaining() > SETUP_SECONDS_PER_ENTRY * len(plan) * inst.num_agents


def start_with_subteam(inst: Instance, incumbent: Incumbent, paths: AgentPaths, seed: int) -> tuple[dict, list]:
    """``subteam`` on :data:`START_SHARE` of the time limit (:data:`START_WORK_PER_AGENT` under a work limit),
    its plan offered to ``incumbent``; its stats, and its groups' plans side by side from the first step
    (the search's start: as long as the longest group's plan, where the composition one after another
    is as long as all of them together)."""
    time_share = START_SHARE * incumbent.time_limit if incumbent.timed() else None
    work_share = (None if incumbent.work_limit is None
                  else float(min(incumbent.work_limit, START_WORK_PER_AGENT * inst.num_agents)))
    start = Incumbent(inst, "alns start (subteam)", time_share, time.perf_counter(), work_limit=work_share,
                      work_unit=WORK_UNIT)
    start.clock.end = min(start.clock.end, incumbent.clock.end)
    start.deadline = start.clock.end
    # the naive plan as the start's first incumbent, as it stands (a team of thousands takes long to replay)
    start.plan, start.replayed, start.cost, start.source = incumbent.plan, incumbent.replayed, incumbent.cost, "naive"
    start.baseline, start.lower_bound = incumbent.baseline, incumbent.lower_bound
    groups = Decomposition(inst, start, seed, paths)
    search = SubteamLNS(groups)
    stats = search.run()
    incumbent.spend(start.work_used)
    if start.source != "naive" and incumbent.affords(start.plan):
        incumbent.offer(start.plan, start.cost, source="subteam")
    grouped = any(len(g.agents) > 1 for g in search.current())
    plan = groups.side_by_side(search.current()) if grouped and not incumbent.expired() else None
    return {"cost": start.cost, "work_used": start.work_used, "group_solves": stats["group_solves"],
            "lns_kept": stats["lns_kept"]}, plan


def solve_alns(inst: Instance, *, time_limit: float | None = None, seed: int = 0, work_limit: float | None = None,
               bandit: str = "effort", offer_overhead: float = OFFER_OVERHEAD, **_ignored) -> SolveResult:
    """Best plan within ``time_limit`` and ``work_limit`` LNS steps (module docstring); ``bandit``: the wheels'
    rule, :data:`BANDIT_RULES`; ``offer_overhead``: :data:`OFFER_OVERHEAD`."""
    check_options(bandit, offer_overhead)
    imported = time.perf_counter()
    import networkx  # noqa: F401  (the start's subteam needs it; outside the limit, SPEC section 7)

    started = time.perf_counter()
    incumbent = Incumbent(inst, "alns", time_limit, started, work_limit=work_limit, work_unit=WORK_UNIT)
    paths = incumbent.offer_naive()
    stats: dict = {"import_s": round(started - imported, 4)}
    stats["detour_bound"] = incumbent.prove_detour_bound()
    try:
        if inst.num_agents > 1 and not incumbent.solved():
            stats["start"], start_plan = start_with_subteam(inst, incumbent, paths, seed)
            stats["start_source"] = incumbent.source
            if search_affordable(incumbent, start_plan or incumbent.plan, inst):
                stats.update(AdaptiveLNS(inst, incumbent, paths, seed, start_plan, bandit=bandit,
                                         offer_overhead=offer_overhead).run())
    except BudgetExceeded as exc:  # a table of a big team outlasted the limit: the plans so far stand
        stats["stopped"] = str(exc)
    return incumbent.result(stats)


__all__ = ["solve_alns", "check_options",
           "AdaptiveLNS", "AdaptiveWeights", "BANDIT_RULES", "DESTROYS", "SIZES", "REPAIRS", "START_SHARE",
           "OFFER_OVERHEAD"]
