"""Leaving a cycle: of a team's sampled joint actions, the most probable one that reaches an unvisited state."""

from __future__ import annotations

import numpy as np

from ..dynamics import joint_step
from ..instance import Instance

#: Sampled joint actions tried at a state where the decoded one would re-enter a visited state.
ESCAPE_SAMPLES = 16


def pick_escapes(instances: list[Instance], positions: list, visited: list[set], actions: np.ndarray,
                 logprob: np.ndarray) -> dict[int, np.ndarray]:
    """From :data:`ESCAPE_SAMPLES` sampled joint actions of every team (copy-major, as ``concat_batches`` of
    the copies lays them out), each team's most probable one that leads to an unvisited state."""
    escapes, offset = {}, 0
    copies = [i for _ in range(ESCAPE_SAMPLES) for i in range(len(instances))]
    for copy, i in enumerate(copies):
        act = actions[offset: offset + instances[i].num_agents]
        offset += instances[i].num_agents
        fresh = joint_step(instances[i], positions[i], act).next_positions.tobytes() not in visited[i]
        if fresh and (i not in escapes or logprob[copy] > escapes[i][1]):
            escapes[i] = (act, logprob[copy])
    return {i: act for i, (act, _) in escapes.items()}
