"""The generalisation study: the shipped GNN policy against exact solutions, far beyond its training sizes.

    python experiments/generalization.py [--checkpoint models/default] [--per-cell 20] [--out docs/results]
                                          [--workers K | --ray ADDRESS]

Evaluates on (all instances generated here with fixed seeds and labelled with astar, cached in
``data/generalization/``): random EGs of 5-50 nodes x 1-6 agents (densities cycled), 4-neighbour grids
with non-uniform costs, per-agent goals and support from neighbours (a family the generator never
trains on), and the seed's own 17 graphs x 2/3/4 agents. Writes ``generalization.md`` plus figures into
``--out``; the README shows the headline table and figure.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from gnncoord import load_instances, save_instances  # noqa: E402
from gnncoord.arguments import add_engine_arguments, executor_from_args  # noqa: E402
from gnncoord.datasets import label_all  # noqa: E402
from gnncoord.evaluation import evaluate_policy, markdown_table  # noqa: E402
from gnncoord.executor import ExecutorError  # noqa: E402
from gnncoord.files import atomic_write_bytes, atomic_write_text  # noqa: E402
from gnncoord.generator import DENSITIES, generate, generate_grid  # noqa: E402
from gnncoord.plots import examples_figure, generalization_figure, optimality_time_figure  # noqa: E402
from gnncoord.policy.checkpoint import load_checkpoint  # noqa: E402

SIZES = (5, 10, 20, 30, 40, 50)
TEAMS = (1, 2, 3, 4, 6)
GRIDS = ((3, 4), (4, 4), (5, 5), (6, 6), (7, 7))
GRID_TEAMS = (2, 3, 4)
SEED = 20_000  # disjoint from training (train seed streams) and from data/ (10_000 + ...)


def random_family(per_cell: int) -> list:
    out = []
    for n in SIZES:
        for k in TEAMS:
            rng = np.random.default_rng([SEED, n, k])
            for i in range(per_cell):
                density = DENSITIES[i % 3]
                out.append(generate(None, rng, num_nodes=n, num_agents=k, density=density).with_meta(density=density))
    return out


def grid_family(per_cell: int) -> list:
    out = []
    for rows, cols in GRIDS:
        for k in GRID_TEAMS:
            rng = np.random.default_rng([SEED + 1, rows, cols, k])
            out += [generate_grid(rows, cols, k, rng).with_meta(density="grid") for _ in range(per_cell)]
    return out


def cached(name: str, build, engine) -> list:
    """Labelled instances from ``data/generalization/<name>.jsonl``, built and labelled once."""
    path = REPO / "data" / "generalization" / f"{name}.jsonl"
    if path.exists():
        return load_instances(path)
    labelled = label_all(build(), engine, desc=f"labelling {name}")
    save_instances(path, labelled)
    return labelled


def jsg_points(instances) -> tuple[list, list]:
    """jsg's median time per (nodes, agents) group where it fits in 10 s (it is exact: optimality 1)."""
    from gnncoord.methods import BudgetExceeded, solve
    from gnncoord.solvers.jsg import jsg_size

    xs, ys = [], []
    for key in sorted({(i.num_nodes, i.num_agents) for i in instances}):
        group = [i for i in instances if (i.num_nodes, i.num_agents) == key][:5]
        if jsg_size(group[0])[1] > 3e7:
            continue
        times = []
        try:
            for inst in group:
                times.append(solve(inst, "jsg", time_limit=10).time_s)
        except BudgetExceeded:
            continue
        xs.append(1.0 / float(np.median(times)))
        ys.append(1.0)
    return xs, ys


