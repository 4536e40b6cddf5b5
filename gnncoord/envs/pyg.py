"""Graph observations as ``torch_geometric`` data (the only module of the envs that imports torch)."""

from __future__ import annotations

import numpy as np
import torch
from torch_geometric.data import Data

#: Index-valued keys and what PyG must add to them when it batches graphs.
_NODE_INDEX_KEYS = ("agent_node", "goal_node")


class TeamCoordData(Data):
    """A ``Data`` whose support pairs and agent indices get the right offsets in ``Batch``."""

    def __inc__(self, key, value, *args, **kwargs):
        if key == "support_index":
            return torch.tensor([[self.num_nodes], [self.edge_index.size(1)]])
        if key in _NODE_INDEX_KEYS:
            return self.num_nodes
        if key == "agent_batch":
            return 1
        return super().__inc__(key, value, *args, **kwargs)


def to_pyg(obs: dict[str, np.ndarray]) -> TeamCoordData:
    """Wrap a single or batched graph observation in tensors (no feature logic of its own).

    A batched observation keeps ``batch``, ``agent_batch`` and ``ptr``, so message passing and
    global pooling work on it directly; a single one batches with ``Batch.from_data_list``.
    """
    tensors = {k: torch.from_numpy(np.array(v)) for k, v in obs.items()}
    data = TeamCoordData(**tensors)
    data.num_nodes = int(obs["x"].shape[0])
    return data
