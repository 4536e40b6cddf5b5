"""Checks on decoded plans that several test files share."""

from __future__ import annotations

import numpy as np

from gnncoord.dynamics import joint_step


def revisits(inst, plan) -> int:
    """How many steps of ``plan`` enter a joint state the team had already stood in."""
    positions = np.array(inst.starts)
    seen, count = {positions.tobytes()}, 0
    for step in plan:
        positions = joint_step(inst, positions, np.array(step)).next_positions
        count += positions.tobytes() in seen
        seen.add(positions.tobytes())
    return count
