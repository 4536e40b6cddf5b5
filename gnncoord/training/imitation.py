"""Imitation warm start from a teacher (astar, or an anytime search): behaviour cloning on its plans, then DAgger.

Behaviour cloning fits the policy's masked logits to astar's joint actions along optimal plans and the
value head to the return those plans earn under the training signal (the cost signal of
:mod:`gnncoord.training.cost_signal`, or SPEC's discounted reward). DAgger rounds then
roll the policy out on fresh training EGs, label every state it visits with astar's first action from
that joint state (the instance with ``starts`` replaced by the current positions), and refit on the
growing data set: the policy learns to recover from its own mistakes, which cloning alone never shows.

Past astar's reach the teacher is an anytime method, the strongest being ``alns`` (expert iteration
with the strongest classical search); under a teacher work limit it runs without a clock, so its labels,
and the run, repeat exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import nn

from ..dynamics import joint_step, replay
from ..instance import Instance
from ..policy.decoding import team_actions
from ..policy.features import build_batch
from ..policy.network import GNNPolicy, evaluate_actions
from ..reward import RewardConfig
from ..solvers import solve
from .cost_signal import CostSignal

Signal = RewardConfig | CostSignal


@dataclasses.dataclass
class Sample:
    instance: Instance
    positions: np.ndarray
    action: np.ndarray  # expert joint action
    value: float  # discounted return of the expert from this state


#: Teachers: exact where it is fast, then the anytime methods (their best plan in the time or work limit).
TEACHERS = ("astar", "focal", "subteam", "alns")
#: Teachers whose plans lose their free waits before they are imitated (:func:`eager_plan`); astar's labels,
#: those of the shipped recipe, are left as they were.
EAGER_TEACHERS = ("focal", "subteam", "alns")


def started_at(inst: Instance, positions: np.ndarray) -> Instance:
    """``inst`` with the team starting from ``positions`` (a labelled state as an instance of its own)."""
    return dataclasses.replace(inst, starts=tuple(int(p) for p in positions), meta={})


def expert_plan(inst: Instance, positions: np.ndarray, teacher: str = "astar",
                time_limit: float = 30.0, work_limit: float | None = None) -> list[list[int]]:
    """The teacher's plan from ``positions``; ``astar`` is exact (it fails past ``time_limit``). With
    ``work_limit`` the teacher runs on that work budget alone (SPEC section 7): no clock, repeatable."""

    start = started_at(inst, positions)
    if work_limit is not None:
        return solve(start, teacher, work_limit=work_limit, seed=0).plan
    return solve(start, teacher, time_limit=time_limit).plan


def plan_samples(inst: Instance, positions: np.ndarray, plan: list[list[int]], reward: Signal,
                 first_only: bool = False, eager: bool = False) -> list[Sample]:
    """Samples along ``plan`` from ``positions``, with returns-to-go under ``reward`` (free waits dropped
    first with ``eager``: :func:`eager_plan`)."""
    if not plan:  # already home: no decision to learn
        return []
    pos = np.asarray(positions)
    states, rewards, costs = [], [], []
    plan = canonical_plan(inst, pos, plan)
    if eager:
        plan = eager_plan(started_at(inst, pos), plan)
        if not plan:
            return []
    for actions in plan:
        out = joint_step(inst, pos, np.asarray(actions))
        at_goal = bool(np.array_equal(out.next_positions, inst.goals))
        if isinstance(reward, RewardConfig):
            rewards.append(float(reward.reward(out.team_cost, out.cc, out.rc, at_goal)))
        costs.append(float(out.team_cost))
        states.append(pos)
        pos = out.next_positions
    if isinstance(reward, CostSignal):
        returns = reward.plan_values(inst, states, costs)
    else:
        returns, acc = [], 0.0
        for r in reversed(rewards):
            acc = r + reward.gamma * acc
            returns.append(acc)
        returns.reverse()
    samples = [Sample(inst, s, np.asarray(a), g) for s, a, g in zip(states, plan, returns)]
    return samples[:1] if first_only else samples


def canonical_plan(inst: Instance, positions: np.ndarray, plan: list[list[int]]) -> list[list[int]]:
    """The same plan with every support that covers no mover replaced by stay (never costlier).

    astar splits steps as "one mover, everyone else supports" when support is free; those idle
    supports are arbitrary labels that would teach the policy to support for nothing.
    """
    n = inst.num_nodes
    pos = np.asarray(positions)
    out = []
    for actions in plan:
        actions = np.asarray(actions).copy()
        movers = np.array([j for j in range(len(actions)) if actions[j] not in (n, pos[j])], dtype=np.int64)
        crossed = inst.edge_between(pos[movers], actions[movers]) if len(movers) else np.zeros(0, dtype=np.int64)
        edge_of, node_of = inst.support_index
        helpful = set(node_of[np.isin(edge_of, crossed[inst.edge_risky[crossed]])].tolist())
        for k in np.flatnonzero(actions == n):
            if int(pos[k]) not in helpful:
                actions[k] = pos[k]
        out.append(actions.tolist())
        pos = joint_step(inst, pos, actions).next_positions
    return out


def eager_plan(inst: Instance, plan: list[list[int]]) -> list[list[int]]:
    """The same plan with every wait pushed as late as the cost allows: a wait swaps places with the agent's
    next action wherever the replayed team cost does not rise, so it ends just before a crossing that needs
    it (a supporter still on its way) or after the agent's arrival, where it is no wait at all; steps in which
    nobody moves or supports are dropped. ``inst``'s starts are the plan's start.

    Waiting is free, so an anytime teacher's plans are full of arbitrary waits (43-60% of ``alns``'s
    off-goal labels at 150 nodes): imitated as they stand, they teach the policy to stay put where nothing
    is gained, while a wait beside a risky edge, for a supporter in sight, is a decision it can learn."""
    if not plan:
        return plan
    steps = np.asarray(plan, dtype=np.int64)
    goals = np.asarray(inst.goals)
    rep = replay(inst, steps)
    cost, positions = rep.cost, rep.positions
    tolerance = 1e-9 * max(1.0, abs(cost))
    for k in range(inst.num_agents):
        for start in range(len(steps) - 2, -1, -1):  # the last waits first: earlier ones then bubble up to them
            t = start
            while t + 1 < len(steps):
                here = positions[t, k]
                if steps[t, k] != here or here == goals[k] or steps[t + 1, k] == positions[t + 1, k]:
                    break  # not a wait, or the next action is a wait too
                trial = steps.copy()
                trial[t, k], trial[t + 1, k] = steps[t + 1, k], positions[t + 2, k]
                out = replay(inst, trial, strict=False)
                if out.invalid or not out.reached or out.cost > cost + tolerance:
                    break
                steps, positions = trial, out.positions
                t += 1
    idle = (steps == positions[:-1]).all(axis=1)  # nobody moves or supports: a step that changes nothing
    return steps[~idle].tolist()


def expert_samples(instances: list[Instance], reward: Signal, teacher: str = "astar",
                   time_limit: float = 30.0, work_limit: float | None = None) -> list[Sample]:
    samples = []
    for inst in instances:
        start = np.asarray(inst.starts)
        samples += plan_samples(inst, start, expert_plan(inst, start, teacher, time_limit, work_limit), reward,
                                eager=teacher in EAGER_TEACHERS)
    return samples


@torch.no_grad()
def dagger_samples(policy: GNNPolicy, instances: list[Instance], reward: Signal,
                   generator: torch.Generator, max_steps_per_node: int = 3, teacher: str = "astar",
                   time_limit: float = 30.0, work_limit: float | None = None) -> list[Sample]:
    """States the (sampling) policy visits, each labelled with astar's first action from there."""
    policy.eval()
    positions = [np.asarray(i.starts) for i in instances]
    active = list(range(len(instances)))
    samples: list[Sample] = []
    for _ in range(max_steps_per_node * max(i.num_nodes for i in instances)):
        if not active:
            break
        batch = build_batch([instances[i] for i in active], [positions[i] for i in active],
                            node_features=policy.config.node_features)
        actions, _, _, _ = evaluate_actions(policy, batch.to(policy.device), generator=generator)
        per_team = team_actions(actions.cpu().numpy(), instances, active)
        still = []
        for i in active:
            inst, act = instances[i], per_team[i]
            plan = expert_plan(inst, positions[i], teacher, time_limit, work_limit)
            samples += plan_samples(inst, positions[i], plan, reward, first_only=True,
                                    eager=teacher in EAGER_TEACHERS)
            positions[i] = joint_step(inst, positions[i], act).next_positions
            if not np.array_equal(positions[i], inst.goals):
                still.append(i)
        active = still
    return samples


