"""Where the greedy policy's plans fall short of the optimum: who coordinates, by team size and density.

Decodes ``--checkpoint`` greedily on labelled instance files under a decode rule of ``decode_rules.py`` (the same
plans as ``evaluate.py`` with those flags), replays every plan that is not optimal beside the label's
``optimal_plan``, and sorts it by whether each coordinates (has a supported risky crossing) and how it compares
with the naive plan. Per kind: plans, and the share of the set's mean gap (``1 - optimality``) they hold. Then
the same by team size and density. An instance without an ``optimal_plan`` counts as "optimum unknown".

    python experiments/optimum_gaps.py --instances 'data/n*_a*.jsonl' --rule cut+support --out docs/results/optimum_gaps.md
"""

from __future__ import annotations

import platform
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from decode_rules import rule_arguments, rule_command, rule_inputs  # noqa: E402
from table1 import current_commit  # noqa: E402

from gnncoord.arguments import UsageError  # noqa: E402
from gnncoord.dynamics import replay  # noqa: E402
from gnncoord.evaluation import evaluate_policy  # noqa: E402
from gnncoord.files import write_report  # noqa: E402

#: Optimality below this counts as short of the optimum.
OPTIMAL_SLACK = 1e-9


def kind_of(inst, row) -> str:
    """``policy <coordinates|alone> / optimum <coordinates|alone|unknown>``, with ``(= naive)`` or ``(worse than
    naive)`` where the plan is no better than naive."""
    policy = "coordinates" if replay(inst, row["plan"]).cc else "alone"
    optimal_plan = inst.meta.get("optimal_plan")
    optimum = "unknown" if optimal_plan is None else ("coordinates" if replay(inst, optimal_plan).cc else "alone")
    naive = ""
    if row["worse_than_naive"]:
        naive = " (worse than naive)"
    elif abs(row["policy_cost"] - row["naive_cost"]) <= 1e-9 * max(1.0, row["naive_cost"]):
        naive = " (= naive)"
    return f"policy {policy} / optimum {optimum}{naive}"


def gaps(policy, instances, options: dict | None = None) -> tuple[list[dict], list[dict]]:
    """Rows by kind and rows by (agents, density): plans, plans short of the optimum, share of the mean gap."""
    _, rows = evaluate_policy(policy, instances, **(options or {}))
    total = len(rows)
    kinds: dict[str, list[float]] = defaultdict(list)
    groups: dict[tuple, list[float]] = defaultdict(list)
    for inst, row in zip(instances, rows):
        gap = 1.0 - row["optimality"]
        groups[(row["agents"], row["density"] or "-")].append(gap)
        if gap > OPTIMAL_SLACK:
            kinds[kind_of(inst, row)].append(gap)
    by_kind = [{"kind": k, "plans": len(g), "gap_share": sum(g) / total} for k, g in kinds.items()]
    by_group = [{"agents": a, "density": d, "plans": len(g), "short": sum(x > OPTIMAL_SLACK for x in g),
                 "optimality": 1.0 - sum(g) / len(g), "gap_share": sum(g) / total} for (a, d), g in groups.items()]
    return (sorted(by_kind, key=lambda r: -r["gap_share"]),
            sorted(by_group, key=lambda r: (r["agents"], r["density"])))


def markdown(by_kind: list[dict], by_group: list[dict], total: int, command: str, commit: str) -> str:
    gap = sum(r["gap_share"] for r in by_kind)
    lines = ["# Where the greedy policy falls short of the optimum", "",
             f"`{command}` at commit {commit}, {platform.processor() or 'CPU'}, one process.", "",
             f"{total} plans, mean optimality {1 - gap:.4f}; {sum(r['plans'] for r in by_kind)} short of the optimum. "
             "A plan coordinates when it holds a supported risky crossing.", "",
             "| kind | plans | share of the mean gap |", "|---|---|---|"]
    lines += [f"| {r['kind']} | {r['plans']} | {r['gap_share']:.4f} |" for r in by_kind]
    lines += ["", "| agents | density | plans | short of the optimum | optimality | share of the mean gap |",
              "|---|---|---|---|---|---|"]
    lines += [f"| {r['agents']} | {r['density']} | {r['plans']} | {r['short']} | {r['optimality']:.4f} | "
              f"{r['gap_share']:.4f} |" for r in by_group]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    args = rule_arguments(__doc__.splitlines()[0], ["data/n*_a*.jsonl"]).parse_args(argv)
    try:
        policy, options, instances, _ = rule_inputs(args)
    except (UsageError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    commit = current_commit()
    by_kind, by_group = gaps(policy, instances, options)
    text = markdown(by_kind, by_group, len(instances), rule_command("optimum_gaps.py", args), commit)
    print(text)
    if args.out:
        write_report(args.out, text, {"checkpoint": str(args.checkpoint), "instances": len(instances),
                                      "by_kind": by_kind, "by_group": by_group})
    return 0


if __name__ == "__main__":
    sys.exit(main())
