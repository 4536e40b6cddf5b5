"""Decentralised execution (SPEC section 9): each agent acts on its view, its goal's compass and its messages.

At every joint step each agent builds its :class:`~gnncoord.solvers.views.LocalProblem` (its view, with the teammates
standing in it heading to the waypoints they told it) and a *local rule* decides a joint action for the team
of its view. Messages travel between agents within ``message_hops`` of each other, ``rounds`` rounds per
joint step: the first carries every agent's waypoint (it builds the local problems); each later round
carries every agent's decision of the round before, for itself (its *intention*) and for the teammates it
sees (its *advice*). A receiver hears the intentions of its informed lower-rank teammates, and the advice
of the lowest-ranked informed teammate that has one for it (:class:`Heard`), and decides again. Only the
last round's own actions are executed. A rule sees nothing but its local problem and what it heard, so
every action is a function of the agent's view, goal and messages.

With ``radius = message_hops = 0`` every local problem is the whole instance, so a rule that decides the
whole team the way a centralised method does gives the centralised answer in one round (``dec-gnn`` the
greedy decode, ``dec-astar`` an optimal plan). Later rounds matter where views differ: an agent then learns
what teammates who see more (or other) than it does intend.

A decentralised team has no joint memory: a deterministic rule that leads the team back to a joint state it
visited loops until the horizon, and the plan fails (reported, never hidden). Plans are scored by replay
through the dynamics like every other method's.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..dynamics import default_max_steps, joint_step
from ..instance import Instance
from .astar import solve_astar
from .base import SolveResult, SolverInputError, finish, walk_plan
from .clock import BudgetExceeded
from .views import UNLIMITED, Compass, LocalProblem, hop_distances, local_problem

#: Default view radius, message range and message rounds of the ``dec-*`` methods.
DEFAULT_RADIUS, DEFAULT_MESSAGE_HOPS, DEFAULT_ROUNDS = 2, 2, 2



@dataclass(frozen=True)
class Heard:
    """What one agent heard in the last message round, in its local encoding."""

    intentions: dict[int, int]
    """``{local agent: action}``: the own intended actions of its informed lower-rank teammates."""
    advice: int | None = None
    """The action the lowest-ranked informed teammate that decided one for this agent advises; None if none."""


NOTHING_HEARD = Heard({})

#: A local rule: the problems and what each agent heard; returns, per problem, the local joint action it
#: decides for its view's team (``(len(problem.team),)``; its own agent's entry is the one it takes).
LocalRule = Callable[[list[LocalProblem], list[Heard]], list[np.ndarray]]


@dataclass(frozen=True)
class Comms:
    """How far agents see and talk (SPEC section 9)."""

    radius: int = DEFAULT_RADIUS
    """View radius ``r`` in hops (0: the whole graph)."""
    message_hops: int = DEFAULT_MESSAGE_HOPS
    """Agents within this many hops of each other exchange messages (0: everyone)."""
    rounds: int = DEFAULT_ROUNDS
    """Message rounds per joint step (>= 1): waypoints, then the intentions of each decision but the last."""

    def __post_init__(self):
        for name in ("radius", "message_hops"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 0:
                raise SolverInputError(f"--{name.replace('_', '-')}: must be an integer >= 0 (0: no limit), got {value!r}")
        if not isinstance(self.rounds, (int, np.integer)) or isinstance(self.rounds, bool) or self.rounds < 1:
            raise SolverInputError(f"--message-rounds: must be an integer >= 1, got {self.rounds!r}")

    @property
    def depth(self) -> int:
        """Hop depth every agent's breadth-first search needs (0: unlimited)."""
        if UNLIMITED in (self.radius, self.message_hops):
            return UNLIMITED
        return max(self.radius, self.message_hops)


def local_problems(inst: Instance, positions: np.ndarray, comms: Comms, idle: np.ndarray, agents: list[int],
                   compass: Compass | None = None) -> list[LocalProblem]:
    """The :class:`~gnncoord.solvers.views.LocalProblem` of each of ``agents`` with the team at ``positions``;
    ``idle``: every agent's joint steps since it last moved."""
    positions = np.asarray(positions, dtype=np.int64)
    hops = hop_distances(inst, positions[agents], comms.depth)
    return [local_problem(inst, positions, a, comms.radius, row, comms.message_hops, compass, int(idle[a]))
            for a, row in zip(agents, hops)]


@dataclass
class DecentralisedRun:
    """A decentralised execution's plan and what it took."""

    plan: list[list[int]]
    reached: bool
    decisions: int  # local-rule decisions made (agents x rounds x joint steps)
    largest_view: int  # most nodes in one view
    largest_team: int  # most teammates in one view (the agent included)
    out_of_time: bool
    positions: np.ndarray  # (N,) where the team stands at the end