def section(title: str, summary: dict, command_note: str = "") -> str:
    return (f"### {title}\n\n{command_note}"
            f"{summary['n_instances']} instances: mean optimality **{summary['mean_optimality']:.3f}**, "
            f"success **{100 * summary['success_rate']:.1f}%**, naive {summary['naive_optimality']:.3f}.\n\n"
            f"{markdown_table(summary)}\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=str(REPO / "models" / "default"))
    parser.add_argument("--per-cell", type=int, default=20)
    parser.add_argument("--out", default=str(REPO / "docs" / "results"))
    add_engine_arguments(parser, default_workers=2, what="labelling")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    policy, data = load_checkpoint(args.checkpoint)
    train_args = data["args"]
    train_range = (train_args["min_nodes"], train_args["max_nodes"])

    try:
        engine = executor_from_args(args)
    except ExecutorError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    with engine:
        families = {
            "random": cached(f"random_n5-50_a1-6_x{args.per_cell}_s{SEED}", lambda: random_family(args.per_cell),
                             engine),
            "grid": cached(f"grid_3x4-7x7_a2-4_x{args.per_cell}_s{SEED + 1}", lambda: grid_family(args.per_cell),
                           engine),
            "paper": cached("paper_graphs", lambda: load_instances(REPO.parent / "shared" / "benchmarks" /
                                                                   "paper_graphs.jsonl"), engine),
        }
    out = Path(args.out)
    results = {}
    for name, instances in families.items():
        summary, rows = evaluate_policy(policy, instances)
        results[name] = (summary, rows, instances)
        atomic_write_text(out / f"generalization_{name}.json", json.dumps(summary, indent=2) + "\n")

    summary, rows, instances = results["random"]
    atomic_write_bytes(out / "generalization.png", generalization_figure(summary, train_range))
    atomic_write_bytes(out / "optimality_vs_time.png",
                       optimality_time_figure(rows, {"jsg": jsg_points(instances)}))
    grid_summary, grid_rows, grid_instances = results["grid"]
    atomic_write_bytes(out / "generalization_grid.png", generalization_figure(grid_summary))
    atomic_write_bytes(out / "examples_grid.png", examples_figure(grid_rows, grid_instances, 2))
    atomic_write_bytes(out / "examples_random.png", examples_figure(rows, instances, 2))

    big = [g for g in summary["groups"] if g["nodes"] == 30 and g["agents"] == 4]
    speed = ""
    if big and big[0]["median_exact_time_s"]:
        g = big[0]
        speed = (f"On 30-node, 4-agent instances the policy's median inference time is "
                 f"{1e3 * g['median_policy_time_s']:.2f} ms against astar's {1e3 * g['median_exact_time_s']:.2f} ms "
                 f"(astar {g['median_policy_time_s'] / g['median_exact_time_s']:.0f}x faster).\n\n")
    text = [
        "# Generalisation study\n",
        f"Produced by `python experiments/generalization.py {' '.join(sys.argv[1:])}` on "
        f"{platform.node() and 'the development machine'} (2 CPU cores, no GPU, "
        f"Python {platform.python_version()}), in {time.perf_counter() - started:.0f} s. Greedy decoding. "
        f"The policy was trained on {train_range[0]}-{train_range[1]} nodes and "
        f"{train_args['min_agents']}-{train_args['max_agents']} agents "
        f"(imitation warm start: {'yes' if train_args.get('imitation_steps') else 'no'}). Optimality is "
        "`optimal_cost / policy_cost` against astar's exact cost, 0 when the team does not arrive within "
        "`4 n` steps. Policy time is inference only (batched decoding, wall time per instance); astar time is "
        "its solve time when the set was labelled.\n",
        speed,
        "![generalisation](generalization.png)\n\n![optimality vs time](optimality_vs_time.png)\n",
        section("Random EGs (5-50 nodes, 1-6 agents, densities cycled)", summary),
        section("Grids (non-uniform costs, per-agent goals, support from neighbours): never trained on",
                grid_summary),
        "![grids](generalization_grid.png)\n\n![worst grid instances](examples_grid.png)\n",
        section("The seed's own graphs (17 graphs x 2/3/4 agents)", results["paper"][0]),
    ]
    atomic_write_text(out / "generalization.md", "\n".join(text))
    print(f"wrote {out / 'generalization.md'} in {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
