"""One sub-team large-neighbourhood search, its neighbourhood proposals and group re-plans as pluggable hooks.

The team is a set of disjoint groups, each with its plan, improved by re-planning groups together.

:class:`Decomposition` holds the tables (nominal paths, pair scores), the exact group solves and the
composition of group plans into one team plan; :class:`SubteamLNS` runs the phases (pairs, merges,
random neighbourhoods) with a :class:`Proposer` (which groups to try together) and a
:class:`Replanner` (how a group is re-planned). The classical hooks are ``subteam``
(:mod:`gnncoord.solvers.subteam`, which documents the phases); the GNN policy's LNS
(:mod:`gnncoord.policy.search`) adds the interactions it observes to the proposals and its decodes to
the re-plans, and nothing else.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import time

import numpy as np
from scipy.sparse import csr_matrix

from ..instance import Instance
from .anytime import Incumbent
from .astar import SearchModel, best_first_search
from .clock import BudgetExceeded, Deadline
from .naive import AgentPaths
from .tables import goal_trees, heuristic_weights, nominal_shortest_paths, path_from_row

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
#: Most entries (steps x agents) of a plan composed one group after another; beyond it the groups run
#: side by side. An offer replays a plan and runs the support pass over it, ~1.5 us per entry on a
#: 2-core laptop: this keeps an offer near a third of a second (16 agents of data/hard: ~5,000 entries).
SEQUENTIAL_MAX_ENTRIES = 250_000
#: Agents per chunk of the score tables, with a clock check between chunks.
AGENT_CHUNK = 256
#: Under a work limit, the expansions one group search may make (instead of, or besides, its time share):
#: what makes a run a function of the instance, the seed and the limit. About 0.1 s of A* on data/hard.
GROUP_EXPANSIONS = 20_000
#: The unit of an LNS's work limit: one re-plan of a neighbourhood (or one try of another group order).
WORK_UNIT = "LNS steps"


@dataclasses.dataclass
class Group:
    agents: tuple[int, ...]
    cost: float
    plan: list  # group-local joint actions (one entry per member, in ``agents`` order)


class Decomposition:
    """Per-instance tables, group solves and the composition of group plans.

    ``paths`` are the agents' nominal shortest paths the naive plan was made of. The pair scores
    (:meth:`score_pairs`) are built under the incumbent's clock: :class:`BudgetExceeded` once it has
    passed, and the method answers with the plans it has.
    """

    def __init__(self, inst: Instance, incumbent: Incumbent, seed: int, paths: AgentPaths):
        self.inst = inst
        self.incumbent = incumbent
        self.clock: Deadline = incumbent.clock
        self.rng = np.random.default_rng(seed)
        self.heuristic_cache: dict = {}
        # a group solve's time share, or none without a wall clock (a work limit alone)
        self.budget = (min(MAX_GROUP_BUDGET, max(MIN_GROUP_BUDGET, GROUP_SHARE * incumbent.time_limit))
                       if incumbent.timed() else math.inf)
        self.max_expansions = GROUP_EXPANSIONS if incumbent.work_limit is not None else math.inf
        self.solves = self.exact_solves = self.budget_outs = 0
        self.paths = paths
        self.single_cost = paths.costs
        N = inst.num_agents
        self.scores = np.zeros((N, N))
        self.owner = np.arange(N)  # agent -> key (first agent) of its group

    # ------------------------------------------------------------------ scores
    def score_pairs(self) -> None:
        """``scores[i, j]``: estimated saving of solving agents ``i`` and ``j`` together (symmetric).

        ``one_way[i, j]`` sums, over the risky edges on ``i``'s supported-cost shortest path, what
        ``j``'s support there could save ``i``: the edge's saving less ``j``'s cheapest detour
        ``d(s_j, z) + d(z, g_j) - d(s_j, g_j)`` to one of its support nodes ``z``, if positive.
        """
        inst, clock = self.inst, self.clock
        N = inst.num_agents
        weights = heuristic_weights(dataclasses.replace(inst, starts=inst.starts[:2], goals=inst.goals[:2], meta={})
                                    if N > 2 else inst)
        cost_of = {(u, v): c for u, v, c in inst.edges}
        risky = [r for r in inst.risky_edges if weights[(r.u, r.v)] < cost_of[(r.u, r.v)]]
        if not risky or N < 2:
            return
        w_vec = np.array([weights[(u, v)] for u, v, _ in inst.edges])
        starts, start_row = list(self.paths.row), self.paths.row
        goals = sorted(set(inst.goals))
        goal_row = {g: i for i, g in enumerate(goals)}
        # Which risky edges lie on each agent's supported-cost shortest path.
        _, supported_pred = nominal_shortest_paths(inst, w_vec, sources=starts, deadline=clock)
        edge_index = {(r.u, r.v): e for e, r in enumerate(risky)}
        on_path_agent, on_path_edge = [], []
        for k, (s, g) in enumerate(zip(inst.starts, inst.goals)):
            if not k % AGENT_CHUNK:
                clock.check()
            nodes = path_from_row(supported_pred[start_row[s]], s, g)
            edges = {edge_index.get((min(a, b), max(a, b))) for a, b in zip(nodes, nodes[1:])} - {None}
            on_path_agent += [k] * len(edges)
            on_path_edge += sorted(edges)
        on_path = csr_matrix((np.ones(len(on_path_agent)), (on_path_agent, on_path_edge)), shape=(N, len(risky)))
        del supported_pred
        # Each partner's cheapest detour to some support node of each risky edge, as the gain it allows.
        to_goal = goal_trees(inst, clock).dist  # rows in ``goals`` order: the distinct goals, ascending
        saving = np.array([cost_of[(r.u, r.v)] - weights[(r.u, r.v)] for r in risky])
        support = np.concatenate([np.asarray(r.support_nodes, dtype=np.int64) for r in risky])
        first_support = np.cumsum([0] + [len(r.support_nodes) for r in risky[:-1]])
        agent_start = np.array([start_row[s] for s in inst.starts])
        agent_goal = np.array([goal_row[g] for g in inst.goals])
        gain = np.empty((N, len(risky)))
        for lo in range(0, N, AGENT_CHUNK):
            clock.check()
            hi = min(N, lo + AGENT_CHUNK)
            detour = (self.paths.dist[agent_start[lo:hi]][:, support] + to_goal[agent_goal[lo:hi]][:, support]
                      - self.single_cost[lo:hi, None])
            gain[lo:hi] = np.maximum(0.0, saving - np.minimum.reduceat(detour, first_support, axis=1))
        del to_goal
        scores = np.empty((N, N))
        for lo in range(0, N, AGENT_CHUNK):
            clock.check()
            scores[lo:lo + AGENT_CHUNK] = on_path[lo:lo + AGENT_CHUNK] @ gain.T  # one_way[i, j]
        scores += scores.T
        np.fill_diagonal(scores, 0.0)
        self.scores = scores

    def best_partners(self, i: int) -> np.ndarray:
        """Agent ``i``'s :data:`PARTNERS_PER_AGENT` best-scored partners (ties: lower index), all with score > 0."""
        row = self.scores[i]
        positive = np.flatnonzero(row > 0)
        return positive[np.argsort(-row[positive], kind="stable")[:PARTNERS_PER_AGENT]]

    def scores_with(self, agents: tuple[int, ...], keys: list[int], scores: np.ndarray | None = None) -> np.ndarray:
        """The pair scores of ``agents`` summed with each group of ``keys``, in one pass over the team
        (``scores``: another agent-pair matrix instead of the pair scores)."""
        scores = self.scores if scores is None else scores
        per_key = np.bincount(self.owner, weights=scores[list(agents)].sum(axis=0), minlength=len(self.owner))
        return per_key[keys]

    def merge_options(self, groups: dict[int, Group], limit: int,
                      scores: np.ndarray | None = None) -> list[tuple[float, int, int]]:
        """``(-score, a, b)`` of the ``limit`` best-scored pairs of groups ``a < b`` (keys) that score together
        and fit :data:`EXACT_GROUP_SIZE` together, best first (ties by keys); ``scores`` as in :meth:`scores_with`.

        Group scores come from the agent-pair matrix a chunk of groups at a time, with a clock check
        between chunks (a team of thousands has millions of pairs of groups)."""
        scores = self.scores if scores is None else scores
        keys = sorted(groups)
        sizes = np.array([len(groups[k].agents) for k in keys])
        rank = np.empty(len(self.owner), dtype=np.int64)
        rank[keys] = np.arange(len(keys))
        member = csr_matrix((np.ones(len(self.owner)), (rank[self.owner], np.arange(len(self.owner)))),
                            shape=(len(keys), len(self.owner)))
        best: list[tuple[float, int, int]] = []
        for lo in range(0, len(keys), AGENT_CHUNK):
            self.clock.check()
            hi = min(len(keys), lo + AGENT_CHUNK)
            block = (member[lo:hi] @ scores) @ member.T  # group scores of groups lo..hi with every group
            block = np.asarray(block)
            rows, cols = np.nonzero((block > 0) & (sizes[lo:hi, None] + sizes[None, :] <= EXACT_GROUP_SIZE)
                                    & (np.arange(lo, hi)[:, None] < np.arange(len(keys))[None, :]))
            values = block[rows, cols]
            if len(values) > limit:  # only the best can make the cut: keep every value tying the limit-th
                top = values >= np.partition(values, len(values) - limit)[len(values) - limit]
                rows, cols, values = rows[top], cols[top], values[top]
            best = heapq.nsmallest(limit, best + [(-v, keys[lo + r], keys[c]) for v, r, c in
                                                  zip(values.tolist(), rows.tolist(), cols.tolist())])
        return best

    # ------------------------------------------------------------------ solving
    def singleton(self, k: int) -> Group:
        return Group((k,), float(self.single_cost[k]), list(zip(self.paths.paths[k][1:])))  # one 1-tuple a step

    def sub_instance(self, agents: tuple[int, ...]) -> Instance:
        """The instance of the sub-team ``agents`` alone (their starts and goals, in that order)."""
        inst = self.inst
        return dataclasses.replace(inst, starts=tuple(inst.starts[a] for a in agents),
                                   goals=tuple(inst.goals[a] for a in agents), name="", meta={})

    def solve(self, agents: tuple[int, ...], upper_bound: float) -> Group | None:
        """The group's best plan cheaper than ``upper_bound`` within a share of the budget, or None."""
        if self.incumbent.remaining() <= 0:
            return None
        sub = self.sub_instance(agents)
        exact = len(agents) <= EXACT_GROUP_SIZE
        share = min(self.budget, self.incumbent.remaining())
        try:
            model = SearchModel(sub, symmetry=True, prune=True, heuristic_cache=self.heuristic_cache,
                                clock=Deadline(share if math.isfinite(share) else None, "subteam group"))
        except BudgetExceeded:  # the distance tables of a big graph outlasted the share
            self.budget_outs += 1
            return None
        # An exact solve that runs out of its share is retried once as weighted A* with another share.
        for weight in ((1.0, LARGE_GROUP_WEIGHT) if exact else (LARGE_GROUP_WEIGHT,)):
            remaining = self.incumbent.remaining()
            if remaining <= 0:
                return None
            self.solves += 1
            try:
                found = best_first_search(model, weight=weight, deadline=time.perf_counter() + min(self.budget, remaining),
                                          memory_budget=GROUP_MEMORY_BUDGET, upper_bound=upper_bound,
                                          max_expansions=self.max_expansions, what="subteam group")
            except BudgetExceeded:
                self.budget_outs += 1
                continue
            self.exact_solves += weight == 1.0
            if found.chain is None:
                return None
            return Group(tuple(agents), found.cost, model.plan(found.chain))
        return None

    def regroup(self, group: Group) -> None:
        """Record that ``group``'s members now belong to it (for :meth:`scores_with` / :meth:`merge_options`)."""
        self.owner[list(group.agents)] = group.agents[0]

    # ------------------------------------------------------------------ composition
    def compose(self, groups: list[Group]) -> tuple[list[list[int]], float | None]:
        """The groups' plans as one team plan, and its cost when the layout makes it exact.

        One after another, everyone else staying (SPEC section 7: the cost is the sum of theirs) while
        that takes at most :data:`SEQUENTIAL_MAX_ENTRIES` entries. Beyond, side by side from the first
        step, each group's members staying once done: support only lowers a mover's cost and moves do
        not interact otherwise, so that plan costs at most the sum (the replay tells how much).
        """
        if self.sequential(groups):
            return self._one_after_another(groups), sum(g.cost for g in groups)
        return self.side_by_side(groups), None

    def _one_after_another(self, groups: list[Group]) -> list[list[int]]:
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

    def side_by_side(self, groups: list[Group]) -> list[list[int]]:
        """The groups' plans at once from the first step, each group's members staying once done."""
        positions = list(self.inst.starts)
        n = self.inst.num_nodes
        plan = []
        for t in range(max(len(g.plan) for g in groups)):
            joint = list(positions)
            for group in groups:
                if t < len(group.plan):
                    for agent, action in zip(group.agents, group.plan[t]):
                        joint[agent] = action
                        if action != n:
                            positions[agent] = action
            plan.append(joint)
        return plan

    def sequential(self, groups: list[Group]) -> bool:
        """Whether :meth:`compose` runs ``groups`` one after another (so that their order matters)."""
        return sum(len(g.plan) for g in groups) * self.inst.num_agents <= SEQUENTIAL_MAX_ENTRIES

    def offer(self, groups: list[Group]) -> bool:
        """Offer the composition in the given order (the support pass makes the order matter), unless
        too little of the limit is left to replay it."""
        plan, cost = self.compose(groups)
        if not self.incumbent.affords(plan):
            return False
        return self.incumbent.offer(plan, cost, source="lns")


