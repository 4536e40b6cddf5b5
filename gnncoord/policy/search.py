"""Searches with the GNN policy for ``solve --method gnn``, each holding a valid plan at every moment."""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from ..disjoint_sets import DisjointSets
from ..dynamics import default_max_steps, joint_step, replay
from ..instance import Instance
from ..solvers.alns import JOINT_BUDGET_S, OFFER_OVERHEAD, AdaptiveLNS, search_affordable, start_with_subteam
from ..solvers.clock import BudgetExceeded
from ..solvers.lns import Decomposition, Group, Proposer, Replanner, SubteamLNS
from ..solvers.tables import CostTables
from .features import build_batch, concat_batches
from .incumbent import PolicyIncumbent, complete_naively, completed_cost, cost_tolerance
from .network import GNNPolicy, agent_log_probs, evaluate_actions, repeat_encoding
from .region import local_instance

#: Sampled decodes per round of ``sample`` (one batch of copies of the instance).
SAMPLES_PER_ROUND = 8
#: Beam search: first width, children per beam state (the greedy action and ``K - 1`` samples), widest round.
BEAM_WIDTH = 2
BEAM_CHILDREN = 4
BEAM_MAX_WIDTH = 256
#: LNS: sampled decodes per policy re-plan of a sub-team, share of improvement steps that ask the policy,
#: weight of one observed policy interaction against the proximity score (in cost units per interaction).
LNS_POLICY_SAMPLES = 3
LNS_POLICY_TRIES = 0.2
LNS_AFFINITY_WEIGHT = 1.0
#: LNS: a policy re-plan of a sub-team may take this share of the time limit (at least an A* group's share).
LNS_POLICY_SHARE = 0.05
#: ALNS: a policy repair's decode of the neighbourhood may take this share of the time limit (at least the
#: ``joint`` repair's group search budget).
ALNS_POLICY_SHARE = 0.02


# ---------------------------------------------------------------------- sample
def sample_search(policy: GNNPolicy, inst: Instance, best: PolicyIncumbent, tables: CostTables,
                  generator: torch.Generator) -> dict:
    """Batches of :data:`SAMPLES_PER_ROUND` sampled decodes until the incumbent's deadline."""
    samples = 0
    while not best.expired() and not best.solved():
        trials = best.decode(policy, [inst] * SAMPLES_PER_ROUND, greedy=False, generator=generator,
                             deadline=best.deadline)
        if trials is None:  # the work left buys no step of a round
            break
        samples += len(trials)
        for t in trials:
            if t.reached and t.cost >= best.cost - cost_tolerance(best.cost):
                continue
            best.offer_prefix(t.plan, tables, "sample")
    return {"samples": samples}


# ---------------------------------------------------------------------- beam
def beam_search(policy: GNNPolicy, inst: Instance, best: PolicyIncumbent, tables: CostTables, *, seed: int = 0,
                score: str = "critic", width: int = BEAM_WIDTH, children: int = BEAM_CHILDREN,
                max_width: int = BEAM_MAX_WIDTH) -> dict:
    """Beam search over joint states, rounds of widths ``width, 2 width, ...`` up to ``max_width`` while time remains.

    Each of the ``B`` kept partial plans is expanded by the policy's greedy joint action and
    ``children - 1`` sampled ones (one featurisation and encoding for all beams). Children are
    deduplicated by state (a state that a kept node of the round already reached as cheaply is dropped:
    its future does not depend on the past), pruned by the admissible bound ``g + LB`` against the
    incumbent, and the best ``B`` by estimated total cost are kept. ``score`` (the estimate):

    ``critic``
        ``g + s * (LB(s) / s - V(s))``, for a checkpoint trained on :mod:`gnncoord.training.cost_signal`
        (its ``V(s)`` estimates ``-(cost to go - LB(s)) / s``, ``s`` the mean edge cost);
    ``naive``
        ``g + naive-to-go(s)``, the cost of the partial plan completed naively (an achievable cost; for
        critics in other units, e.g. SPEC's reward);
    ``bound``
        ``g + LB(s)``, optimistic: it ranks deferring a costly crossing above making it (worst of the
        three with ``models/default`` on eight instances of data/ and data/hard where greedy is not optimal).

    Finished children are offered to the incumbent; so is, at the end of a round, the cheapest naive
    completion ``g + naive-to-go`` of any node (every node is a valid plan once completed). Round ``r``
    samples from a generator seeded by ``(seed, r)``: a seed gives one result for a given number of
    finished rounds.
    """
    rounds = []
    round_index = 0
    while width <= max_width and not best.expired() and not best.solved():
        generator = torch.Generator().manual_seed(seed * 1_000_003 + round_index)
        rounds.append(_beam_round(policy, inst, best, tables, width, children, generator, score))
        round_index += 1
        width *= 2
    return {"beam_rounds": rounds, "beam_score": score}


