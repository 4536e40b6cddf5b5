"""Train the GNN policy with masked PPO: ``python train.py --preset quick`` (logic in gnncoord.training.ppo)."""

import sys

from gnncoord.train_cli import main

if __name__ == "__main__":
    sys.exit(main())