def run_decentralised(inst: Instance, rule: LocalRule, comms: Comms, *, max_steps: int | None = None,
                      deadline: float | None = None, max_decisions: int | None = None) -> DecentralisedRun:
    """Execute ``rule`` decentrally on ``inst`` until the team is home, the horizon (``max_steps``, default
    :func:`~gnncoord.dynamics.default_max_steps`), ``deadline`` (a ``time.perf_counter()`` value) or
    ``max_decisions`` ends it (a joint step is taken whole or not at all: a rule that raises
    :class:`~gnncoord.solvers.clock.BudgetExceeded`, its own deadline passed, drops the step)."""
    n, N = inst.num_nodes, inst.num_agents
    compass = Compass.of(inst)
    goals = np.asarray(inst.goals, dtype=np.int64)
    positions = np.asarray(inst.starts, dtype=np.int64)
    horizon = max_steps or default_max_steps(inst)
    plan: list[list[int]] = []
    decisions = largest_view = largest_team = 0
    out_of_time = False
    idle = np.zeros(N, dtype=np.int64)
    degree = np.diff(inst.csr[0])
    while not np.array_equal(positions, goals) and len(plan) < horizon:
        if (deadline is not None and time.perf_counter() > deadline) or \
                (max_decisions is not None and decisions + N * comms.rounds > max_decisions):
            out_of_time = True
            break
        # an agent on an isolated node (its goal, necessarily) sees no graph and can only stay; nobody sees it
        acting = [a for a in range(N) if degree[positions[a]] > 0]
        problems = local_problems(inst, positions, comms, idle, acting, compass)
        largest_view = max(largest_view, 1, *(len(p.nodes) for p in problems))
        largest_team = max(largest_team, 1, *(len(p.team) for p in problems))
        decided = [{a: int(positions[a])} for a in range(N)]
        try:
            for round_ in range(comms.rounds):
                messages = [NOTHING_HEARD if round_ == 0 else heard(p, decided, n) for p in problems]
                for a, p, joint in zip(acting, problems, rule(problems, messages) if problems else []):
                    decided[a] = dict(zip(p.team.tolist(), (p.to_global(x, n) for x in joint)))
                decisions += N
        except BudgetExceeded:  # the deadline passed within the step: the step is dropped
            out_of_time = True
            break
        intended = np.array([decided[a][a] for a in range(N)], dtype=np.int64)
        plan.append(intended.tolist())
        following = joint_step(inst, positions, intended).next_positions
        idle = np.where(following == positions, idle + 1, 0)
        positions = following
    return DecentralisedRun(plan, bool(np.array_equal(positions, goals)), decisions, largest_view, largest_team,
                            out_of_time, positions)


def heard(problem: LocalProblem, decided: list[dict[int, int]], num_nodes: int) -> Heard:
    """What ``problem``'s agent hears of the last round's decisions (``decided[a]``: agent ``a``'s action for
    every teammate in its view, EG encoding). An intention that leaves the view cannot be represented and is
    left open; advice always can (it is an action of the agent itself)."""
    me, intentions, advice = problem.agent, {}, None
    for local_agent, (mate, told) in enumerate(zip(problem.team.tolist(), problem.informed)):
        if not told or mate >= me:
            continue
        action = problem.to_local(decided[mate][mate], num_nodes)
        if action is not None:
            intentions[local_agent] = action
        if advice is None and me in decided[mate]:
            advice = problem.to_local(decided[mate][me], num_nodes)
    return Heard(intentions, advice)


def compass_joint(problem: LocalProblem) -> np.ndarray:
    """Every local agent's next step towards its local goal on a nominal shortest route (staying there)."""
    local = Compass.of(problem.instance)
    step = local.next_hop[local.goal_row, problem.positions]
    return np.where(step >= 0, step, problem.positions).astype(np.int64)


def compass_completion(inst: Instance, positions: np.ndarray) -> list[list[int]]:
    """Joint actions that walk every agent from ``positions`` to its goal along its compass, nobody supporting
    (the naive plan's rule, itself decentralised: it reads nothing but each agent's goal)."""
    compass = Compass.of(inst)
    paths = []
    for a, node in enumerate(np.asarray(positions, dtype=np.int64).tolist()):
        row, path = compass.next_hop[compass.goal_row[a]], [node]
        while row[path[-1]] >= 0:
            path.append(int(row[path[-1]]))
        paths.append(path)
    return walk_plan(paths) if any(len(p) > 1 for p in paths) else []