@torch.no_grad()
def _beam_round(policy, inst, best, tables, width, children, generator, score_by) -> dict:
    N, device = inst.num_agents, policy.device
    goals = np.asarray(inst.goals, dtype=np.int64)
    start = np.asarray(inst.starts, dtype=np.int64)
    parent, action, g, pos = [-1], [None], [0.0], [start]  # search nodes
    seen = {start.tobytes(): 0.0}
    frontier = [0]
    upper, upper_node = float(tables.naive_to_go(start)), 0  # cheapest naive completion of a node
    levels = finished = 0

    def prefix(node: int) -> list[list[int]]:
        steps = []
        while parent[node] >= 0:
            steps.append(action[node])
            node = parent[node]
        return steps[::-1]

    for _ in range(default_max_steps(inst)):
        if not frontier or best.expired():
            break
        P = len(frontier)
        if best.work_left() < P * children:  # a level decodes a step of each of its P x children copies
            break
        best.spend(P * children)
        levels += 1
        try:  # a level of a team of thousands takes seconds: the clock may stop it (the level is dropped)
            batch = build_batch([inst] * P, [pos[i] for i in frontier], best.deadline,
                                policy.config.node_features).to(device)
            encoded = policy.encode(batch)
            acts = [evaluate_actions(policy, batch, greedy=True, encoded=encoded, deadline=best.deadline)[0]]
            if children > 1:
                acts.append(evaluate_actions(policy, concat_batches([batch] * (children - 1)), greedy=False,
                                             generator=generator, encoded=repeat_encoding(encoded, children - 1),
                                             deadline=best.deadline)[0])
        except BudgetExceeded:
            break
        acts = torch.cat(acts).cpu().numpy().reshape(-1, N)  # row c * P + p: copy c of frontier[p]
        par = np.tile(np.asarray(frontier), children)
        before = np.stack([pos[i] for i in par])
        out = joint_step(inst, before, acts)
        child_g = np.asarray([g[i] for i in par]) + out.team_cost
        after = out.next_positions
        bound = child_g + tables.lower_bound(after)
        # deduplicate: one child per state, the cheapest, and only if no kept node reached it as cheaply
        pick: dict[bytes, int] = {}
        for r in range(len(par)):
            key = after[r].tobytes()
            if child_g[r] >= seen.get(key, math.inf) - cost_tolerance(child_g[r]):
                continue
            if bound[r] >= best.cost - cost_tolerance(best.cost):
                continue  # admissible: cannot lead below the incumbent
            if key not in pick or child_g[r] < child_g[pick[key]]:
                pick[key] = r
        rows = sorted(pick.values())
        live = []
        for r in rows:
            node = len(parent)
            parent.append(int(par[r]))
            action.append(acts[r].tolist())
            g.append(float(child_g[r]))
            pos.append(after[r])
            if np.array_equal(after[r], goals):
                finished += 1
                if child_g[r] < best.cost - cost_tolerance(best.cost):
                    best.offer(prefix(node), float(child_g[r]), source="beam")
                continue
            live.append(node)
            home = g[node] + float(tables.naive_to_go(after[r]))
            if home < upper - cost_tolerance(upper):
                upper, upper_node = home, node
        if not live:
            break
        if len(live) > width:
            states = [pos[i] for i in live]
            so_far = np.asarray([g[i] for i in live])
            if score_by == "naive":
                score = so_far + tables.naive_to_go(np.stack(states))
            else:
                score = so_far + tables.lower_bound(np.stack(states))
            if score_by == "critic":
                try:
                    value = policy(build_batch([inst] * len(live), states, best.deadline,
                                               policy.config.node_features).to(device)).cpu().numpy()
                except BudgetExceeded:
                    break
                score = score - tables.scale * value
            keep = np.argsort(score, kind="stable")[:width]
            live = [live[i] for i in sorted(keep)]
        for node in live:
            seen[pos[node].tobytes()] = g[node]
        frontier = live
    if upper < best.cost - cost_tolerance(best.cost):
        best.offer(complete_naively(inst, prefix(upper_node), tables), upper, source="beam+naive-completion")
    return {"width": width, "levels": levels, "nodes": len(parent), "finished": finished}


