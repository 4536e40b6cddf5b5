"""Decentralised execution (SPEC section 9): what each view radius costs the policy and the classical rival.

On every instance of the chosen sets, in one run: the naive plan, the centralised greedy policy (``gnn``, no
limit), and for every view radius ``r`` (message range ``k = r``, ``--rounds`` message rounds) ``dec-gnn``
(the policy on each agent's view) beside ``dec-astar`` (each agent plans its view exactly). Small labelled
sets are scored by optimality against their exact labels; the benchmark cells by gap to the lower bound.
The paired ratio ``dec-gnn / dec-astar`` (geometric mean, 95% bootstrap interval) is the comparison; no
method here has a time limit, so every number is a function of the instances alone.

    python experiments/decentralised.py --out docs/results/decentralised.md
"""

from __future__ import annotations

import argparse
import glob
import platform
import time
from pathlib import Path

import numpy as np

# experiments/ is on sys.path when a script here runs
from table1 import current_commit

from gnncoord.files import atomic_write_text
from gnncoord.instance import load_instances
from gnncoord.methods import solve
from gnncoord.stats import paired_ratio, win_tie_loss

SMALL = "data/n[23]0_a[34]_*.jsonl"
CELLS = ("data/bench/tcgre-bench_v1_n50_a8.jsonl.gz", "data/bench/tcgre-bench_v1_n100_a16.jsonl.gz")


def load_set(pattern: str, per_file: int):
    instances = []
    for path in sorted(glob.glob(pattern)):
        instances += load_instances(path)[:per_file]
    return instances


def run_set(name: str, instances, radii: list[int], rounds: int, labelled: bool) -> list[str]:
    """Every method on every instance; the set's table rows."""
    costs: dict[str, list[float]] = {}
    seconds: dict[str, float] = {}
    reached: dict[str, int] = {}
    methods = [("naive", {}), ("gnn", {})]
    for r in radii:
        for m in ("dec-gnn", "dec-astar"):
            methods.append((f"{m} r={r}", {"method": m, "view_radius": r, "message_hops": r,
                                           "message_rounds": rounds}))
    bound = []
    for i, inst in enumerate(instances):
        for label, options in methods:
            options = dict(options) or {"method": label}
            method = options.pop("method")
            started = time.perf_counter()
            result = solve(inst, method, **options)
            seconds[label] = seconds.get(label, 0.0) + time.perf_counter() - started
            costs.setdefault(label, []).append(result.cost)
            reached[label] = reached.get(label, 0) + int(result.stats.get("reached_by_rule", True))
            if label == "naive":
                bound.append(float(inst.meta["optimal_cost"]) if labelled else result.lower_bound)
        print(f"{name}: {i + 1}/{len(instances)}", flush=True)
    bound_a = np.array(bound)
    rows = []
    for label, _ in methods:
        c = np.array(costs[label])
        quality = (np.where(c > 1e-12, bound_a / np.maximum(c, 1e-12), 1.0).mean() if labelled
                   else (c / bound_a).mean())
        naive_worse = np.mean(c > np.array(costs["naive"]) * (1 + 1e-9))
        versus = ""
        if label.startswith("dec-gnn"):
            rival = np.array(costs[label.replace("dec-gnn", "dec-astar")])
            ci = paired_ratio(c, rival)
            w, t, lo = win_tie_loss(c, rival)
            versus = f"{ci.estimate:.3f} [{ci.low:.3f}, {ci.high:.3f}] ({w}/{t}/{lo})"
        rows.append(f"| {name} | {len(instances)} | {label} | {quality:.4f} | {reached[label]}/{len(instances)} | "
                    f"{naive_worse:.3f} | {seconds[label] / len(instances):.2f} | {versus} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-file", type=int, default=10, help="instances of each small labelled file")
    parser.add_argument("--per-cell", type=int, default=12, help="instances of each benchmark cell")
    parser.add_argument("--radii", type=int, nargs="+", default=[1, 2, 3, 0], help="view radii (0: unlimited)")
    parser.add_argument("--rounds", type=int, default=2, help="message rounds per joint step")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rows = run_set("data/ n20-30 a3-4", load_set(SMALL, args.per_file), args.radii, args.rounds, labelled=True)
    for cell in CELLS:
        rows += run_set(Path(cell).name.split("_v1_")[1].split(".")[0], load_instances(cell)[:args.per_cell],
                        args.radii, args.rounds, labelled=False)
    commit = current_commit()
    text = "\n".join([
        f"Machine: {platform.machine()}, Python {platform.python_version()}, commit {commit}; command: "
        f"`python experiments/decentralised.py --per-file {args.per_file} --per-cell {args.per_cell} "
        f"--radii {' '.join(map(str, args.radii))} --rounds {args.rounds}`.",
        "",
        "Quality: mean optimality against the exact labels (data/), or mean gap to the lower bound (the cells). "
        "Reached: plans the rule took home itself (the others were walked home along the compass at the horizon). "
        "dec-gnn / dec-astar: paired geometric-mean cost ratio at the same radius, 95% bootstrap interval, "
        "(wins/ties/losses).",
        "",
        "| set | instances | method | quality | reached | worse than naive | s / instance | dec-gnn / dec-astar |",
        "|---|---|---|---|---|---|---|---|",
        *rows, ""])
    print(text)
    if args.out:
        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