def disjoint_pairs(graph, clock: Deadline) -> list[tuple[int, int]]:
    """A maximum-weight matching of ``graph``, component by component (networkx's blossom algorithm is
    cubic in a component's size); once ``clock`` has passed, the other components are matched greedily,
    heaviest pair first."""
    # imported on use: networkx loads only where a graph algorithm needs it
    import networkx as nx

    pairs = []
    for nodes in sorted(nx.connected_components(graph), key=min):
        part = graph.subgraph(nodes)
        if not clock.expired():
            pairs += [tuple(sorted(e)) for e in nx.max_weight_matching(part)]
            continue
        taken = set()
        for i, j, _ in sorted(part.edges(data="weight"), key=lambda e: (-e[2], min(e[:2]), max(e[:2]))):
            if i not in taken and j not in taken:
                taken |= {i, j}
                pairs.append((min(i, j), max(i, j)))
    return pairs


class Proposer:
    """Which groups are tried together: the classical hooks score a pair of agents by proximity alone
    (:meth:`Decomposition.score_pairs`). A subclass adds its own evidence and may seed proposals."""

    def __init__(self, work: Decomposition):
        self.work = work

    def pair_score(self, pair: tuple[int, int]) -> float:
        """Estimated worth of planning the two agents of ``pair`` together."""
        return float(self.work.scores[pair])

    def scores_with(self, agents: tuple[int, ...], keys: list[int]) -> np.ndarray:
        """The summed pair scores of ``agents`` with each group of ``keys``."""
        return self.work.scores_with(agents, keys)

    def merge_options(self, groups: dict[int, Group], limit: int) -> list[tuple[float, int, int]]:
        """The best-scored pairs of groups to merge (:meth:`Decomposition.merge_options`)."""
        return self.work.merge_options(groups, limit)

    def seed_proposals(self) -> list[tuple[int, ...]]:
        """Sets of agents whose groups are re-planned together before the merges (none: classical)."""
        return []