# ---------------------------------------------------------------------- lns
def interactions(inst: Instance, plan) -> list[tuple[int, int]]:
    """``(mover, supporter)`` for every supported risky crossing of ``plan`` (with ``c~_e < c_e``)."""
    if not plan:
        return []
    n = inst.num_nodes
    cost_of = {(u, v): c for u, v, c in inst.edges}
    risky = {(r.u, r.v): frozenset(r.support_nodes) for r in inst.risky_edges if r.reduced_cost < cost_of[(r.u, r.v)]}
    trajectory = replay(inst, plan).positions
    pairs = []
    for t, joint in enumerate(plan):
        supporters = [k for k, a in enumerate(joint) if a == n]
        if not supporters:
            continue
        here = trajectory[t]
        for k, a in enumerate(joint):
            v = int(here[k])
            if a == n or a == v:
                continue
            nodes = risky.get((min(v, a), max(v, a)))
            if nodes is not None:
                pairs += [(k, s) for s in supporters if s != k and int(here[s]) in nodes]
    return pairs


def union_find_groups(num_agents: int, pairs) -> list[tuple[int, ...]]:
    """Connected components (of two or more agents) of the graph whose edges are ``pairs``."""
    sets = DisjointSets(num_agents)
    for a, b in pairs:
        sets.union(a, b)
    comps: dict[int, list[int]] = {}
    for a in range(num_agents):
        comps.setdefault(sets.find(a), []).append(a)
    return sorted(tuple(c) for c in comps.values() if len(c) > 1)


class PolicyProposer(Proposer):
    """Proximity scores plus the interactions the policy showed (one agent supporting a risky crossing of
    another, in its decodes of the team and of sub-teams), :data:`LNS_AFFINITY_WEIGHT` cost units each."""

    def __init__(self, work: Decomposition, scale: float, policy_plans=()):
        super().__init__(work)
        N = work.inst.num_agents
        self.weight = LNS_AFFINITY_WEIGHT * scale
        self.affinity = np.zeros((N, N))  # policy interactions observed between agents
        for plan in policy_plans:
            self.observe(plan)

    def observe(self, plan, agents: tuple[int, ...] | None = None, inst: Instance | None = None) -> None:
        """Add the interactions of a policy plan (of the sub-team ``agents``, in sub-instance ``inst``)."""
        for a, b in interactions(inst or self.work.inst, plan):
            i, j = (a, b) if agents is None else (agents[a], agents[b])
            self.affinity[i, j] += 1
            self.affinity[j, i] += 1

    def pair_score(self, pair: tuple[int, int]) -> float:
        return float(self.work.scores[pair] + self.weight * self.affinity[pair])

    def scores_with(self, agents: tuple[int, ...], keys: list[int]) -> np.ndarray:
        return self.work.scores_with(agents, keys) + self.weight * self.work.scores_with(agents, keys, self.affinity)

    def merge_options(self, groups, limit: int) -> list[tuple[float, int, int]]:
        return self.work.merge_options(groups, limit, self.work.scores + self.weight * self.affinity)

    def seed_proposals(self) -> list[tuple[int, ...]]:
        """The components (union-find) of the agents the policy made interact, then those pairs, most
        interactions first (the policy's pairs did worse as candidates of the pair matching on data/hard:
        its interactions there are many and incidental)."""
        pairs = sorted(zip(*(side.tolist() for side in np.nonzero(np.triu(self.affinity, 1) > 0))))
        components = [c for c in union_find_groups(self.work.inst.num_agents, pairs) if len(c) > 2]
        return (sorted(components, key=lambda c: (-self.affinity[np.ix_(c, c)].sum(), c))
                + sorted(pairs, key=lambda p: (-self.affinity[p], p)))


