"""Where the greedy policy loses to the naive plan, and to what: detours, unsupported or not, and supports.

Decodes ``--checkpoint`` greedily on labelled instance files, as ``evaluate.py`` does (the same plans), and for
every plan worse than naive sums its detours (:func:`gnncoord.evaluation.detours`: moves that cost more than the
way they bring the mover home) in three kinds: unsupported risky crossings, unsupported ordinary moves (a helper's
walk, say) and supported crossings that are still dearer than the shortest way; and its supports' ``c'``. What
the plan spent on them, less what its supports saved the movers, is its excess over naive; the table shows where
the spending went.

    python experiments/naive_losses.py --instances 'data/shifted/*.jsonl' --out docs/results/naive_losses_shifted.md

``--rule`` decodes under a decode rule of ``decode_rules.py`` (``cut``, ``guard+cut``, ...): what is left to lose.
"""

from __future__ import annotations

import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from decode_rules import rule_arguments, rule_command, rule_inputs  # noqa: E402
from table1 import current_commit  # noqa: E402

from gnncoord.arguments import UsageError  # noqa: E402
from gnncoord.evaluation import detours, evaluate_policy  # noqa: E402
from gnncoord.files import write_report  # noqa: E402


def losses(policy, instances, sets, options: dict | None = None) -> list[dict]:
    """One row per plan worse than naive: its costs, its unsupported detours by kind, its supports. ``options``:
    ``evaluate_policy``'s decode rule options."""
    _, rows = evaluate_policy(policy, instances, sets=sets, **(options or {}))
    out = []
    for inst, row in zip(instances, rows):
        if not row["worse_than_naive"] or not row["reached"]:
            continue
        found = detours(inst, row["plan"])
        kinds = {"risky": [d["extra"] for d in found if d["risky"] and not d["supported"]],
                 "ordinary": [d["extra"] for d in found if not d["risky"]],
                 "supported": [d["extra"] for d in found if d["supported"]]}
        supports = sum(a == inst.num_nodes for step in row["plan"] for a in step)
        out.append({"set": row["set"], "name": row["name"], "nodes": row["nodes"], "agents": row["agents"],
                    "policy_cost": row["policy_cost"], "naive_cost": row["naive_cost"],
                    "excess": row["policy_cost"] - row["naive_cost"],
                    **{f"{kind}_detours": len(extra) for kind, extra in kinds.items()},
                    **{f"{kind}_extra": sum(extra) for kind, extra in kinds.items()},
                    "supports": supports, "support_cost": supports * inst.support_cost})
    return out


def markdown(rows: list[dict], total: int, command: str, commit: str) -> str:
    lines = ["# Where the greedy policy loses to naive", "",
             f"`{command}` at commit {commit}, {platform.processor() or 'CPU'}, one process.", "",
             f"{len(rows)} of {total} plans are worse than naive. Of those, "
             f"{sum(r['risky_detours'] > 0 for r in rows)} cross a risky edge unsupported off the shortest way home, "
             f"{sum(r['ordinary_detours'] > 0 for r in rows)} make an unsupported ordinary detour (a helper's walk), "
             f"{sum(r['supported_detours'] > 0 for r in rows)} a supported crossing dearer than the shortest way, and "
             f"{sum(r['supports'] > 0 for r in rows)} support at least once. Each entry: count (extra cost over the "
             "shortest way home; supports: c' paid).", "",
             "| set | instance | nodes | agents | policy | naive | excess | unsupported risky | unsupported ordinary | "
             "supported | supports |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['set']} | {r['name']} | {r['nodes']} | {r['agents']} | {r['policy_cost']:.2f} | "
                     f"{r['naive_cost']:.2f} | {r['excess']:.2f} | {r['risky_detours']} ({r['risky_extra']:.2f}) | "
                     f"{r['ordinary_detours']} ({r['ordinary_extra']:.2f}) | "
                     f"{r['supported_detours']} ({r['supported_extra']:.2f}) | {r['supports']} "
                     f"({r['support_cost']:.2f}) |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    args = rule_arguments(__doc__.splitlines()[0], ["data/shifted/*.jsonl"]).parse_args(argv)
    try:
        policy, options, instances, sets = rule_inputs(args)
    except (UsageError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    commit = current_commit()  # the code measured, read before the run
    rows = losses(policy, instances, sets, options)
    text = markdown(rows, len(instances), rule_command("naive_losses.py", args), commit)
    print(text)
    if args.out:
        write_report(args.out, text, {"checkpoint": str(args.checkpoint), "instances": len(instances), "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
