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
from ..solvers.base import NO_DEADLINE, Deadline, nominal_shortest_paths, path_from_row
from ..solvers.bounds import heuristic_weight_array

TRUNCATION_MODES = ("complete", "bootstrap")


class CostTables:
    """Per-agent distances to the goals of one instance, in cost units: the baseline bound's and the
    nominal ones, with each goal's nominal shortest-path tree (two Dijkstra runs per distinct goal).

    ``lower_bound`` / ``naive_to_go`` take joint positions ``(..., N)`` and return ``(...)``. The Dijkstra
    rows are computed under ``deadline`` (a big team's thousands of goals take seconds).
    """

    def __init__(self, inst: Instance, deadline: Deadline = NO_DEADLINE):
        self.inst = inst
        self.scale = float(inst.edge_cost.mean()) if inst.num_edges else 1.0  # mean nominal edge cost
        distinct, row = np.unique(np.asarray(inst.goals, dtype=np.int64), return_inverse=True)
        self._agents = np.arange(inst.num_agents)
        self._tree_of_agent = row
        bound, _ = nominal_shortest_paths(inst, heuristic_weight_array(inst), sources=distinct.tolist(),
                                          deadline=deadline)
        naive, self._pred = nominal_shortest_paths(inst, sources=distinct.tolist(), deadline=deadline)
        self.bound = bound[row]  # (N, n) d_w(v, g_k)
        self.naive = naive[row]  # (N, n) d_c(v, g_k)

    def lower_bound(self, positions: np.ndarray):
        """Baseline bound of joint positions: the sum of ``d_w`` to the goals."""
        return self.bound[self._agents, positions].sum(axis=-1)

    def naive_to_go(self, positions: np.ndarray):
        """Cost of finishing naively from joint positions: the sum of nominal distances to the goals."""
        return self.naive[self._agents, positions].sum(axis=-1)

    def path_home(self, k: int, v: int) -> list[int]:
        """Agent ``k``'s nominal shortest path ``v .. g_k`` (graphs are undirected: the goal's tree reversed)."""
        g = self.inst.goals[k]
        return path_from_row(self._pred[self._tree_of_agent[k]], g, int(v))[::-1]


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
