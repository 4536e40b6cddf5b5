"""Instances the suite never saw: its four families with other options, at sizes between its cells.

Writes one JSON Lines file (atomically) for ``experiments/bench.py --instances``: per size of ``--sizes``,
``--per-size`` instances cycling through :data:`VARIANTS` (each a family with options the suite does not
use: other risky fractions, hub shares, support costs, obstacle ratios, roadmap degrees), each from its
own seed ``(--seed, nodes, agents, index)``. A check that a method was built for the families, not for
the suite's draws.

    python experiments/unseen_cells.py --out runs/unseen.jsonl
    python experiments/bench.py --instances runs/unseen.jsonl --methods alns,subteam --budgets 10 --name unseen_10s
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from gnncoord.families import generate_family
from gnncoord.instance import save_instances

#: (label, family, options): none of these option sets is one of the suite's.
VARIANTS = (
    ("roadmap-k6-paid", "roadmap", {"k": 6, "support_cost": 0.1, "risky_fraction": 0.4}),
    ("grid-dense-obstacles", "grid", {"obstacle_ratio": 0.3, "hub_fraction": 0.25}),
    ("voronoi-paid", "voronoi", {"support_cost": 0.3, "support_size": 3}),
    ("random-sparse-hubs", "random", {"density": "sparse", "hub_fraction": 0.8, "risky_fraction": 0.5}),
)


def parse_size(text: str) -> tuple[int, int]:
    nodes, agents = (int(x) for x in text.lower().split("x"))
    if nodes < 2 or agents < 1:
        raise ValueError(text)
    return nodes, agents


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["150x24", "300x48", "700x96"], help="NODESxAGENTS")
    parser.add_argument("--per-size", type=int, default=4)
    parser.add_argument("--seed", type=int, default=91_000)
    parser.add_argument("--out", required=True, help="a .jsonl or .jsonl.gz file")
    args = parser.parse_args(argv)
    try:
        sizes = [parse_size(s) for s in args.sizes]
        if args.per_size < 1:
            raise ValueError(args.per_size)
    except ValueError:
        print("error: --sizes are NODESxAGENTS (nodes >= 2, agents >= 1) and --per-size >= 1", file=sys.stderr)
        return 2
    instances = []
    for nodes, agents in sizes:
        for index in range(args.per_size):
            label, family, options = VARIANTS[index % len(VARIANTS)]
            seed = [args.seed, nodes, agents, index]
            inst = generate_family(family, nodes, agents, np.random.default_rng(seed), **options)
            instances.append(inst.with_meta(family=label, index=index, seed=seed, cell=f"{nodes}x{agents}",
                                            name=f"unseen_{label}_{nodes}x{agents}_{index}"))
    save_instances(args.out, instances)
    print(f"wrote {len(instances)} instances to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
