"""The seed's centralized tabular Q-learning over joint states and joint actions, for one EG.

One global Q-table, sparse: a joint state gets a row only once it is visited, holding one value per
*valid* joint action (every agent's part valid), so masking is structural. On a state's first visit
all its joint actions are expanded at once through :func:`gnncoord.dynamics.joint_step`, and their
next states and shaped rewards (:class:`gnncoord.reward.RewardConfig`) are cached with the row.

Stopping rule (the seed's "cumulative reward changes by less than 0.2 over 500 steps", made
precise): every ``eval_every`` training episodes the greedy policy is rolled out from the start and
its undiscounted return recorded; training stops once the greedy returns of the last
``window_episodes`` (500) training episodes all lie within ``tolerance`` (0.2) of each other and the
rollout reaches the goals, or when the episode or time budget runs out (the clock is checked at
every step of an episode). The answer is the greedy rollout; one that does not reach the goals is
no plan: :class:`~gnncoord.solvers.base.BudgetExceeded` (the CLI's exit 3). So is a Q-table that
would outgrow its budget, refused before a state's row is allocated (one joint state of 16 agents
can have trillions of joint actions).

Initial values (our choice; the seed does not give its own): an untried ``Q(s, a)`` starts at
``r(s, a) + gamma * U(s')``, where ``U`` (:class:`ReturnBound`) is an upper bound on the optimal return
built from each agent's hop and best-case-cost distances to its goal, the same kind of per-agent
information as the A* heuristic. Being an upper bound it is optimistic: every value stays at or above
its optimum (each update mixes it with a target built from values that are), so untried alternatives
that could be better still get tried, and the fixed point is that of plain Q-learning. What changes
is the order of exploration: actions that head for the goals are tried first. (Initialising Q by a
potential is equivalent to potential-based shaping with it, Wiewiora 2003.) ``initial_values="flat"``
is the uninformed optimism this learner used before: on Table I, within 30 s a cell, it misses 9 of the 34 cells the seed's
Q-learning solved, where the bound misses none (``docs/results/ablation_qlearning_flat/table1.md``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from ..dynamics import decode_states, encode_states, joint_step
from ..instance import Instance
from ..reward import RewardConfig
from ..solvers.anytime import WRAP_UP_SHARE
from ..solvers.base import SolveResult, finish
from ..solvers.clock import NO_DEADLINE, BudgetExceeded, Deadline
from ..solvers.jsg import expand, option_table
from ..solvers.tables import nominal_shortest_paths


@dataclass(frozen=True)
class QLearningConfig:
    """Hyperparameters of :func:`train_qlearning`."""

    learning_rate: float = 0.5
    """Step size of the Bellman update (transitions are deterministic, so large steps are safe)."""
    epsilon_start: float = 1.0
    """Initial exploration rate of epsilon-greedy over valid joint actions."""
    epsilon_end: float = 0.05
    """Final exploration rate."""
    epsilon_decay_episodes: int = 2000
    """Episodes over which epsilon decays linearly."""
    max_episodes: int = 200_000
    """Hard cap on training episodes."""
    max_steps: int | None = None
    """Episode length cap; default ``4 * n``."""
    eval_every: int = 10
    """Greedy rollout every this many episodes (for the stopping rule)."""
    window_episodes: int = 500
    """Stopping window in training episodes."""
    tolerance: float = 0.2
    """Stop when the greedy return varies less than this over the window."""
    min_episodes: int = 500
    """Never stop before this many episodes."""
    table_budget: int = 50_000_000
    """Most Q-values stored; beyond it the cell is reported intractable (the seed's "--"). ``solve`` with a
    ``memory_budget`` lowers it to what fits (:func:`bytes_per_entry`)."""
    initial_values: str = "bound"
    """How untried Q-values start. ``"bound"`` (default): ``r(s, a) + gamma * U(s')``, with ``U`` the
    admissible upper bound on the optimal return of :class:`ReturnBound`; it is optimistic, so the
    greedy policy still tries every joint action that could be better, but it tries the ones that head
    for the goals first. ``"flat"``: every value starts at the goal bonus, optimistic and uninformed;
    the greedy policy then tries every joint action of every state near the start before it ever
    heads for the goals, too slow on the seed's 4-agent, 10-node graphs. ``"zero"``: plain zeros;
    "stay" (reward -0.01) soon looks better than any tried move and epsilon-greedy rarely reaches a
    goal 10 edges away."""

    def __post_init__(self):
        if self.initial_values not in INITIAL_VALUES:
            raise ValueError(f"initial_values: {self.initial_values!r} is not one of {', '.join(INITIAL_VALUES)}")


INITIAL_VALUES = ("bound", "flat", "zero")


#: Seconds to enumerate and step one joint action of a new row (~2 us on the dev box): a row that would
#: take longer than the time left is refused before it is built (one state of 8 agents on a dense
#: 20-node graph has 17 million joint actions, half a minute).
SECONDS_PER_ENTRY = 2e-6


def bytes_per_entry(num_agents: int) -> int:
    """Memory of one Q-value with its row's cached transition: value, joint action (8 B per agent),
    next state and reward, as stored by :meth:`QTable.row`."""
    return 24 + 8 * num_agents


class ReturnBound:
    """An upper bound ``U(s)`` on the optimal discounted shaped return from any joint position.

    Per agent, the best reward a traversal of edge ``e`` can earn is ``-w_e``: ``-w2 c_e`` on a safe
    edge, ``max(-w2 c~_e + w3 alpha, -w2 c_e - w3 beta)`` on a risky one (supporters earn
    ``-w2 c' <= 0`` and stays 0, so they are dropped). When every ``w_e >= 0`` and no step reward can
    be positive, a plan of ``T`` steps returns at most ``gamma^(T-1) (w1 * bonus - C)``, with ``C``
    the sum over agents of their ``w``-shortest distance to the goal (every step's cost is weighted by
    at least ``gamma^(T-1)``), and ``T`` is at least the largest hop distance ``d`` of an agent to its
    goal; never reaching the goals returns at most 0. So ``U = max(0, gamma^(d-1) (w1 bonus - C))``.
    Otherwise (a reward that could be earned again and again) ``U`` falls back to the goal bonus
    plus the largest per-step gain for ever: valid, and no better informed than ``"flat"``.
    """

    def __init__(self, inst: Instance, reward: RewardConfig):
        self.goals = np.asarray(inst.goals)
        self.gamma = reward.gamma
        self.bonus = reward.w_goal * reward.goal_bonus
        edge_reward = -reward.w_move * inst.edge_cost
        risky = inst.edge_risky
        supported = -reward.w_move * inst.edge_reduced_cost + reward.w_coord * reward.alpha
        unsupported = -reward.w_move * inst.edge_cost - reward.w_coord * reward.beta
        edge_reward = np.where(risky, np.maximum(supported, unsupported), edge_reward)
        step_gain = max(0.0, -reward.w_goal * reward.step_penalty, -reward.w_move * inst.support_cost)
        move_gain = max(0.0, float(edge_reward.max()))
        if step_gain > 0 or move_gain > 0:
            per_step = step_gain + inst.num_agents * move_gain
            self.flat = max(self.bonus, 0.0) + per_step / (1.0 - self.gamma)
            return
        self.flat = None
        # rows from the goals (the EG is undirected): agent k's hop distance / w-cost from node v to its goal
        goals = sorted(set(inst.goals))
        row = np.array([goals.index(g) for g in inst.goals])
        hops, _ = nominal_shortest_paths(inst, np.ones(inst.num_edges), sources=goals)
        costs, _ = nominal_shortest_paths(inst, -edge_reward, sources=goals)
        self.hops = hops[row]  # (N, n)
        self.costs = costs[row]

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        """``U`` of each row of ``positions`` (``(..., N)`` node indices); 0 at the goals."""
        positions = np.asarray(positions)
        if self.flat is not None:
            return np.where((positions == self.goals).all(axis=-1), 0.0, self.flat)
        agents = np.arange(positions.shape[-1])
        depth = self.hops[agents, positions].max(axis=-1)
        cost = self.costs[agents, positions].sum(axis=-1)
        bound = np.maximum(0.0, self.gamma ** np.maximum(depth - 1, 0) * (self.bonus - cost))
        return np.where(depth == 0, 0.0, bound)


class QTable:
    """Sparse Q-table: rows created on first visit with every valid joint action of the state.

    ``budget`` caps the entries; ``deadline`` refuses a row that would take longer to build than the
    time left (:data:`SECONDS_PER_ENTRY`).
    """

    def __init__(self, inst: Instance, reward: RewardConfig, budget: int, initial_values: str = "zero",
                 deadline: Deadline = NO_DEADLINE):
        self.inst, self.reward, self.budget, self.initial_values = inst, reward, budget, initial_values
        self.deadline = deadline
        self.bound = ReturnBound(inst, reward) if initial_values == "bound" else None
        self.table, self.counts = option_table(inst)
        self.goal = int(encode_states(np.array(inst.goals), inst.num_nodes))
        self.rows: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self.size = 0

    def row(self, state: int):
        """``(q, actions, next_states, rewards)`` of ``state``, expanding it on first visit.

        The row's size is known before it is built (the product of the agents' option counts), so a
        row that would take the table over its budget, or past the deadline, is refused before anything
        is allocated.
        """
        row = self.rows.get(state)
        if row is None:
            here = decode_states(np.array([state]), self.inst.num_nodes, self.inst.num_agents)[0]
            joint_actions = math.prod(int(c) for c in self.counts[here])
            if self.size + joint_actions > self.budget:
                raise BudgetExceeded(
                    f"qlearning: the Q-table would outgrow its memory budget of {self.budget:,} entries "
                    f"(~{self.budget * bytes_per_entry(self.inst.num_agents) / 2**20:,.0f} MiB): a state with "
                    f"{joint_actions:,} joint actions after {len(self.rows):,} states: intractable")
            if joint_actions * SECONDS_PER_ENTRY > self.deadline.remaining():
                raise BudgetExceeded(
                    f"qlearning: time budget of {self.deadline.seconds:g} s: a state with {joint_actions:,} joint "
                    f"actions takes ~{joint_actions * SECONDS_PER_ENTRY:.2g} s to expand, longer than the time left")
            _, positions, actions = expand(self.inst, np.array([state]), self.table, self.counts)
            self.size += len(actions)
            out = joint_step(self.inst, positions, actions)
            nxt = encode_states(out.next_positions, self.inst.num_nodes)
            rewards = self.reward.reward(out.team_cost, out.cc, out.rc, nxt == self.goal)
            rewards = np.asarray(rewards, dtype=np.float64)
            row = (self.initial_q(rewards, out.next_positions, nxt), actions, nxt, rewards)
            self.rows[state] = row
        return row

    def initial_q(self, rewards: np.ndarray, next_positions: np.ndarray, next_states: np.ndarray) -> np.ndarray:
        if self.initial_values == "zero":
            return np.zeros(len(rewards))
        if self.initial_values == "flat":
            return np.full(len(rewards), self.reward.goal_bonus)
        to_go = np.where(next_states == self.goal, 0.0, self.reward.gamma * self.bound(next_positions))
        return rewards + to_go

    def greedy_rollout(self, start: int, max_steps: int,
                       deadline: Deadline = NO_DEADLINE) -> tuple[list[list[int]], float, bool]:
        state, plan, ret = start, [], 0.0
        for _ in range(max_steps):
            if state == self.goal:
                return plan, ret, True
            if deadline.expired():
                break
            q, actions, nxt, rewards = self.row(state)
            a = int(np.argmax(q))
            plan.append(actions[a].tolist())
            ret += float(rewards[a])
            state = int(nxt[a])
        return plan, ret, state == self.goal


def train_qlearning(inst: Instance, config: QLearningConfig = QLearningConfig(), reward: RewardConfig = RewardConfig(),
                    seed: int = 0, time_limit: float | None = None, started: float | None = None):
    """Train; returns ``(plan, reached, stats)`` of the final greedy rollout.

    ``time_limit`` counts from ``started`` (a ``time.perf_counter()`` value, default now). Training stops
    at the limit less the anytime methods' wrap-up share, the final rollout at the limit.
    """
    rng = np.random.default_rng(seed)
    started = time.perf_counter() if started is None else started
    deadline = Deadline(time_limit, "qlearning", end=None if time_limit is None else started + time_limit)
    training = Deadline(time_limit, "qlearning", end=deadline.end - (time_limit or 0.0) * WRAP_UP_SHARE)
    check_state_space(inst)
    q_table = QTable(inst, reward, config.table_budget, config.initial_values, deadline)
    start = int(encode_states(np.array(inst.starts), inst.num_nodes))
    max_steps = config.max_steps or 4 * inst.num_nodes
    gamma = reward.gamma
    history: list[tuple[int, float, bool]] = []  # (episode, greedy return, reached)
    stop_reason = "max_episodes"
    episode = 0
    out_of_time = False
    for episode in range(1, config.max_episodes + 1):
        frac = min(1.0, episode / config.epsilon_decay_episodes)
        epsilon = config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)
        state = start
        for _ in range(max_steps):
            if training.expired():  # an episode is up to 4 n steps, each may expand a row
                out_of_time = True
                break
            q, _, nxt, rewards = q_table.row(state)
            a = int(rng.integers(len(q))) if rng.random() < epsilon else int(np.argmax(q))
            s2 = int(nxt[a])
            target = rewards[a] if s2 == q_table.goal else rewards[a] + gamma * q_table.row(s2)[0].max()
            q[a] += config.learning_rate * (target - q[a])
            state = s2
            if state == q_table.goal:
                break
        if out_of_time:
            stop_reason = "time_limit"
            break
        if episode % config.eval_every == 0:
            _, ret, reached = q_table.greedy_rollout(start, max_steps, training)
            history.append((episode, ret, reached))
            window = [h for h in history if h[0] > episode - config.window_episodes]
            if (episode >= max(config.min_episodes, config.window_episodes) and all(h[2] for h in window)
                    and max(h[1] for h in window) - min(h[1] for h in window) < config.tolerance):
                stop_reason = "converged"
                break
        if training.expired():
            stop_reason, out_of_time = "time_limit", True
            break
    plan, ret, reached = q_table.greedy_rollout(start, max_steps, deadline)
    out_of_time = out_of_time or (not reached and deadline.expired())
    stats = {"episodes": episode, "states_visited": len(q_table.rows), "q_entries": q_table.size,
             "stop": stop_reason, "greedy_return": ret, "out_of_time": out_of_time}
    return plan, reached, stats


def check_state_space(inst: Instance) -> None:
    """:class:`BudgetExceeded` when joint states cannot be indexed in 64 bits (``n^N >= 2^63``, e.g.
    100 nodes and 16 agents): a table over that space is far beyond any memory budget."""
    if inst.num_nodes ** inst.num_agents >= 2**63:
        raise BudgetExceeded(f"qlearning: {inst.num_nodes}^{inst.num_agents} joint states, more than 2^63: "
                             f"a Q-table over them is far beyond any memory budget: intractable")


def solver_reward(inst: Instance) -> RewardConfig:
    """SPEC's reward with the goal bonus scaled to the instance and gamma 0.99, for the solve method.

    With SPEC's defaults (bonus 10, gamma 0.95) staying put forever (value -0.01 / 0.05 = -0.2) beats
    reaching the goal whenever the discounted cost to go exceeds about ``10 * 0.95**T``: on the seed's
    own 10-node path it does, and Q-learning correctly learns never to leave. A bonus of
    ``10 + 2 * naive cost`` and gamma 0.99 make reaching the goals always worth it while keeping the
    discount's bias towards short plans small.
    """
    starts = sorted(set(inst.starts))
    dist, _ = nominal_shortest_paths(inst, sources=starts)
    naive_cost = float(sum(dist[starts.index(s), g] for s, g in zip(inst.starts, inst.goals)))
    return RewardConfig(goal_bonus=10.0 + 2.0 * naive_cost, gamma=0.99)


def solve_qlearning(inst: Instance, *, time_limit: float | None = None, seed: int = 0,
                    overrides: dict | None = None, memory_budget: int | None = None, **_ignored) -> SolveResult:
    """``gnncoord solve --method qlearning``: training plus greedy inference, timed together.

    ``overrides``: :class:`QLearningConfig` fields to change (ablations, e.g. ``{"initial_values": "flat"}``).
    ``memory_budget`` (bytes) caps the Q-table's entries. :class:`BudgetExceeded` when the table outgrows
    its budget or the greedy rollout has not reached the goals when the episodes or the time run out.
    """
    started = time.perf_counter()
    config = QLearningConfig(**(overrides or {}))
    if memory_budget is not None:
        config = dataclasses.replace(config, table_budget=min(config.table_budget,
                                                              memory_budget // bytes_per_entry(inst.num_agents)))
    if inst.starts == inst.goals:
        return finish(inst, "qlearning", [], optimal=False, started=started, proves=False)
    plan, reached, stats = train_qlearning(inst, config, reward=solver_reward(inst), seed=seed, time_limit=time_limit,
                                           started=started)
    if not reached:
        budget = (f"time budget of {time_limit:g} s" if stats["out_of_time"]
                  else f"budget of {config.max_episodes:,} episodes")
        raise BudgetExceeded(f"qlearning: {budget} ran out before the greedy rollout reached the goals "
                             f"({stats['episodes']:,} episodes)")
    return finish(inst, "qlearning", plan, optimal=False, started=started, stats=stats, proves=False)


__all__ = ["QLearningConfig", "ReturnBound", "train_qlearning", "solve_qlearning"]
