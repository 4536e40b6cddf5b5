"""Sub-team decomposition: groups formed where coordination pays, solved exactly, run one after another.

In the spirit of independence detection (Standley 2010) and RHOC-A* (Limbu et al.), with
large-neighbourhood search on top:

1. **Singletons.** An agent alone is never supported, so its optimum is its nominal shortest path;
   the plan of all singletons run one after another is the naive plan, the first incumbent.
2. **Pairs where coordination pays.** A cheap score estimates what each pair could save: for each
   risky edge on one agent's supported-cost shortest path, the saving ``c_e - w_e`` less the
   detour the partner would make to pass a support node on its own way. The best-scored pairs
   are solved exactly (``astar``'s search, pruned by what the two pay apart), and a maximum-weight
   matching on the measured savings picks disjoint pairs.
3. **Merges.** Groups whose members score together are merged while the merged group's optimum
   is cheaper than the groups apart, up to :data:`EXACT_GROUP_SIZE` agents (a group whose exact
   solve runs out of its share is retried once by weighted A*, ``w =`` :data:`LARGE_GROUP_WEIGHT`).
4. **Large-neighbourhood improvement** until the time runs out: a random group (drawn by its
   cost) and one or two groups that score with it are re-solved jointly, exactly when small
   enough and by weighted A* otherwise, and kept when cheaper; one step in five instead tries a
   random order of the groups, since the anytime protocol's support pass lets agents that wait
   for their turn support the crossings of the group that moves, and who waits where depends on
   the order.

Composition (SPEC section 7): waiting is free and the objective has no time term, so the plans of
disjoint groups executed one after another, everyone else staying, form a valid plan whose cost is
the sum of theirs. Every composed plan is replayed before it is kept. Every group solve runs under
a share of the budget (:data:`GROUP_SHARE` of the limit, capped at :data:`MAX_GROUP_BUDGET`
seconds), so no single group can use it up.
The bound reported is the baseline bound (sub-team costs are not bounds on the whole team).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..instance import Instance
from .anytime import Incumbent
from .astar import _Model, best_first_search
from .base import BudgetExceeded, SolveResult, nominal_shortest_paths, path_from_row, walk_plan
from .bounds import heuristic_weights

#: Largest group solved by exact A* (larger neighbourhoods use weighted A*).
EXACT_GROUP_SIZE = 4
#: Largest group the improvement phase forms.
MAX_GROUP_SIZE = 8
#: Weight of the bounded-suboptimal search used on groups above the exact size.
LARGE_GROUP_WEIGHT = 1.5
#: Fraction of the time limit one group solve may take, at least MIN_GROUP_BUDGET and at most
#: MAX_GROUP_BUDGET seconds: past the cap a longer limit buys more improvement steps, not slower ones.
GROUP_SHARE = 0.03
MIN_GROUP_BUDGET = 0.02
MAX_GROUP_BUDGET = 0.3
#: Pairs solved exactly per agent in phase 2 (its best-scored partners).
PARTNERS_PER_AGENT = 3
#: Share of improvement steps that try a random order of the groups instead of a re-solve.
ORDER_TRIES = 0.2
#: Memory per group search.
GROUP_MEMORY_BUDGET = 512 * 2**20


@dataclasses.dataclass
class _Group:
    agents: tuple[int, ...]
    cost: float
    plan: list[list[int]]  # group-local joint actions (one entry per member, in ``agents`` order)


class _Decomposition:
    """Per-instance tables, group solves and the composition of group plans."""

    def __init__(self, inst: Instance, incumbent: Incumbent, seed: int):
        self.inst = inst
        self.incumbent = incumbent
        self.rng = np.random.default_rng(seed)
        self.heuristic_cache: dict = {}
        self.budget = min(MAX_GROUP_BUDGET, max(MIN_GROUP_BUDGET, GROUP_SHARE * incumbent.time_limit))
        self.solves = self.exact_solves = self.budget_outs = 0
        sources = sorted(set(inst.starts) | set(inst.goals))
        index = {v: i for i, v in enumerate(sources)}
        dist, pred = nominal_shortest_paths(inst, sources=sources)
        self.single_cost = np.array([dist[index[s], g] for s, g in zip(inst.starts, inst.goals)])
        self.single_plan = [walk_plan([path_from_row(pred[index[s]], s, g)]) for s, g in zip(inst.starts, inst.goals)]
        # Detour of agent j through node z: d(s_j, z) + d(z, g_j) - d(s_j, g_j).
        through = np.stack([dist[index[s]] + dist[index[g]] for s, g in zip(inst.starts, inst.goals)])
        self.scores = self._pair_scores(through - self.single_cost[:, None])

    # ------------------------------------------------------------------ scores
    def _pair_scores(self, detour: np.ndarray) -> np.ndarray:
        """``S[i, j]``: estimated saving of solving agents ``i`` and ``j`` together (symmetric)."""
        inst = self.inst
        N = inst.num_agents
        weights = heuristic_weights(dataclasses.replace(inst, starts=inst.starts[:2], goals=inst.goals[:2], meta={})
                                    if N > 2 else inst)
        cost_of = {(u, v): c for u, v, c in inst.edges}
        risky = [r for r in inst.risky_edges if weights[(r.u, r.v)] < cost_of[(r.u, r.v)]]
        if not risky or N < 2:
            return np.zeros((N, N))
        w_vec = np.array([weights[(u, v)] for u, v, _ in inst.edges])
        # Supported-cost shortest paths from each agent's start (rows in agent order).
        _, pred = nominal_shortest_paths(inst, w_vec, sources=list(inst.starts))
        edge_index = {(r.u, r.v): e for e, r in enumerate(risky)}
        saving = np.array([cost_of[(r.u, r.v)] - weights[(r.u, r.v)] for r in risky])
        on_path = np.zeros((N, len(risky)), dtype=bool)
        for k, (s, g) in enumerate(zip(inst.starts, inst.goals)):
            nodes = path_from_row(pred[k], s, g)
            for a, b in zip(nodes, nodes[1:]):
                e = edge_index.get((min(a, b), max(a, b)))
                if e is not None:
                    on_path[k, e] = True
        # Partner j's cheapest detour to pass some support node of edge e.
        partner_detour = np.stack([detour[:, list(r.support_nodes)].min(axis=1) for r in risky], axis=1)
        gain = np.maximum(0.0, saving[None, None, :] - partner_detour[None, :, :]) * on_path[:, None, :]
        one_way = gain.sum(axis=-1)  # [i, j]: what j's support could save i
        scores = one_way + one_way.T
        np.fill_diagonal(scores, 0.0)
        return scores

    def group_score(self, a: tuple[int, ...], b: tuple[int, ...]) -> float:
        return float(self.scores[np.ix_(a, b)].sum())

    # ------------------------------------------------------------------ solving
    def singleton(self, k: int) -> _Group:
        return _Group((k,), float(self.single_cost[k]), [[a] for (a,) in self.single_plan[k]])

    def solve(self, agents: tuple[int, ...], upper_bound: float) -> _Group | None:
        """The group's best plan cheaper than ``upper_bound`` within a share of the budget, or None."""
        if self.incumbent.remaining() <= 0:
            return None
        inst = self.inst
        sub = dataclasses.replace(inst, starts=tuple(inst.starts[a] for a in agents),
                                  goals=tuple(inst.goals[a] for a in agents), name="", meta={})
        exact = len(agents) <= EXACT_GROUP_SIZE
        model = _Model(sub, symmetry=True, prune=True, heuristic_cache=self.heuristic_cache)
        # An exact solve that runs out of its share is retried once as weighted A* with another share.
        for weight in ((1.0, LARGE_GROUP_WEIGHT) if exact else (LARGE_GROUP_WEIGHT,)):
            remaining = self.incumbent.remaining()
            if remaining <= 0:
                return None
            self.solves += 1
            try:
                found = best_first_search(model, weight=weight, deadline=time.perf_counter() + min(self.budget, remaining),
                                          memory_budget=GROUP_MEMORY_BUDGET, upper_bound=upper_bound,
                                          what="subteam group")
            except BudgetExceeded:
                self.budget_outs += 1
                continue
            self.exact_solves += weight == 1.0
            if found.chain is None:
                return None
            return _Group(tuple(agents), found.cost, model.plan(found.chain))
        return None

    # ------------------------------------------------------------------ composition
    def compose(self, groups: list[_Group]) -> list[list[int]]:
        """Group plans run one after another, everyone else staying (SPEC section 7)."""
        positions = list(self.inst.starts)
        n = self.inst.num_nodes
        plan = []
        for group in groups:
            for step in group.plan:
                joint = list(positions)
                for agent, action in zip(group.agents, step):
                    joint[agent] = action
                    if action != n:
                        positions[agent] = action
                plan.append(joint)
        return plan

    def offer(self, groups: list[_Group]) -> bool:
        """Offer the composition in the given order (the support pass makes the order matter)."""
        return self.incumbent.offer(self.compose(groups), sum(g.cost for g in groups))


