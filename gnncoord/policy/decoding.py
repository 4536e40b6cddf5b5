"""Run a GNN policy on instances until every team is home (or out of steps), and score the plans."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..dynamics import default_max_steps, joint_step, replay
from ..instance import Instance
from ..solvers.clock import BudgetExceeded
from ..solvers.naive import agent_paths
from ..solvers.support_pass import improve_support
from ..solvers.tables import DETOUR_TOLERANCE, detour_costs, goal_trees
from ..solvers.walk_pass import cut_unpaid_walks
from .decision_points import decision_points
from .features import static_graph
from .numpy_policy import NumpyPolicy


@dataclass
class PolicyOutcome:
    """One instance's result: the plan, its replayed cost, and how long inference took."""

    plan: list[list[int]]
    cost: float | None  # None when the team did not reach its goals
    reached: bool
    time_s: float


#: Who the policy decides for at each joint step: ``all`` (every agent) or ``points`` (only agents at a
#: decision point, :mod:`gnncoord.policy.decision_points`; the others take their shortest-path default).
DECISIONS = ("all", "points")


def run_policy(policy, instances: list[Instance], *, greedy: bool = True, max_steps: int | None = None,
               generator=None, chunk: int = 256, break_cycles: bool = True, deadline: float | None = None,
               decisions: str = "all", risky_guard: bool = False, cut_walks: bool = False,
               support_pass: bool = False) -> list[PolicyOutcome]:
    """Decode every instance in parallel batches of one size; time is the batch's wall time split evenly.

    ``policy`` is a :class:`~.network.GNNPolicy` (torch: greedy or sampled, on the device of its parameters)
    or a :class:`~.numpy_policy.NumpyPolicy` (numpy: greedy only, without importing torch until a cycle
    needs escaping).

    ``break_cycles``: a team never re-enters a joint state it has visited. Under greedy decoding a
    revisit means the plan loops until it times out (the policy is deterministic and the state
    Markov), and no optimal plan needs one (cutting a cycle out never raises the cost). At such a
    step the most probable of :data:`~.torch_decider.ESCAPE_SAMPLES` sampled joint actions that leads
    somewhere new is taken instead; if none does, the decoded action stands. The samples come from
    ``generator`` (a ``torch.Generator``, which also draws a sampled decode's choices) or, without one, from
    ``numpy.random.default_rng(0)`` by Gumbel-max in either engine, so decoding stays reproducible and the
    engines' greedy plans agree.

    At ``deadline`` (a ``time.perf_counter()`` value) decoding stops, also within a step (a team of
    thousands takes seconds a step; that step is dropped): teams not home by then did not reach their goals.

    ``decisions``: see :data:`DECISIONS`. With ``points``, a joint step in which nobody decides costs no
    policy call, and a step that would re-enter a visited state is replaced by everyone's default.

    A team of one agent is never decoded: it walks its shortest path (:func:`lone_plan`), its optimum.

    ``risky_guard``: every joint action passes :func:`guard_risky_detours` before the cycle check (off by
    default; ``evaluate.py --risky-guard``). A cycle's escape is taken as sampled, unguarded: guarding it could
    lead back into a visited state.

    ``cut_walks``: every decoded plan that brings its team home passes
    :func:`~gnncoord.solvers.walk_pass.cut_unpaid_walks` (off by default; ``evaluate.py --cut-walks``): an agent
    whose walk helps nobody after some step goes home from there by its shortest path, where that lowers the
    replayed cost. Its time is part of the instance's time.

    ``support_pass``: every decoded plan then passes :func:`~gnncoord.solvers.support_pass.improve_support` (off by
    default; ``evaluate.py --support-pass``): an agent that stays on a support node of a crossing of its step
    supports it where that pays. Agents decide in rank order, so one that stays cannot see that a later agent
    crosses next to it; a support moves nobody, so the decode's states, and the plan's moves, are those of the
    plain decode. ``solve --method gnn`` passes every plan it offers through both passes, in this order.
    """
    if decisions not in DECISIONS:
        raise ValueError(f"decisions must be one of {', '.join(DECISIONS)}, got {decisions!r}")
    if isinstance(policy, NumpyPolicy):
        if not greedy or generator is not None:
            raise ValueError("the numpy policy decodes greedily only: sample with the torch policy")
        decider = policy.decider()
    else:
        from .torch_decider import TorchDecider  # imported on use: the numpy engine decodes without torch
        decider = TorchDecider(policy, generator)
    with decider.session():
        return _run_policy(decider, instances, greedy, max_steps, chunk, break_cycles, deadline, decisions,
                           risky_guard, cut_walks, support_pass)


