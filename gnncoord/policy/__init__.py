"""The learned policy: graph features, the GNN actor-critic, and decoding plans from it."""
