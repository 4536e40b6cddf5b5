"""One joint step's actions from the torch :class:`~.network.GNNPolicy`: greedy or sampled, and cycle escapes."""

from __future__ import annotations

import contextlib

import numpy as np
import torch

from ..instance import Instance
from ..threads import single_thread
from .escapes import ESCAPE_SAMPLES, pick_escapes
from .features import build_batch, concat_batches
from .network import GNNPolicy, evaluate_actions, option_rows, repeat_encoding


class TorchDecider:
    """The decider of :func:`.decoding.run_policy` for a torch policy.

    Sampled decodes draw from ``generator``. Cycle escapes draw from it too when it is given, and otherwise
    from ``numpy.random.default_rng(escape_seed)`` by Gumbel-max, exactly as the numpy engine draws them
    (:class:`.numpy_policy.NumpyDecider`), so that greedy decodes agree across engines.
    """

    def __init__(self, policy: GNNPolicy, generator: torch.Generator | None, escape_seed: int = 0):
        self.policy, self.generator = policy, generator
        self.escape_generator = generator if generator is not None else np.random.default_rng(escape_seed)

    @contextlib.contextmanager
    def session(self):
        """One torch thread, no gradients, the policy in eval mode."""
        self.policy.eval()
        with single_thread(), torch.no_grad():
            yield

    def decide(self, instances: list[Instance], positions: list, *, greedy: bool, deadline: float | None,
               defaults: np.ndarray | None = None, deciding: np.ndarray | None = None) -> np.ndarray:
        """Every agent's SPEC action, teams one after another; with ``deciding``, the others take ``defaults``."""
        batch = build_batch(instances, positions, deadline, self.policy.config.node_features)
        fixed = None
        if deciding is not None:
            fixed = torch.where(torch.from_numpy(deciding), -1, option_rows(batch, torch.from_numpy(defaults)))
        actions, _, _, _ = evaluate_actions(self.policy, batch.to(self.policy.device), greedy=greedy,
                                            generator=self.generator, deadline=deadline, fixed=fixed)
        return actions.cpu().numpy()

    def escapes(self, instances: list[Instance], positions: list, visited: list[set],
                deadline: float | None) -> dict[int, np.ndarray]:
        """For each team ``i``, the most probable of :data:`ESCAPE_SAMPLES` sampled joint actions whose next
        state is not in ``visited[i]`` (none where every sample revisits)."""
        policy = self.policy
        # one featurisation and one encoding of the looping states, repeated for the samples
        batch = build_batch(instances, positions, deadline, policy.config.node_features).to(policy.device)
        encoded = repeat_encoding(policy.encode(batch), ESCAPE_SAMPLES)
        actions, logprob, _, _ = evaluate_actions(policy, concat_batches([batch] * ESCAPE_SAMPLES), greedy=False,
                                                  generator=self.escape_generator, encoded=encoded, deadline=deadline)
        return pick_escapes(instances, positions, visited, actions.cpu().numpy(), logprob.cpu().numpy())

