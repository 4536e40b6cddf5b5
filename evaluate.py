"""Evaluate a trained policy against exact labels: ``python evaluate.py --json`` (logic in gnncoord)."""

import sys

from gnncoord.evaluate_cli import main

if __name__ == "__main__":
    sys.exit(main())