def fit(policy: GNNPolicy, optimizer, samples: list[Sample], steps: int, batch_size: int,
        rng: np.random.Generator, max_grad_norm: float, value_coef: float = 0.5, on_step=None) -> float:
    """Cross-entropy on expert actions plus value regression; returns the last loss."""
    loss_value = float("nan")
    device = policy.device
    policy.train()
    for step in range(steps):
        pick = rng.choice(len(samples), size=min(batch_size, len(samples)), replace=False)
        chosen = [samples[i] for i in pick]
        batch = build_batch([s.instance for s in chosen], [s.positions for s in chosen],
                            node_features=policy.config.node_features).to(device)
        target = torch.from_numpy(np.concatenate([s.action for s in chosen])).to(device)
        # teacher forcing: each agent sees the expert's earlier choices
        _, logprob, _, value = evaluate_actions(policy, batch, actions=target)
        ce = -logprob.sum() / len(target)
        returns = torch.tensor([s.value for s in chosen], dtype=value.dtype, device=device)
        loss = ce + value_coef * 0.5 * ((value - returns) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(policy.parameters(), max_grad_norm)
        optimizer.step()
        loss_value = ce.item()
        if on_step is not None:
            on_step(step, loss_value)
    return loss_value


__all__ = ["Sample", "expert_samples", "dagger_samples", "eager_plan", "fit"]
