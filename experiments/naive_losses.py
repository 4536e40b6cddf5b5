"""Where the greedy policy loses to the naive plan, and to what: its unsupported moves off the shortest paths.

Decodes ``--checkpoint`` greedily on labelled instance files, as ``evaluate.py`` does (the same plans), and for
every plan worse than naive lists its unsupported detours (:func:`gnncoord.evaluation.unsupported_detours`):
moves that no teammate supports and that leave every cost-shortest path to the mover's goal, split into risky
crossings and ordinary moves, with their cost over the shortest path. A plan counts as *explained* when its
detours cost at least its excess over naive: the loss lies in moves that a later support did not pay back.

    python experiments/naive_losses.py --instances 'data/shifted/*.jsonl' --out docs/results/naive_losses_shifted.md
"""

from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table1 import current_commit  # noqa: E402

from gnncoord.arguments import UsageError  # noqa: E402
from gnncoord.datasets import check_labels  # noqa: E402
from gnncoord.evaluate_cli import expand_instance_args  # noqa: E402
from gnncoord.evaluation import WORSE_TOL, evaluate_policy, unsupported_detours  # noqa: E402
from gnncoord.files import write_report  # noqa: E402
from gnncoord.instance import InstanceError, load_instances  # noqa: E402


def losses(policy, instances, sets) -> list[dict]:
    """One row per plan worse than naive: its costs, its unsupported detours by kind, its supports."""
    _, rows = evaluate_policy(policy, instances, sets=sets)
    out = []
    for inst, row in zip(instances, rows):
        if not row["worse_than_naive"] or not row["reached"]:
            continue
        found = unsupported_detours(inst, row["plan"])
        risky = [d["extra"] for d in found if d["risky"]]
        ordinary = [d["extra"] for d in found if not d["risky"]]
        excess = row["policy_cost"] - row["naive_cost"]
        out.append({"set": row["set"], "name": row["name"], "nodes": row["nodes"], "agents": row["agents"],
                    "policy_cost": row["policy_cost"], "naive_cost": row["naive_cost"], "excess": excess,
                    "risky_detours": len(risky), "risky_extra": sum(risky),
                    "ordinary_detours": len(ordinary), "ordinary_extra": sum(ordinary),
                    "supports": sum(a == inst.num_nodes for step in row["plan"] for a in step),
                    "explained": sum(risky) + sum(ordinary) >= excess - WORSE_TOL})
    return out


def markdown(rows: list[dict], total: int, command: str) -> str:
    lines = ["# Where the greedy policy loses to naive", "",
             f"`{command}` at commit {current_commit()}, {platform.processor() or 'CPU'}, one process.", "",
             f"{len(rows)} of {total} plans are worse than naive; {sum(r['explained'] for r in rows)} of them are "
             "explained (their unsupported detours cost at least their excess over naive); "
             f"{sum(r['risky_detours'] > 0 for r in rows)} hold an unsupported risky detour, "
             f"{sum(r['ordinary_detours'] > 0 for r in rows)} an ordinary one.", "",
             "| set | instance | nodes | agents | policy | naive | excess | risky detours (cost) | "
             "ordinary detours (cost) | supports | explained |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['set']} | {r['name']} | {r['nodes']} | {r['agents']} | {r['policy_cost']:.2f} | "
                     f"{r['naive_cost']:.2f} | {r['excess']:.2f} | {r['risky_detours']} ({r['risky_extra']:.2f}) | "
                     f"{r['ordinary_detours']} ({r['ordinary_extra']:.2f}) | {r['supports']} | "
                     f"{'yes' if r['explained'] else 'no'} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="models/default")
    parser.add_argument("--instances", nargs="+", default=["data/shifted/*.jsonl"],
                        help="labelled instance files, folders or patterns")
    parser.add_argument("--out", type=Path, default=None, help="markdown table (its JSON beside it)")
    args = parser.parse_args(argv)
    try:
        files = expand_instance_args(args.instances)
        instances, sets = [], []
        for path in files:
            loaded = load_instances(path)
            check_labels(loaded, [f"{path} instance {k + 1}" for k in range(len(loaded))])
            unlabelled = [k + 1 for k, inst in enumerate(loaded) if inst.meta.get("optimal_cost") is None]
            if unlabelled:
                raise UsageError(f"{path} instance {unlabelled[0]}: no optimal_cost label "
                                 "(label it with gnncoord make-eval-set, or evaluate.py labels it on the fly)")
            instances += loaded
            sets += [Path(path).stem] * len(loaded)
        from gnncoord.policy.solver import load_policy  # imported on use: torch loads only after the input checks

        policy = load_policy(args.checkpoint)
    except (UsageError, InstanceError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = losses(policy, instances, sets)
    command = "python experiments/naive_losses.py " + " ".join(
        ["--checkpoint", str(args.checkpoint), "--instances", *args.instances])
    text = markdown(rows, len(instances), command)
    print(text)
    if args.out:
        write_report(args.out, text, {"checkpoint": str(args.checkpoint), "instances": len(instances), "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