class PolicyReplanner(Replanner):
    """A* as the classical hook, and the policy's greedy and sampled decodes of the sub-team on a share
    :data:`LNS_POLICY_TRIES` of the random-neighbourhood steps and whenever A* runs out of its share."""

    def __init__(self, work: Decomposition, proposer: PolicyProposer, policy: GNNPolicy, generator: torch.Generator,
                 tables: CostTables):
        super().__init__(work)
        self.proposer, self.policy, self.generator, self.tables = proposer, policy, generator, tables
        self.counts = {"lns_astar": 0, "lns_policy": 0, "lns_policy_kept": 0}

    def mode(self, rng: np.random.Generator) -> str:
        return "policy" if rng.random() < LNS_POLICY_TRIES else "astar"

    def replan(self, agents: tuple[int, ...], apart: float, mode: str = "astar") -> Group | None:
        found, settled = None, False
        if mode == "astar":
            self.counts["lns_astar"] += 1
            outs = self.work.budget_outs
            found = self.work.solve(agents, apart)
            settled = found is not None or self.work.budget_outs == outs  # a plan, or none cheaper than apart
        if not settled:  # the policy's turn, or a search that ran out of its share
            found = self.policy_plan(agents, apart)
        return found if found is not None and found.cost < apart - cost_tolerance(apart) else None

    def policy_plan(self, agents: tuple[int, ...], apart: float) -> Group | None:
        """The cheapest of the policy's greedy and sampled decodes of the sub-team (completed naively),
        if it is below ``apart``."""
        work, best = self.work, self.work.incumbent
        sub = work.sub_instance(agents)
        share = max(work.budget, LNS_POLICY_SHARE * best.time_limit)
        deadline = time.perf_counter() + min(best.remaining(), share)
        self.counts["lns_policy"] += 1
        outcomes = best.decode(self.policy, [sub], greedy=True, deadline=deadline, share=LNS_POLICY_SHARE) or []
        if time.perf_counter() < deadline:
            outcomes += best.decode(self.policy, [sub] * LNS_POLICY_SAMPLES, greedy=False, generator=self.generator,
                                    deadline=deadline, share=LNS_POLICY_SHARE) or []
        sub_tables = self.tables.of_agents(sub, agents)
        found = None
        for o in outcomes:
            self.proposer.observe(o.plan, agents, sub)
            cost, reached = completed_cost(sub, o.plan, sub_tables)
            if cost < apart - cost_tolerance(apart) and (found is None or cost < found[0]):
                found = (cost, o.plan if reached else complete_naively(sub, o.plan, sub_tables))
        if found is None:
            return None
        self.counts["lns_policy_kept"] += 1
        return Group(agents, found[0], found[1])