class Replanner:
    """How a group is re-planned: the classical hook is :meth:`Decomposition.solve` (exact A* up to
    :data:`EXACT_GROUP_SIZE` agents, weighted A* above, within a share of the budget)."""

    def __init__(self, work: Decomposition):
        self.work = work

    def mode(self, rng: np.random.Generator) -> str:
        """The kind of re-plan of one random-neighbourhood step (drawn from ``rng`` where there is a choice)."""
        return "astar"

    def replan(self, agents: tuple[int, ...], apart: float, mode: str = "astar") -> Group | None:
        """A plan of the sub-team ``agents`` cheaper than ``apart`` (what its groups cost apart), or None."""
        found = self.work.solve(agents, apart)
        return found if found is not None and found.cost < apart else None


class SubteamLNS:
    """The search over one :class:`Decomposition`: groups keyed by their first agent, singletons first
    (the naive plan), with every kept composition offered to the incumbent."""

    def __init__(self, work: Decomposition, proposer: Proposer | None = None, replanner: Replanner | None = None):
        self.work = work
        self.incumbent = work.incumbent
        self.proposer = proposer or Proposer(work)
        self.replanner = replanner or Replanner(work)
        N = work.inst.num_agents
        self.groups = {k: work.singleton(k) for k in range(N)}
        self.tried: set[tuple] = set()
        self.counts = {"lns_tries": 0, "lns_kept": 0, "lns_skipped": 0, "pairs_tried": 0, "pairs_saving": 0}
        self.phase_s: dict = {}

    def current(self) -> list[Group]:
        """The groups by first agent (the default order of the composition)."""
        return sorted(self.groups.values(), key=lambda g: g.agents[0])

    def offer(self, order: list[Group] | None = None) -> bool:
        return self.work.offer(order or self.current())

    def keep(self, union: Group, replaced) -> None:
        for k in replaced:
            del self.groups[k]
        self.groups[union.agents[0]] = union
        self.work.regroup(union)

    def propose(self, agents, mode: str = "astar", limit: int = MAX_GROUP_SIZE) -> bool:
        """Re-plan the union of the groups holding ``agents`` (at most ``limit`` agents, not tried before at
        the same cost and mode); keep it when cheaper. Returns whether it was kept."""
        keys = sorted({int(self.work.owner[a]) for a in agents})
        union = tuple(sorted(a for k in keys for a in self.groups[k].agents))
        apart = sum(self.groups[k].cost for k in keys)
        memo = (union, round(apart, 9), mode)
        if len(keys) < 2 or len(union) > limit or memo in self.tried:
            self.counts["lns_skipped"] += 1
            return False
        self.tried.add(memo)
        self.incumbent.spend()
        found = self.replanner.replan(union, apart, mode)
        if found is None:
            return False
        self.keep(found, keys)
        return True

    def done(self) -> bool:
        return self.incumbent.expired() or self.incumbent.solved()

    def run(self) -> dict:
        """Improve until the limit (or until nothing is left to try); the stats of the run.

        Every table is built under the incumbent's clock: on a team of thousands the naive plan may be
        all the time allows, and a :class:`BudgetExceeded` there leaves the plans found so far."""
        import networkx as nx  # imported on use: only the sub-team searches need it

        work, N = self.work, self.work.inst.num_agents
        stats: dict = {}
        matching = nx.Graph()
        try:
            if work.sequential(self.current()):
                self.offer()  # idle agents may support those that walk
            work.score_pairs()
            self.pairs(matching)
            self.phase_s["pairs"] = round(self.incumbent.elapsed(), 3)
            for agents in self.proposer.seed_proposals():
                if self.done():
                    break
                self.propose(agents)
            self.merges()
            self.phase_s["merges"] = round(self.incumbent.elapsed(), 3)
            self.improve(N)
        except BudgetExceeded as exc:  # a table of a big team outlasted the limit: the plans so far stand
            stats["stopped"] = str(exc)
        self.counts["pairs_saving"] = matching.number_of_edges()
        return {**stats, "groups": [list(g.agents) for g in self.current()], "group_solves": work.solves,
                "exact_group_solves": work.exact_solves, "group_budget_outs": work.budget_outs,
                "group_budget_s": work.budget if math.isfinite(work.budget) else None,
                "group_expansions": work.max_expansions if math.isfinite(work.max_expansions) else None,
                "phase_end_s": self.phase_s, **self.counts}

    def pairs(self, matching) -> None:
        """Each agent's best-scored partners, each pair re-planned alone; a maximum-weight matching on the
        measured savings picks disjoint pairs."""
        work = self.work
        candidates: set[tuple[int, int]] = set()
        for i in range(work.inst.num_agents):
            if not i % AGENT_CHUNK:
                work.clock.check()
            candidates |= {(min(i, int(j)), max(i, int(j))) for j in work.best_partners(i)}
        ranked = sorted(candidates, key=lambda p: (-self.proposer.pair_score(p), p))
        self.counts["pairs_tried"] = len(ranked)
        pair_plans = {}
        for i, j in ranked:
            if self.done():
                break
            apart = self.groups[i].cost + self.groups[j].cost
            self.incumbent.spend()
            found = self.replanner.replan((i, j), apart)
            if found is not None:
                matching.add_edge(i, j, weight=apart - found.cost)
                pair_plans[(i, j)] = found
        for i, j in disjoint_pairs(matching, work.clock):
            self.keep(pair_plans[(i, j)], (i, j))
        self.offer()

    def merges(self) -> None:
        """Merge the best-scored pairs of groups, up to :data:`EXACT_GROUP_SIZE` agents, while merges pay."""
        merged = True
        while merged and not self.done():
            merged = False
            for _, a, b in self.proposer.merge_options(self.groups, 2 * self.work.inst.num_agents):
                if self.done():
                    break
                if a not in self.groups or b not in self.groups:
                    continue
                if len(self.groups[a].agents) + len(self.groups[b].agents) > EXACT_GROUP_SIZE:
                    continue  # one of them grew in an earlier merge of this round
                merged |= self.propose(self.groups[a].agents + self.groups[b].agents)
            self.offer()

    def improve(self, N: int) -> None:
        """Until the limit: a random group (drawn by its cost) and one or two groups drawn by their score
        with it, re-planned jointly; one step in :data:`ORDER_TRIES` tries another order of the groups
        instead. Stops after ``50 N`` steps in a row keep nothing."""
        rng, idle = self.work.rng, 0
        while not self.done() and len(self.groups) > 1:
            keys = sorted(self.groups)
            slack = np.array([self.groups[k].cost for k in keys]) + 1e-9
            first = keys[int(rng.choice(len(keys), p=slack / slack.sum()))]
            others = [k for k in keys if k != first]
            score = self.proposer.scores_with(self.groups[first].agents, others) + 1e-3
            picks = rng.choice(len(others), size=min(len(others), int(rng.integers(1, 3))), replace=False,
                               p=score / score.sum())
            chosen = [first, *(others[int(p)] for p in picks)]
            agents = tuple(sorted(a for k in chosen for a in self.groups[k].agents))
            kept = False
            if len(agents) <= MAX_GROUP_SIZE:
                self.counts["lns_tries"] += 1
                if rng.random() < ORDER_TRIES:  # another order of the same groups: who waits (and supports) differs
                    self.incumbent.spend()
                    order = self.current()
                    rng.shuffle(order)
                    kept = self.work.sequential(order) and self.offer(order)  # side by side, order changes nothing
                elif self.propose(agents, self.replanner.mode(rng)):
                    kept = True
                    self.offer()
            self.counts["lns_kept"] += kept
            idle = 0 if kept else idle + 1
            if idle > 50 * N:
                break  # nothing left to find in these neighbourhoods


__all__ = ["Group", "Decomposition", "Proposer", "Replanner", "SubteamLNS", "disjoint_pairs", "EXACT_GROUP_SIZE",
           "MAX_GROUP_SIZE", "ORDER_TRIES", "AGENT_CHUNK"]
