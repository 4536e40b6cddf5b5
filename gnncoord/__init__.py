"""gnncoord: Team Coordination on Graphs with Risky Edges: exact solvers, environments, GNN policies."""

from .instance import Instance, InstanceError, load_instances, save_instances

__version__ = "0.1.0"

__all__ = ["Instance", "InstanceError", "load_instances", "save_instances", "__version__"]
