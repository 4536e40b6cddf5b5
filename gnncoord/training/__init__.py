"""Training the GNN policy: masked PPO, imitation of exact plans, and the PPO objective."""