#: Node expansions one ``dec-astar`` decision may spend on its local problem before it falls back to the
#: compass step (an exact local plan for a crowded view can take millions).
LOCAL_EXPANSIONS = 5_000
#: Joint steps a ``dec-astar`` agent not yet home stands still (waiting for a helper its plan counts on) before it
#: takes its compass step whatever its plan says: two views that each expect the other to move first would
#: otherwise wait until the horizon. 8 kept the rival at its best on a trial of data/ and two benchmark cells
#: (2 and 4 cost more coordination than they save; without patience plans wait until the horizon).
PATIENCE = 8
#: ``--work-limit`` unit of the ``dec-*`` methods.
WORK_UNIT = "local decisions"


def exact_rule(expansions: int = LOCAL_EXPANSIONS, deadline: float | None = None) -> LocalRule:
    """``dec-astar``'s rule: each agent solves its local problem optimally with A* (at most ``expansions``
    node expansions; every agent's compass step where it runs out) and decides the plan's first joint action;
    an agent that heard advice takes it instead, so the teammates one agent sees follow one plan, and an agent
    out of :data:`PATIENCE` takes its compass step. A local problem is solved once, whatever the rounds and
    whoever else has the same view. Past ``deadline`` (a ``time.perf_counter()`` value) it raises
    :class:`~gnncoord.solvers.clock.BudgetExceeded`."""
    cache: dict[Instance, np.ndarray] = {}  # views alike (all of them with unlimited radius) are solved once

    def rule(problems: list[LocalProblem], heard_: list[Heard]) -> list[np.ndarray]:
        out = []
        for p, h in zip(problems, heard_):
            joint = cache.get(p.instance)
            if joint is None:
                left = None if deadline is None else deadline - time.perf_counter()
                if left is not None and left <= 0:
                    raise BudgetExceeded("dec-astar: time budget exceeded within a step")
                try:
                    plan = solve_astar(p.instance, work_limit=expansions, time_limit=left).plan
                    joint = np.asarray(plan[0], dtype=np.int64) if plan else p.positions.copy()
                except BudgetExceeded:
                    if deadline is not None and time.perf_counter() >= deadline:
                        raise
                    joint = compass_joint(p)
                if len(cache) > 4 * len(problems):
                    cache.clear()
                cache[p.instance] = joint
            joint = joint.copy()
            if h.advice is not None:
                joint[p.me] = h.advice
            if p.idle >= PATIENCE and p.positions[p.me] != p.instance.goals[p.me]:
                joint[p.me] = compass_joint(p)[p.me]
            out.append(joint)
        return out
    return rule


def solve_decentralised(inst: Instance, make_rule: Callable[[float | None], LocalRule], method: str, *,
                        view_radius: int | None = None,
                        message_hops: int | None = None, message_rounds: int | None = None,
                        time_limit: float | None = None, work_limit: float | None = None,
                        max_steps: int | None = None, started: float | None = None,
                        stats: dict | None = None) -> SolveResult:
    """Run the rule ``make_rule(deadline)`` gives decentrally (:func:`run_decentralised`; ``deadline``: a
    ``time.perf_counter()`` value, or None without a time limit); where the horizon or a limit stops the team
    short of its goals, every agent walks on along its compass (the plan stays valid; ``stats`` says so)."""
    started = time.perf_counter() if started is None else started
    comms = Comms(DEFAULT_RADIUS if view_radius is None else view_radius,
                  DEFAULT_MESSAGE_HOPS if message_hops is None else message_hops,
                  DEFAULT_ROUNDS if message_rounds is None else message_rounds)
    deadline = None if time_limit is None else started + time_limit
    run = run_decentralised(inst, make_rule(deadline), comms, max_steps=max_steps, deadline=deadline,
                            max_decisions=None if work_limit is None else int(work_limit))
    plan = run.plan
    if not run.reached:
        plan = plan + compass_completion(inst, run.positions)
    return finish(inst, method, plan, optimal=False, started=started, proves=False, stats={
        **(stats or {}), "view_radius": comms.radius, "message_hops": comms.message_hops,
        "message_rounds": comms.rounds, "reached_by_rule": run.reached, "rule_steps": len(run.plan),
        "stopped_by_limit": run.out_of_time, "work": run.decisions, "work_unit": WORK_UNIT,
        "largest_view_nodes": run.largest_view, "largest_view_team": run.largest_team})


def solve_dec_astar(inst: Instance, *, view_radius: int | None = None, message_hops: int | None = None,
                    message_rounds: int | None = None, time_limit: float | None = None,
                    work_limit: float | None = None, **_ignored) -> SolveResult:
    """``solve --method dec-astar``: every agent plans its view exactly (:func:`exact_rule`) at every joint step."""
    return solve_decentralised(inst, lambda deadline: exact_rule(deadline=deadline), "dec-astar",
                               view_radius=view_radius, message_hops=message_hops,
                               message_rounds=message_rounds, time_limit=time_limit, work_limit=work_limit,
                               stats={"local_expansions": LOCAL_EXPANSIONS})
