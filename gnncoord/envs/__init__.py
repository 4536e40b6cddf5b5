"""Gymnasium environments of SPEC section 2: :class:`TeamCoordEnv` and the batched trainer env."""

from ..dynamics import default_max_steps
from .batched import BatchedTeamCoordEnv
from .graph import EDGE_FEATURES, NODE_FEATURES, GraphObservationSpace, graph_observation, graph_static
from .sampling import InstanceSampler, MixtureSampler, make_sampler
from .team_coord import OBSERVATIONS, TeamCoordEnv

ENV_ID = "gnncoord/TeamCoord-v0"


def to_pyg(obs):
    """A ``torch_geometric.data.Data`` of a graph observation (single or batched); imports torch."""
    # imported on use: PyG loads only for graph observations
    from .pyg import to_pyg as convert

    return convert(obs)


__all__ = ["BatchedTeamCoordEnv", "ENV_ID", "EDGE_FEATURES", "GraphObservationSpace", "InstanceSampler",
           "MixtureSampler", "NODE_FEATURES", "OBSERVATIONS", "TeamCoordEnv", "default_max_steps", "graph_observation",
           "graph_static", "make_sampler", "to_pyg"]
