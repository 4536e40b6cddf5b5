"""What asking the policy only at decision points loses on small labelled sets and buys at scale.

Small: greedy decodes of ``models/default`` (or ``--checkpoint``) on the first ``--per-file`` instances of
every ``data/n*_a*.jsonl`` file and of ``data/shifted/``, with every agent deciding (``all``) and with
``points``: mean optimality against the exact labels, success, share worse than naive.
Scale: the complete greedy plan (no time limit, no naive completion) of ``points`` on the first
``--per-cell`` instances of the suite's largest cells: seconds, joint steps, steps and cost against the
naive plan and against ``alns``'s plan at ``--rival-limit`` seconds (the best known plan); ``all`` beside it
under a ``--all-limit`` second deadline (it rarely finishes).

    python experiments/decision_points.py --out docs/results/decision_points.md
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
from gnncoord.policy.decoding import optimality, run_policy
from gnncoord.policy.solver import load_policy
from gnncoord.solvers import solve
from gnncoord.solvers.naive import solve_naive

SCALE_CELLS = ("1000_a64", "2000_a128")


def small_rows(policy, pattern: str, per_file: int) -> list[str]:
    instances = []
    for path in sorted(glob.glob(pattern)):
        instances += load_instances(path)[:per_file]
    naive = [solve_naive(inst).cost for inst in instances]
    rows = []
    for mode in ("all", "points"):
        started = time.perf_counter()
        outcomes = run_policy(policy, instances, greedy=True, decisions=mode)
        seconds = time.perf_counter() - started
        ratio = np.array([optimality(inst.meta["optimal_cost"], out.cost) for inst, out in zip(instances, outcomes)])
        worse = np.mean([(out.cost if out.reached else np.inf) > cost + 1e-9 for out, cost in zip(outcomes, naive)])
        rows.append(f"| {pattern} | {len(instances)} | {mode} | {ratio.mean():.4f} | "
                    f"{np.mean([o.reached for o in outcomes]):.3f} | {worse:.3f} | "
                    f"{np.mean([len(o.plan) for o in outcomes]):.1f} | {seconds:.1f} |")
    return rows


def scale_rows(policy, suite: Path, per_cell: int, all_limit: float, rival_limit: float) -> list[str]:
    rows = []
    for cell in SCALE_CELLS:
        for inst in load_instances(suite / f"tcgre-bench_v1_n{cell}.jsonl.gz")[:per_cell]:
            naive = solve_naive(inst)
            rival = solve(inst, "alns", time_limit=rival_limit, seed=0)
            for mode, limit in (("points", None), ("all", all_limit)):
                started = time.perf_counter()
                deadline = None if limit is None else started + limit
                out = run_policy(policy, [inst], greedy=True, decisions=mode, deadline=deadline)[0]
                seconds = time.perf_counter() - started
                cost = f"{out.cost / naive.cost:.4f} / {out.cost / rival.cost:.4f}" if out.reached else "not reached"
                rows.append(f"| {inst.name} | {mode} | {seconds:.2f} | {len(out.plan)} | {len(naive.plan)} | "
                            f"{len(rival.plan)} | {len(out.plan) / max(len(rival.plan), 1):.2f} | {cost} |")
            print(rows[-2], rows[-1], sep="\n", flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--per-file", type=int, default=30, help="instances of each small file")
    parser.add_argument("--per-cell", type=int, default=8, help="instances of each large cell")
    parser.add_argument("--all-limit", type=float, default=30.0, help="seconds the all-agents decode may take")
    parser.add_argument("--rival-limit", type=float, default=10.0, help="seconds of alns for the best known plan")
    parser.add_argument("--suite", type=Path, default=Path("data/bench"))
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    policy = load_policy(args.checkpoint)
    commit = current_commit()
    lines = ["# Decision points: the greedy decode with every agent deciding and with only deciders",
             "", f"`python experiments/decision_points.py` at commit {commit}, {platform.processor() or 'CPU'}, "
             "one process, one thread.", "",
             "| set | instances | decisions | mean optimality | success | worse than naive | steps | seconds |",
             "|---|---|---|---|---|---|---|---|"]
    for pattern in ("data/n*_a*.jsonl", "data/shifted/*.jsonl"):
        lines += small_rows(policy, pattern, args.per_file)
        print(*lines[-2:], sep="\n", flush=True)
    lines += ["", f"Complete greedy plans at scale (`all` stopped at {args.all_limit:g} s; the best known plan is "
              f"`alns`'s at {args.rival_limit:g} s):", "",
              "| instance | decisions | seconds | steps | naive steps | best known steps | steps / best known | "
              "cost / naive / best known |",
              "|---|---|---|---|---|---|---|---|"]
    lines += scale_rows(policy, args.suite, args.per_cell, args.all_limit, args.rival_limit)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
