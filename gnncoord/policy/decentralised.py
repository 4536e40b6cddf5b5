"""The GNN policy executed decentrally (``solve --method dec-gnn``, SPEC section 9): each agent decodes its view.

Every agent runs the shipped policy on its own :class:`~gnncoord.solvers.views.LocalProblem`, the teammates it heard
from in earlier message rounds fixed at their intended actions, and takes its own decision. The policy needs
nothing global: its layers pass messages along edges, and its per-agent inputs (distance to one's goal,
who stands where) are those of the local instance. One batched policy call per message round decides every
agent's local problem at once. The decode is greedy; an agent's decision is a function of its view, its
compass and its messages (:mod:`gnncoord.solvers.decentralised`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..instance import Instance
from ..solvers.base import SolveResult, SolverInputError
from ..solvers.decentralised import Heard, LocalRule, solve_decentralised
from ..solvers.views import LocalProblem
from .decision_points import decision_points
from .decoding import DECISIONS
from .features import static_graph
from .numpy_policy import NumpyPolicy
from .solver import INFERENCE, load_numpy_policy, load_policy


def policy_rule(policy, decisions: str = "points", deadline: float | None = None) -> LocalRule:
    """The local rule of ``policy`` (a :class:`~.numpy_policy.NumpyPolicy` or a torch policy): the greedy joint
    action of every problem's team with its heard intentions fixed (advice is not used: the policy's rounds
    already condition each agent on its lower-rank teammates' choices).

    ``decisions`` (:data:`~.decoding.DECISIONS`): with ``points`` (the default) an agent asks the policy only at
    a decision point of its view (:mod:`.decision_points`, its own patience from its memory of standing still)
    and otherwise steps along its compass; with ``all`` it always asks. A step with nobody at a decision point
    costs no policy call. Past ``deadline`` (a ``time.perf_counter()`` value) a decision raises
    :class:`~gnncoord.solvers.clock.BudgetExceeded`."""
    if decisions not in DECISIONS:
        raise SolverInputError(f"--decisions: unknown mode {decisions!r}; choose from {', '.join(DECISIONS)}")
    if isinstance(policy, NumpyPolicy):
        decider = policy.decider()
    else:
        from .torch_decider import TorchDecider  # imported on use: the numpy engine runs without torch
        decider = TorchDecider(policy, None)

    def rule(problems: list[LocalProblem], heard: list[Heard]) -> list[np.ndarray]:
        joints, deciding = [], []
        for p, h in zip(problems, heard):
            if decisions == "points":
                idle = np.zeros(len(p.team), dtype=np.int64)
                idle[p.me] = p.idle  # a teammate's patience is its own memory, not this agent's
                points = decision_points(static_graph(p.instance), p.positions, idle)
                joint, open_ = points.default.copy(), points.deciding.copy()
            else:
                joint, open_ = p.positions.copy(), np.ones(len(p.team), dtype=bool)  # staying is every agent's option
            for local_agent, action in h.intentions.items():
                open_[local_agent], joint[local_agent] = False, action
            joints.append(joint)
            deciding.append(open_)
        asking = [i for i, p in enumerate(problems) if deciding[i][p.me]]
        if asking:
            with decider.session():
                actions = decider.decide([problems[i].instance for i in asking], [problems[i].positions for i in asking],
                                         greedy=True, deadline=deadline,
                                         defaults=np.concatenate([joints[i] for i in asking]),
                                         deciding=np.concatenate([deciding[i] for i in asking]))
            bounds = np.cumsum([0] + [len(problems[i].team) for i in asking])
            for i, lo, hi in zip(asking, bounds[:-1], bounds[1:]):
                joints[i] = actions[lo:hi]
        return joints
    return rule


def solve_dec_gnn(inst: Instance, *, checkpoint: str | Path | None = None, device: str = "cpu",
                  inference: str = "auto", view_radius: int | None = None, message_hops: int | None = None,
                  message_rounds: int | None = None, time_limit: float | None = None,
                  work_limit: float | None = None, decisions: str | None = None, **_ignored) -> SolveResult:
    """``solve --method dec-gnn``: :func:`policy_rule` of the checkpoint's policy (``decisions``, default
    ``points``), run decentrally; the numpy engine unless ``inference`` is ``torch`` (or the checkpoint needs
    torch). Loading is outside the limits."""
    decisions = decisions or "points"
    if inference not in INFERENCE:
        raise SolverInputError(f"--inference: unknown engine {inference!r}; choose from {', '.join(INFERENCE)}")
    loading = time.perf_counter()
    policy = load_numpy_policy(checkpoint) if inference != "torch" and device == "cpu" else None
    if policy is None and inference == "numpy":
        raise SolverInputError(f"--inference numpy: cannot run {checkpoint or 'models/default'} without torch")
    policy = policy or load_policy(checkpoint, device)
    load_s = round(time.perf_counter() - loading, 4)
    return solve_decentralised(
        inst, lambda deadline: policy_rule(policy, decisions, deadline), "dec-gnn", view_radius=view_radius,
        message_hops=message_hops,
        message_rounds=message_rounds, time_limit=time_limit, work_limit=work_limit,
        stats={"load_s": load_s, "inference": "numpy" if isinstance(policy, NumpyPolicy) else "torch",
               "decisions": decisions})