def lns_search(policy: GNNPolicy, inst: Instance, best: PolicyIncumbent, tables: CostTables, *, seed: int = 0,
               policy_plans=(), generator: torch.Generator | None = None, use_policy: bool = True) -> dict:
    """Policy-guided sub-team LNS until the incumbent's deadline: :mod:`gnncoord.solvers.lns` with the
    policy's hooks (:class:`PolicyProposer`, :class:`PolicyReplanner`).

    The interactions of ``policy_plans`` (the greedy decode of the team) and of every sub-team decode
    join the proximity scores in every proposal, and their components are proposed before the merges;
    re-plans are A*'s, or the policy's decodes of the sub-team completed naively. ``use_policy=False`` is
    the ablation: the classical hooks, i.e. ``subteam``'s search inside this method. Every composition is
    replayed (with the idle-support pass) before it becomes the incumbent.
    """
    generator = generator or torch.Generator().manual_seed(seed)
    work = Decomposition(inst, best, seed, best.paths)
    proposer = replanner = None
    if use_policy:
        proposer = PolicyProposer(work, tables.scale, policy_plans)
        replanner = PolicyReplanner(work, proposer, policy, generator, tables)
    stats = SubteamLNS(work, proposer, replanner).run()
    interactions_seen = int(proposer.affinity.sum() // 2) if proposer else 0
    counts = replanner.counts if replanner else {"lns_astar": work.solves, "lns_policy": 0, "lns_policy_kept": 0}
    return {**{(k if k.startswith("lns_") else f"lns_{k}"): v for k, v in stats.items()}, **counts,
            "lns_interactions": interactions_seen}


# ---------------------------------------------------------------------- the policy inside the adaptive LNS
#: What a policy repair decodes on: ``local`` (the sub-team's region, :mod:`.region`: the call's cost follows the
#: sub-team, not the graph) or ``whole`` (the whole graph, as before; kept as the ablation).
REPAIR_VIEWS = ("local", "whole")


class PolicyRepair:
    """The ``policy`` repair arm of :class:`~gnncoord.solvers.alns.AdaptiveLNS`: the policy decodes the
    neighbourhood alone (greedy the first time a group is drawn, sampled after) on its local region
    (``view``, :data:`REPAIR_VIEWS`), completed naively; the search lays it over the others and lets each
    member respond, as for its ``joint`` arm."""

    def __init__(self, policy: GNNPolicy, best: PolicyIncumbent, generator: torch.Generator, decisions: str,
                 view: str = "local"):
        if view not in REPAIR_VIEWS:
            raise ValueError(f"view must be one of {', '.join(REPAIR_VIEWS)}, got {view!r}")
        self.policy, self.best, self.generator, self.decisions, self.view = policy, best, generator, decisions, view
        self.seen: set[tuple[int, ...]] = set()
        self.search: AdaptiveLNS | None = None
        self.decodes = self.plans = self.local_decodes = 0
        self.local_nodes: list[int] = []

    def __call__(self, agents: tuple[int, ...]) -> Group | None:
        best = self.best
        sub = self.search.groups.sub_instance(agents)
        share = max(JOINT_BUDGET_S, ALNS_POLICY_SHARE * best.time_limit) if best.timed() else math.inf
        deadline = min(best.deadline, time.perf_counter() + share)
        greedy = agents not in self.seen
        self.seen.add(agents)
        self.decodes += 1
        region = local_instance(sub) if self.view == "local" else None
        if region is not None:
            self.local_decodes += 1
            self.local_nodes.append(region.instance.num_nodes)
        outcomes = best.decode(self.policy, [sub if region is None else region.instance], greedy=greedy,
                               deadline=deadline, share=ALNS_POLICY_SHARE,
                               generator=None if greedy else self.generator, decisions=self.decisions)
        if not outcomes:
            return None
        plan = outcomes[0].plan if region is None else region.global_plan(outcomes[0].plan, sub.num_nodes)
        tables = self.search.tables.of_agents(sub, agents)
        cost, reached = completed_cost(sub, plan, tables)
        self.plans += 1
        return Group(agents, cost, plan if reached else complete_naively(sub, plan, tables))


#: Which arms the policy adds to the adaptive LNS: its decodes as a repair, its disputes as a destroy, or both.
ALNS_ARMS = ("repair", "destroy", "both")


class PolicyDestroy:
    """The ``policy`` destroy arm of :class:`~gnncoord.solvers.alns.AdaptiveLNS`: the agents whose planned
    moves the policy disputes. At one step of the search's plan (drawn among the steps with a risky
    crossing, any step when there is none) the policy scores every agent's planned action, each agent seeing
    its earlier teammates' planned actions as their decisions (:func:`~.network.agent_log_probs`); agents
    are drawn with weight ``1 - p(planned action)``, so the neighbourhood gathers those the policy would
    have moved otherwise. One whole-graph encoding a call; the bandit times it with its repair."""

    def __init__(self, policy: GNNPolicy):
        self.policy = policy
        self.search: AdaptiveLNS | None = None
        self.calls = self.unscored = 0

    def __call__(self, size: int) -> list[int]:
        search = self.search
        inst, timeline = search.inst, search.timeline
        self.calls += 1
        weight = np.ones(inst.num_agents)
        if timeline.steps:
            steps, _, _ = timeline.crossings()
            t = int(steps[search.rng.integers(len(steps))]) if len(steps) else int(search.rng.integers(timeline.steps))
            planned = np.where(timeline.supporting[t], inst.num_nodes, timeline.positions[t + 1])
            batch = build_batch([inst], [timeline.positions[t]], search.incumbent.deadline,
                                self.policy.config.node_features).to(self.policy.device)
            try:
                with torch.no_grad():
                    logp, _ = agent_log_probs(self.policy, batch, torch.from_numpy(planned).to(self.policy.device))
                weight = 1.0 - np.exp(logp.cpu().numpy().astype(np.float64))
            except ValueError:  # a planned action outside the policy's options (not expected): drawn at random
                self.unscored += 1
        return search.draw(weight, size)


def alns_search(policy: GNNPolicy, inst: Instance, best: PolicyIncumbent, *, seed: int = 0,
                generator: torch.Generator | None = None, decisions: str = "all", view: str = "local",
                arms: str = "repair", bandit: str = "effort", offer_overhead: float = OFFER_OVERHEAD) -> dict:
    """``alns`` with the policy in it: the same ``subteam`` start (:func:`~gnncoord.solvers.alns.start_with_subteam`),
    then the adaptive search from the plan ``alns`` starts from (the start's groups side by side, else the
    incumbent), or from the greedy plan where the solver's greedy share gave it time and it is the incumbent, with
    the policy's decode of a neighbourhood (:class:`PolicyRepair`) as one more repair arm. The bandit weighs that arm
    by the savings it brings per second like every other, so the policy is trusted as far as it pays; without the arm
    this is ``alns`` itself. ``arms`` (:data:`ALNS_ARMS`) adds the repair, the destroy (:class:`PolicyDestroy`) or
    both; ``bandit`` is the search's draw rule (:data:`~gnncoord.solvers.alns.BANDIT_RULES`), ``offer_overhead`` the
    share of its time that offering kept plans may take (:data:`~gnncoord.solvers.alns.OFFER_OVERHEAD`).
    ``solve --method gnn --search alns`` gives the greedy decode no time (``GREEDY_SHARE``): on a few 500 x 64
    instances a greedy start that beat ``subteam``'s ended the search above ``alns`` (docs/learning_from_search.md)."""
    if inst.num_agents < 2 or best.expired() or best.solved():
        return {}
    stats: dict = {}
    stats["alns_start"], start_plan = start_with_subteam(inst, best, best.paths, seed)
    # Where alns starts (its groups side by side, even when their cost does not beat naive: a coordinated plan
    # that the search improves faster), unless the greedy plan is the incumbent. Starting from the naive plan
    # whenever the start had not beaten it cost 4% at 1 s with 128 agents, where the start's share rarely does.
    plan = None if best.source.startswith("greedy") else start_plan
    stats["alns_start_source"] = best.source
    if not search_affordable(best, plan or best.plan, inst):
        return stats
    if arms not in ALNS_ARMS:
        raise ValueError(f"arms must be one of {', '.join(ALNS_ARMS)}, got {arms!r}")
    repair = (PolicyRepair(policy, best, generator or torch.Generator().manual_seed(seed), decisions, view)
              if arms != "destroy" else None)
    destroy = PolicyDestroy(policy) if arms != "repair" else None
    search = AdaptiveLNS(inst, best, best.paths, seed, plan,
                         group_planners={"policy": repair} if repair else None,
                         destroy_heuristics={"policy": destroy} if destroy else None, bandit=bandit,
                         offer_overhead=offer_overhead)
    for arm in (repair, destroy):
        if arm is not None:
            arm.search = search
    stats.update(search.run())
    stats["alns_policy_arms"] = arms
    if repair is not None:
        stats.update({"alns_policy_decodes": repair.decodes, "alns_policy_plans": repair.plans,
                      "alns_policy_view": view, "alns_policy_local_decodes": repair.local_decodes,
                      "alns_policy_local_nodes_median": float(np.median(repair.local_nodes)) if repair.local_nodes
                      else None})
    if destroy is not None:
        stats.update({"alns_policy_destroys": destroy.calls, "alns_policy_destroys_unscored": destroy.unscored})
    return stats
