"""gnncoord: Team Coordination on Graphs with Risky Edges: exact solvers, environments, GNN policies."""

import gymnasium as _gymnasium

from .instance import Instance, InstanceError, load_instances, save_instances

__version__ = "0.1.0"

# Registered by name only: gnncoord.envs (and torch, which only its PyG helper imports) stay unloaded
# until gymnasium.make builds the env.
if "gnncoord/TeamCoord-v0" not in _gymnasium.registry:
    _gymnasium.register(id="gnncoord/TeamCoord-v0", entry_point="gnncoord.envs:TeamCoordEnv")

__all__ = ["Instance", "InstanceError", "load_instances", "save_instances", "__version__"]