def _run_policy(decider, instances, greedy, max_steps, chunk, break_cycles, deadline, decisions, risky_guard,
                cut_walks, support_pass):
    # Batches hold one (nodes, agents) size each, so a batch's time split evenly is that size's time.
    by_size: dict[tuple[int, int], list[int]] = {}
    for i, inst in enumerate(instances):
        by_size.setdefault((inst.num_nodes, inst.num_agents), []).append(i)
    outcomes: list[PolicyOutcome | None] = [None] * len(instances)
    decode = _decode if decisions == "all" else _decode_points
    for (_, agents), members in by_size.items():
        for lo in range(0, len(members), chunk):
            part = members[lo: lo + chunk]
            started = time.perf_counter()
            if agents == 1:  # a team of one has nothing to coordinate: its shortest path is optimal
                plans = [lone_plan(instances[i], max_steps) for i in part]
            else:
                plans = decode(decider, [instances[i] for i in part], greedy, max_steps, break_cycles, deadline,
                               risky_guard)
                if cut_walks:
                    plans = [cut_unpaid_walks(instances[i], plan) for i, plan in zip(part, plans)]
                if support_pass:
                    plans = [improve_support(instances[i], plan) for i, plan in zip(part, plans)]
            per_instance = (time.perf_counter() - started) / len(part)
            for i, plan in zip(part, plans):
                rep = replay(instances[i], plan)
                outcomes[i] = PolicyOutcome(plan, rep.cost if rep.reached else None, rep.reached, per_instance)
    return outcomes


def lone_plan(inst: Instance, max_steps: int | None = None) -> list[list[int]]:
    """The naive plan (:func:`~gnncoord.solvers.naive.agent_paths`), cut at the step limit. A lone agent's
    optimum: with nobody to support it every risky edge costs its full price, so no plan is cheaper than its
    shortest path."""
    return agent_paths(inst).plan()[: max_steps or default_max_steps(inst)]


