"""Add node positions to the shipped hard-regime and benchmark files, regenerating each instance from its seed.

Files written before instances carried ``positions`` (SPEC section 4) lack them. Every line of
``data/hard`` and ``data/bench`` names its family and seed, so the generator redraws it; the redrawn
instance must state the very same problem (same fingerprint of SPEC's problem fields) or the script
stops, and only then is ``positions`` added, every label kept. Random graphs have no positions and
are left as they are. Running it again changes nothing.

    .venv/bin/python experiments/add_positions.py            # data/hard and data/bench in place
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

from gnncoord.bench_suite import draw as draw_bench_instance
from gnncoord.benchmarking import instance_fingerprint
from gnncoord.hard_datasets import hard_instances
from gnncoord.instance import load_instances, save_instances


@functools.cache
def hard_set(nodes: int, agents: int, seed: int) -> tuple:
    """One data/hard set as the generator draws it now, drawn once for all of its lines."""
    return tuple(hard_instances(nodes, agents, seed))


def redraw(line: dict):
    """The instance of ``line`` as the generator draws it now."""
    if "suite" in line:  # data/bench: one seed per instance
        return draw_bench_instance(line["num_nodes"], len(line["starts"]), line["index"], line.get("attempt", 0))
    return hard_set(line["nodes"], line["agents"], line["seed"])[line["index"]]


def add_positions(path: Path) -> int:
    """Rewrite ``path`` with positions on every line that can have them; returns how many lines gained them."""
    instances = load_instances(path)
    out, added = [], 0
    for i, inst in enumerate(instances):
        line = inst.to_dict()
        fresh = redraw(line)
        if instance_fingerprint(fresh.to_dict()) != instance_fingerprint(line):
            raise SystemExit(f"error: {path} line {i + 1}: the generator no longer draws this instance")
        if inst.positions is None and fresh.positions is not None:
            inst = inst.with_positions(fresh.positions)
            added += 1
        out.append(inst)
    if added:
        save_instances(path, out)
    return added


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="*", type=Path, help="instance files (default: data/hard and data/bench)")
    args = parser.parse_args(argv)
    paths = args.paths or sorted(Path("data/hard").glob("*.jsonl")) + sorted(Path("data/bench").glob("*.jsonl.gz"))
    for path in paths:
        print(f"{path}: {add_positions(path)} lines gained positions", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
