"""The learned method's incumbent: the best plan so far, policy prefixes completed naively, budgets in its unit."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from ..dynamics import default_max_steps, replay
from ..instance import Instance
from ..solvers.anytime import Incumbent
from ..solvers.base import PROOF_TOLERANCE, SolveResult, finish, walk_plan
from ..solvers.naive import AgentPaths
from ..solvers.tables import CostTables
from ..solvers.walk_pass import cut_unpaid_walks
from .decoding import PolicyOutcome, run_policy

if TYPE_CHECKING:  # annotations only: the incumbent of a numpy decode needs no torch
    import torch

    from .network import GNNPolicy

#: The unit of the learned method's work limit (SPEC section 7): one per joint step of every team the policy
#: decodes (a batch of ``k`` sampled copies costs ``k`` a step), and one per LNS step of ``--search lns``.
WORK_UNIT = "policy decode steps and LNS steps"
#: Seconds per decoded agent of a decode's first step (the static graph encoded, one forward pass), a floor: on
#: the dev box 32 us at 1,000 agents on 2,000 nodes, 160 us at 10,000 agents on 500 nodes (a crowded team decides in
#: 200+ rounds). A decode is not started when the time left before its deadline cannot pay even this; a longer
#: step is cut short at its checks, and the decode stops :attr:`PolicyIncumbent.offer_seconds` early.
FIRST_STEP_SECONDS_PER_AGENT = 30e-6
#: A prefix's offer outside the clock, in offers of the naive plan: the offer itself and the naive completion
#: (a replay and the paths home). At 10,000 agents on 500 nodes the naive offer takes 0.2 s on the dev box.
PREFIX_OFFERS = 2.0


def cost_tolerance(x: float) -> float:
    """The slack within which two costs count as equal (the proofs' tolerance, relative above 1)."""
    return PROOF_TOLERANCE * max(1.0, abs(x) if math.isfinite(x) else 1.0)


# ---------------------------------------------------------------------- completion
def complete_naively(inst: Instance, plan, tables: CostTables | None = None) -> list[list[int]]:
    """``plan`` followed by every agent not on its goal walking its nominal shortest path home (all at
    once, nobody supporting): its replayed cost is the plan's plus the sum of those nominal distances."""
    tables = tables or CostTables(inst)
    plan = [[int(a) for a in step] for step in plan]
    final = replay(inst, plan).positions[-1]
    paths = [tables.path_home(k, v) for k, v in enumerate(final)]
    return plan + (walk_plan(paths) if any(len(p) > 1 for p in paths) else [])


def completed_cost(inst: Instance, plan, tables: CostTables) -> tuple[float, bool]:
    """The replayed cost of ``plan`` once completed naively, and whether it reached the goals by itself."""
    rep = replay(inst, plan)
    if rep.reached:
        return rep.cost, True
    return rep.cost + float(tables.naive_to_go(rep.positions[-1])), False


# ---------------------------------------------------------------------- the incumbent
class PolicyIncumbent(Incumbent):
    """:class:`~gnncoord.solvers.anytime.Incumbent` of the learned method, which reports the source of its plan
    (``stats["source"]``) and keeps the naive plan's paths for the LNS.

    The learned method never claims optimality (``proves=False``); its bound is the baseline bound.
    """

    def __init__(self, inst: Instance, time_limit: float, started: float, work_limit: float | None = None):
        super().__init__(inst, "gnn", time_limit, started, work_limit=work_limit, work_unit=WORK_UNIT)
        self.paths: AgentPaths | None = None  # the naive plan's, for the LNS
        #: Seconds that offering a decoded prefix takes outside the clock: :data:`PREFIX_OFFERS` times what
        #: offering the naive plan took (its replays and support pass; a prefix's naive completion replays it
        #: once more), so decodes stop that long before the deadline.
        self.offer_seconds = 0.0

    def decode(self, policy: GNNPolicy, instances: list[Instance], *, greedy: bool, deadline: float,
               generator: torch.Generator | None = None, share: float = 1.0,
               decisions: str = "all") -> list[PolicyOutcome] | None:
        """:func:`~.decoding.run_policy` within the clock (``deadline``) and the work limit: at most ``share``
        of the work limit and what is left of it, one unit per joint step of each decoded copy. None when
        the work left does not buy one step of every copy, or the time left before ``deadline`` one first step
        (:data:`FIRST_STEP_SECONDS_PER_AGENT`): nothing is decoded. The decode stops :attr:`offer_seconds` before
        the incumbent's deadline, so that offering what it decoded fits in the limit. ``decisions``:
        :data:`~.decoding.DECISIONS`."""
        agents = sum(inst.num_agents for inst in instances)
        deadline = min(deadline, self.deadline - self.offer_seconds)  # the decoded plans must still be offered
        if time.perf_counter() + FIRST_STEP_SECONDS_PER_AGENT * agents > deadline:
            return None
        if self.work_limit is None:
            return run_policy(policy, instances, greedy=greedy, generator=generator, deadline=deadline,
                              decisions=decisions)
        steps = int(min(self.work_left(), share * self.work_limit) // len(instances))
        steps = min(steps, max(default_max_steps(inst) for inst in instances))
        if steps < 1:
            return None
        outcomes = run_policy(policy, instances, greedy=greedy, generator=generator, deadline=deadline,
                              max_steps=steps, decisions=decisions)
        self.spend(sum(len(o.plan) for o in outcomes))
        return outcomes

    def offer_naive(self) -> AgentPaths:
        self.paths = super().offer_naive()
        self.offer_seconds = PREFIX_OFFERS * self.naive_offer_s
        return self.paths

    def offer_prefix(self, plan, tables: CostTables, source: str, cut_walks: bool = False) -> bool:
        """Offer a policy plan, completed naively when it stops short of the goals; skipped unless cheaper.
        ``cut_walks``: the completed plan passes :func:`~gnncoord.solvers.walk_pass.cut_unpaid_walks` first, on the
        clock (``+cut`` in the source when it cut something), and is offered whatever its cost before the cut.
        An empty plan is skipped once the naive plan is held: its completion is the naive plan, which has no walk
        to cut (a decode the clock stopped before its first step costs no time to offer)."""
        if not len(plan) and self.paths is not None:
            return False
        cost, reached = completed_cost(self.inst, plan, tables)
        if cost >= self.cost - cost_tolerance(self.cost) and not cut_walks:
            return False
        if not reached:
            plan, source = complete_naively(self.inst, plan, tables), f"{source}+naive-completion"
        if not cut_walks:
            return self.offer(plan, cost, source)
        cut = cut_unpaid_walks(self.inst, plan, self.clock, paths=self.paths, tables=tables)
        return self.offer(cut, None, f"{source}+cut" if cut != [list(map(int, step)) for step in plan] else source)

    def result_of_policy(self, stats: dict) -> SolveResult:
        limit = self.time_limit if math.isfinite(self.time_limit) else None  # None: greedy only, no limit
        stats = {**stats, "source": self.source, "trace": self.trace, "time_limit_s": limit}
        if self.work_limit is not None:
            stats.update(work_limit=self.work_limit, work_used=self.work_used, work_unit=self.work_unit)
        self.prove_baseline()
        return finish(self.inst, "gnn", self.plan, optimal=False, started=self.started, claimed_cost=self.cost,
                      proves=False, stats=stats, time_to_best=self.found_at, baseline=self.baseline,
                      replayed=self.replayed)