def guard_risky_detours(inst: Instance, positions: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """``actions`` with every unsupported risky crossing that leaves the mover's cost-shortest paths home
    (``c_e + d(u, g) > d(v, g)``: nobody supports it this step) replaced by the mover's next hop on its shortest
    path (a wait where it stands on its goal). Such a crossing pays the full price of a risky edge for a longer
    way home; every greedy plan of ``data/shifted/``'s irregular-cost family that loses to naive holds one
    (``experiments/naive_losses.py``). A replaced mover supports nobody, so the others' costs stand; what the rule
    can lose is a helper that reaches its support node fastest across an unsupported risky edge."""
    out = joint_step(inst, positions, actions)
    unsupported_detour = (detour_costs(inst, positions, actions, out.agent_costs) > DETOUR_TOLERANCE) & ~out.supported
    k = np.flatnonzero(unsupported_detour)
    edges = inst.edge_between(positions[k], actions[k])
    replace = k[inst.edge_reduced_cost[edges] < inst.edge_cost[edges]]
    if not len(replace):
        return actions
    guarded = np.array(actions, copy=True)
    trees = goal_trees(inst)
    hop = trees.pred[trees.row_of_agent[replace], positions[replace]]
    guarded[replace] = np.where(hop >= 0, hop, positions[replace])  # at its goal: it stays
    return guarded


def team_actions(actions: np.ndarray, instances: list[Instance], members: list[int]) -> dict[int, np.ndarray]:
    """A batch's agent-by-agent actions cut into the joint action of each team of ``members`` (in batch order)."""
    bounds = np.cumsum([0] + [instances[i].num_agents for i in members])
    return {i: actions[lo:hi] for i, lo, hi in zip(members, bounds[:-1], bounds[1:])}


class _Teams:
    """A decode's teams: positions, visited joint states, plans so far, horizons, and those still under way."""

    def __init__(self, instances: list[Instance], max_steps: int | None):
        self.instances = instances
        self.positions = [np.array(inst.starts, dtype=np.int64) for inst in instances]
        self.visited = [{p.tobytes()} for p in self.positions]
        self.plans: list[list[list[int]]] = [[] for _ in instances]
        self.horizon = [max_steps or default_max_steps(inst) for inst in instances]
        self.active = [i for i, inst in enumerate(instances) if not np.array_equal(self.positions[i], inst.goals)]

    def advance(self, chosen: dict, following: dict) -> None:
        """Every active team takes its joint action ``chosen[i]`` to ``following[i]``; teams home or out of
        steps stop."""
        still = []
        for i in self.active:
            self.plans[i].append(np.asarray(chosen[i]).tolist())
            self.positions[i] = following[i]
            self.visited[i].add(following[i].tobytes())
            if not np.array_equal(following[i], self.instances[i].goals) and len(self.plans[i]) < self.horizon[i]:
                still.append(i)
        self.active = still


def _decode(decider, instances, greedy, max_steps, break_cycles, deadline=None, risky_guard=False):
    teams = _Teams(instances, max_steps)
    positions, visited = teams.positions, teams.visited
    while teams.active and (deadline is None or time.perf_counter() < deadline):
        active = teams.active
        try:
            actions = decider.decide([instances[i] for i in active], [positions[i] for i in active], greedy=greedy,
                                     deadline=deadline)
        except BudgetExceeded:
            break
        chosen = team_actions(actions, instances, active)
        if risky_guard:
            chosen = {i: guard_risky_detours(instances[i], positions[i], chosen[i]) for i in active}
        following = {i: joint_step(instances[i], positions[i], chosen[i]).next_positions for i in active}
        if break_cycles:
            looping = [i for i in active if following[i].tobytes() in visited[i]]
            if looping:
                try:
                    escapes = decider.escapes([instances[i] for i in looping], [positions[i] for i in looping],
                                              [visited[i] for i in looping], deadline)
                except BudgetExceeded:
                    break
                for j, act in escapes.items():
                    i = looping[j]
                    chosen[i] = act
                    following[i] = joint_step(instances[i], positions[i], act).next_positions
        teams.advance(chosen, following)
    return teams.plans


def _decode_points(decider, instances, greedy, max_steps, break_cycles, deadline=None, risky_guard=False):
    """:func:`_decode` where only agents at decision points ask the policy (``decisions="points"``)."""
    teams = _Teams(instances, max_steps)
    positions = teams.positions
    idle = [np.zeros(inst.num_agents, dtype=np.int64) for inst in instances]  # steps since each agent moved
    while teams.active and (deadline is None or time.perf_counter() < deadline):
        active = teams.active
        try:
            points = {i: decision_points(static_graph(instances[i], deadline), positions[i], idle[i])
                      for i in active}
            chosen = {i: points[i].default for i in active}
            asking = [i for i in active if points[i].deciding.any()]
            if asking:
                actions = decider.decide([instances[i] for i in asking], [positions[i] for i in asking],
                                         greedy=greedy, deadline=deadline,
                                         defaults=np.concatenate([points[i].default for i in asking]),
                                         deciding=np.concatenate([points[i].deciding for i in asking]))
                chosen.update(team_actions(actions, instances, asking))
                if risky_guard:
                    chosen.update({i: guard_risky_detours(instances[i], positions[i], chosen[i]) for i in asking})
        except BudgetExceeded:
            break
        following = {}
        for i in active:
            following[i] = joint_step(instances[i], positions[i], chosen[i]).next_positions
            if break_cycles and following[i].tobytes() in teams.visited[i]:
                chosen[i] = points[i].default  # everyone's default moves each unfinished agent closer to its goal
                following[i] = joint_step(instances[i], positions[i], chosen[i]).next_positions
            idle[i] = np.where(following[i] == positions[i], idle[i] + 1, 0)
        teams.advance(chosen, following)
    return teams.plans


def optimality(optimal_cost: float, achieved: float | None) -> float:
    """SPEC section 3: ``optimal / achieved`` in [0, 1]; 1 when both are 0; 0 on failure."""
    if achieved is None or not math.isfinite(achieved):
        return 0.0
    if achieved <= 1e-12:
        return 1.0 if optimal_cost <= 1e-12 else 0.0
    return float(min(1.0, optimal_cost / achieved))


def best_of(policy, instances: list[Instance], samples: int, seed: int = 0,
            max_steps: int | None = None) -> list[PolicyOutcome]:
    """Greedy plus ``samples - 1`` sampled decodes per instance (a torch policy); keeps the cheapest that reached."""
    import torch  # imported on use: sampling needs the torch policy, greedy decoding does not
    generator = torch.Generator().manual_seed(seed)
    best = run_policy(policy, instances, greedy=True, max_steps=max_steps)
    for _ in range(samples - 1):
        trial = run_policy(policy, instances, greedy=False, max_steps=max_steps, generator=generator)
        for i, (b, t) in enumerate(zip(best, trial)):
            spent = b.time_s + t.time_s
            if t.reached and (not b.reached or t.cost < b.cost):
                best[i] = PolicyOutcome(t.plan, t.cost, True, spent)
            else:
                best[i] = PolicyOutcome(b.plan, b.cost, b.reached, spent)
    return best
