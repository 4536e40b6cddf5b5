"""The seed paper's learners on one EG: tabular Q-learning and PPO with an MLP over the full observation."""