def solve_subteam(inst: Instance, *, time_limit: float | None = None, seed: int = 0, **_ignored) -> SolveResult:
    """Best composed plan within ``time_limit`` (module docstring)."""
    import networkx as nx

    started = time.perf_counter()
    incumbent = Incumbent(inst, "subteam", time_limit, started)
    work = _Decomposition(inst, incumbent, seed)
    N = inst.num_agents
    groups = {k: work.singleton(k) for k in range(N)}  # keyed by the group's first agent
    work.offer(list(groups.values()))

    def current() -> list[_Group]:
        return sorted(groups.values(), key=lambda g: g.agents[0])

    # 2. pairs: solve each agent's best-scored partners, then a maximum-weight matching.
    candidates: set[tuple[int, int]] = set()
    for i in range(N):
        order = np.argsort(-work.scores[i], kind="stable")[:PARTNERS_PER_AGENT]
        candidates |= {(min(i, int(j)), max(i, int(j))) for j in order if work.scores[i, j] > 0}
    ranked = sorted(candidates, key=lambda p: -work.scores[p])
    matching_graph = nx.Graph()
    pair_plans = {}
    for i, j in ranked:
        if incumbent.expired():
            break
        apart = groups[i].cost + groups[j].cost
        pair = work.solve((i, j), apart)
        if pair is not None and pair.cost < apart:
            matching_graph.add_edge(i, j, weight=apart - pair.cost)
            pair_plans[(i, j)] = pair
    for i, j in nx.max_weight_matching(matching_graph):
        i, j = min(i, j), max(i, j)
        del groups[j]
        groups[i] = pair_plans[(i, j)]
    work.offer(current())
    phase_s = {"pairs": round(incumbent.elapsed(), 3)}

    # 3. merges while they pay, best-scored first.
    merged = True
    while merged and not incumbent.expired():
        merged = False
        options = []
        keys = sorted(groups)
        for a_i, a in enumerate(keys):
            for b in keys[a_i + 1:]:
                size = len(groups[a].agents) + len(groups[b].agents)
                score = work.group_score(groups[a].agents, groups[b].agents)
                if size <= EXACT_GROUP_SIZE and score > 0:
                    options.append((-score, a, b))
        for _, a, b in sorted(options)[: 2 * N]:
            if incumbent.expired():
                break
            if a not in groups or b not in groups:
                continue
            if len(groups[a].agents) + len(groups[b].agents) > EXACT_GROUP_SIZE:
                continue  # one of them grew in an earlier merge of this round
            apart = groups[a].cost + groups[b].cost
            union = work.solve(tuple(sorted(groups[a].agents + groups[b].agents)), apart)
            if union is not None and union.cost < apart:
                del groups[a], groups[b]
                groups[union.agents[0]] = union
                merged = True
        work.offer(current())

    phase_s["merges"] = round(incumbent.elapsed(), 3)

    # 4. large-neighbourhood improvement until the time runs out.
    lns_tries = lns_kept = 0
    while not incumbent.expired() and len(groups) > 1 and not incumbent.solved():
        keys = sorted(groups)
        slack = np.array([groups[k].cost for k in keys]) + 1e-9
        first = keys[int(work.rng.choice(len(keys), p=slack / slack.sum()))]
        others = [k for k in keys if k != first]
        score = np.array([work.group_score(groups[first].agents, groups[k].agents) for k in others]) + 1e-3
        picks = work.rng.choice(len(others), size=min(len(others), int(work.rng.integers(1, 3))),
                                replace=False, p=score / score.sum())
        chosen = [first, *(others[int(p)] for p in picks)]
        agents = tuple(sorted(a for k in chosen for a in groups[k].agents))
        if len(agents) > MAX_GROUP_SIZE:
            continue
        lns_tries += 1
        if work.rng.random() < ORDER_TRIES:  # another order of the same groups: idle agents differ
            order = current()
            work.rng.shuffle(order)
            lns_kept += work.offer(order)
            continue
        apart = sum(groups[k].cost for k in chosen)
        union = work.solve(agents, apart)
        if union is not None and union.cost < apart:
            for k in chosen:
                del groups[k]
            groups[union.agents[0]] = union
            lns_kept += 1
            work.offer(current())
        if lns_tries > 50 * N and lns_kept == 0:
            break  # nothing left to find in these neighbourhoods
    stats = {"groups": [list(g.agents) for g in current()], "group_solves": work.solves,
             "exact_group_solves": work.exact_solves, "group_budget_outs": work.budget_outs,
             "lns_tries": lns_tries, "lns_kept": lns_kept, "group_budget_s": work.budget,
             "phase_end_s": phase_s, "pairs_tried": len(ranked), "pairs_saving": matching_graph.number_of_edges()}
    return incumbent.result(stats)


__all__ = ["solve_subteam", "EXACT_GROUP_SIZE", "MAX_GROUP_SIZE"]
