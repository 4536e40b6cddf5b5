"""SPEC section 2's shaped reward, shared by the environments and the tabular learner."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RewardConfig:
    """``r = w1 * r_g + w2 * r_m + w3 * r_c`` with SPEC's defaults."""

    w_goal: float = 1.0
    """w1: weight of the goal term r_g."""
    w_move: float = 1.0
    """w2: weight of the movement term r_m = -(team step cost)."""
    w_coord: float = 0.2
    """w3: weight of the coordination term r_c = alpha * CC - beta * RC."""
    goal_bonus: float = 10.0
    """r_g on the step where every agent is on its goal (the episode terminates)."""
    step_penalty: float = 0.01
    """r_g = -step_penalty on every other step."""
    alpha: float = 2.0
    """Reward per supported risky traversal (CC)."""
    beta: float = 5.0
    """Penalty per unsupported risky traversal (RC)."""
    invalid_penalty: float = 5.0
    """Subtracted once per invalid action (as in the seed's code)."""
    gamma: float = 0.95
    """Discount factor the learners use."""

    def components(self, team_cost, cc, rc, at_goal):
        """``(r_g, r_m, r_c)`` before weighting; works on scalars and numpy arrays alike."""
        r_g = np.where(at_goal, self.goal_bonus, -self.step_penalty)
        r_m = -np.asarray(team_cost, dtype=np.float64)
        r_c = self.alpha * np.asarray(cc, dtype=np.float64) - self.beta * np.asarray(rc, dtype=np.float64)
        return r_g, r_m, r_c

    def reward(self, team_cost, cc, rc, at_goal, invalid_count=0):
        """The scalar (or per-row) step reward, invalid-action penalty included."""
        r_g, r_m, r_c = self.components(team_cost, cc, rc, at_goal)
        return (self.w_goal * r_g + self.w_move * r_m + self.w_coord * r_c
                - self.invalid_penalty * np.asarray(invalid_count, dtype=np.float64))
