"""The learned policy: graph features, the GNN actor-critic, its checkpoints, decoding plans and searching with it."""
