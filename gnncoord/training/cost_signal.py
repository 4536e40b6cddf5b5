"""The objective-aligned RL signal for the GNN: minus team cost, shaped by the admissible bound, undiscounted.

Per step, in units of the instance's mean edge cost ``s`` (so the signal, like the features, does
not change when every cost is scaled by one factor)::

    r_t = ( -teamcost_t + LB(p_t) - LB(p_{t+1}) ) / s

``LB(p) = sum_k d_w(p_k, g_k)`` is the baseline lower bound from joint position ``p`` (SPEC
section 7, :mod:`gnncoord.solvers.bounds`), so the shaping is potential-based with
``phi = -LB`` and ``phi(goal) = 0``: an episode that reaches the goals returns exactly
``-(plan cost - LB(starts)) / s``, and with no discount the RL optimum is the minimum-cost plan.
An agent walking a risk-free shortest path earns 0 per step; every positive return is impossible.

**The step limit.** Waiting is free in TCGRE, so a policy that never finishes must not look good.
With literal bootstrapping at the limit it does: waiting forever returns 0 while any plan that needs
coordination returns ``LB - C* < 0``, so "stall" would be the RL optimum (the stochastic-shortest-
path assumption that improper policies cost infinity fails when waits cost nothing). Two modes:

``complete`` (default)
    The deployed decoder finishes an unfinished plan naively at the step limit (every agent walks
    its nominal shortest path alone), so the cost-to-go at the limit is *known*, not estimated: the
    last step also earns ``-(naive_to_go(p) - LB(p)) / s`` and the episode ends. The return is then
    exactly minus the excess cost of the plan the system outputs; stalling scores as naive.
``bootstrap``
    Truncation is a time limit (Pardo et al. 2018): the last step earns the critic's value of the
    final state instead, as the issue's recipe states. Kept to measure the difference.
"""

from __future__ import annotations

import numpy as np

from ..instance import Instance
from ..solvers.tables import CostTables

TRUNCATION_MODES = ("complete", "bootstrap")


class CostSignal:
    """Computes :mod:`this module`'s rewards for a batched environment's slots, caching tables per instance."""

    def __init__(self, truncation: str = "complete"):
        if truncation not in TRUNCATION_MODES:
            raise ValueError(f"truncation must be one of {', '.join(TRUNCATION_MODES)}, got {truncation!r}")
        self.truncation = truncation
        self._cache: dict[int, tuple[Instance, CostTables]] = {}

    def tables(self, inst: Instance) -> CostTables:
        hit = self._cache.get(id(inst))
        if hit is None or hit[0] is not inst:
            if len(self._cache) > 4096:
                self._cache.clear()
            hit = (inst, CostTables(inst))
            self._cache[id(inst)] = hit
        return hit[1]

    def step_rewards(self, instances: list[Instance], before: np.ndarray, after: np.ndarray, team_cost: np.ndarray,
                     terminated: np.ndarray, truncated: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rewards of one batched step and the naive completion cost (in cost units, 0 where none).

        ``before`` / ``after`` are ``(B, A)`` padded positions (``after`` = the step's final positions,
        before any auto-reset); rows are cut to each instance's team size. Under ``bootstrap`` the
        caller adds the critic's value of truncated rows itself.
        """
        rewards = np.zeros(len(instances))
        completion = np.zeros(len(instances))
        for b, inst in enumerate(instances):
            t = self.tables(inst)
            N = inst.num_agents
            p0, p1 = before[b, :N], after[b, :N]
            lb_after = 0.0 if terminated[b] else float(t.lower_bound(p1))
            r = -team_cost[b] + float(t.lower_bound(p0)) - lb_after
            if truncated[b] and self.truncation == "complete":
                completion[b] = float(t.naive_to_go(p1))
                r -= completion[b] - lb_after
            rewards[b] = r / t.scale
        return rewards, completion

    def plan_values(self, inst: Instance, states: list[np.ndarray], team_costs: list[float]) -> list[float]:
        """Undiscounted shaped values along a plan that reaches the goals: ``-(cost to go - LB(state)) / s``."""
        t = self.tables(inst)
        values, to_go = [], 0.0
        for state, cost in zip(reversed(states), reversed(team_costs)):
            to_go += cost
            values.append(-(to_go - float(t.lower_bound(np.asarray(state)))) / t.scale)
        return values[::-1]
