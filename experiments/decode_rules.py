"""Greedy decodes under several decode rules, each paired instance by instance with the first, on labelled sets.

A rule is ``plain`` or names joined by ``+``: ``guard`` (``evaluate.py --risky-guard``,
``decoding.guard_risky_detours``), ``cut`` (``evaluate.py --cut-walks``, ``walk_pass.cut_unpaid_walks``) and
``support`` (``evaluate.py --support-pass``, ``support_pass.improve_support``, after the cut). Each
``--set NAME=PATTERN`` is decoded once per rule in this process by ``evaluate_policy``. Per set and rule: mean
optimality, the mean paired difference from the first rule with its 95% bootstrap interval, the share worse than
naive, success, better / equal / worse counts by cost against the first rule, and the mean decode time.

    python experiments/decode_rules.py --rules plain guard cut guard+cut --out docs/results/decode_rules.md
"""

from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table1 import current_commit  # noqa: E402

from gnncoord.arguments import UsageError  # noqa: E402
from gnncoord.evaluate_cli import expand_instance_args, load_instance_files  # noqa: E402
from gnncoord.evaluation import evaluate_policy  # noqa: E402
from gnncoord.files import write_report  # noqa: E402
from gnncoord.stats import bootstrap_mean  # noqa: E402

DEFAULT_SETS = ["data/=data/n*_a*.jsonl", "data/shifted/=data/shifted/*.jsonl"]
DEFAULT_RULES = ["plain", "guard", "cut", "guard+cut"]
#: Each rule part and the evaluate_policy option it turns on.
RULE_PARTS = {"guard": "risky_guard", "cut": "cut_walks", "support": "support_pass"}
#: Bootstrap resamples of the mean paired difference.
RESAMPLES = 5000


def rule_options(rule: str) -> dict:
    """``evaluate_policy``'s keyword options for ``rule`` (``plain``, or parts of :data:`RULE_PARTS` joined by +)."""
    if rule == "plain":
        return {}
    parts = rule.split("+")
    unknown = [p for p in parts if p not in RULE_PARTS]
    if unknown or len(set(parts)) != len(parts):
        raise UsageError(f"--rules: {rule!r} is not plain or a +-joined set of {', '.join(RULE_PARTS)}")
    return {RULE_PARTS[p]: True for p in parts}


def rule_arguments(description: str, default_instances: list[str]) -> argparse.ArgumentParser:
    """The flags of a script that decodes one rule on labelled files (``naive_losses.py``, ``optimum_gaps.py``)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--checkpoint", default="models/default")
    parser.add_argument("--instances", nargs="+", default=default_instances,
                        help="labelled instance files, folders or patterns")
    parser.add_argument("--rule", default="plain", help="decode rule, as in decode_rules.py (default plain)")
    parser.add_argument("--out", type=Path, default=None, help="markdown table (its JSON beside it)")
    return parser


def rule_inputs(args) -> tuple[object, dict, list, list[str]]:
    """``(policy, options, instances, sets)`` for :func:`rule_arguments`' flags, every instance named by its file's
    stem; ``UsageError`` / ``ValueError`` / ``OSError`` on bad input, before torch loads."""
    options = rule_options(args.rule)
    instances, sets = [], []
    for path, loaded in load_instance_files(expand_instance_args(args.instances), require_optimal=True):
        instances += loaded
        sets += [Path(path).stem] * len(loaded)
    from gnncoord.policy.solver import load_policy  # imported on use: torch loads only after the input checks

    return load_policy(args.checkpoint), options, instances, sets


def rule_command(script: str, args) -> str:
    """The command line of a :func:`rule_arguments` run, for its page."""
    return f"python experiments/{script} " + " ".join(
        ["--checkpoint", str(args.checkpoint), "--instances", *args.instances,
         *(["--rule", args.rule] if args.rule != "plain" else [])])


def paired_row(name: str, rule: str, base: list[dict], rows: list[dict], seed: int = 0) -> dict:
    a = np.array([r["optimality"] for r in base])
    b = np.array([r["optimality"] for r in rows])
    diff = bootstrap_mean(b - a, resamples=RESAMPLES, seed=seed)
    cost_a = np.array([r["policy_cost"] if r["reached"] else np.inf for r in base])
    cost_b = np.array([r["policy_cost"] if r["reached"] else np.inf for r in rows])
    equal = (cost_a == cost_b) | (np.abs(cost_a - cost_b) <= 1e-9)
    return {"set": name, "rule": rule, "instances": len(a), "optimality": float(b.mean()),
            "difference": diff.estimate, "low": diff.low, "high": diff.high,
            "worse_than_naive": float(np.mean([r["worse_than_naive"] for r in rows])),
            "worse_than_naive_count": int(np.sum([r["worse_than_naive"] for r in rows])),
            "success": float(np.mean([r["reached"] for r in rows])),
            "better": int((~equal & (cost_b < cost_a)).sum()), "equal": int(equal.sum()),
            "worse": int((~equal & (cost_b > cost_a)).sum()),
            "time_ms": 1000 * float(np.mean([r["policy_time_s"] for r in rows]))}


def markdown(rows: list[dict], rules: list[str], command: str, commit: str) -> str:
    base = rules[0]
    lines = ["# Greedy decodes under decode rules, paired with `" + base + "`", "",
             f"`{command}` at commit {commit}, {platform.processor() or 'CPU'}, one process; paired by "
             f"instance, 95% bootstrap interval of the mean difference from `{base}` ({RESAMPLES} resamples).", "",
             f"| set | instances | rule | optimality | difference from `{base}` [95% CI] | worse than naive | "
             f"success | better / equal / worse than `{base}` | ms per instance |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        paired = "" if r["rule"] == base else f"{r['difference']:+.4f} [{r['low']:+.4f}, {r['high']:+.4f}]"
        counts = "" if r["rule"] == base else f"{r['better']} / {r['equal']} / {r['worse']}"
        lines.append(f"| {r['set']} | {r['instances']} | {r['rule']} | {r['optimality']:.4f} | {paired} | "
                     f"{r['worse_than_naive']:.2%} ({r['worse_than_naive_count']}) | {r['success']:.1%} | {counts} | "
                     f"{r['time_ms']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="models/default")
    parser.add_argument("--set", dest="sets", action="append", default=None, metavar="NAME=PATTERN",
                        help=f"a labelled set: its name and its files or pattern (repeatable; default {DEFAULT_SETS})")
    parser.add_argument("--rules", nargs="+", default=DEFAULT_RULES,
                        help=f"decode rules, the first is the baseline (default {' '.join(DEFAULT_RULES)})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    parser.add_argument("--out", type=Path, default=None, help="markdown table (its JSON beside it)")
    args = parser.parse_args(argv)
    specs = args.sets or DEFAULT_SETS
    try:
        options = {rule: rule_options(rule) for rule in args.rules}
        if len(options) != len(args.rules):
            raise UsageError(f"--rules: a rule is named twice in {' '.join(args.rules)}")
        sets = []
        for spec in specs:
            name, sep, pattern = spec.partition("=")
            if not sep or not name or not pattern:
                raise UsageError(f"--set {spec!r}: expected NAME=PATTERN")
            files = load_instance_files(expand_instance_args([pattern]), require_optimal=True)
            instances = [inst for _, loaded in files for inst in loaded]
            sets.append((name, instances))
        from gnncoord.policy.solver import load_policy  # imported on use: torch loads only after the input checks

        policy = load_policy(args.checkpoint)
    except (UsageError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    commit = current_commit()  # the code measured, read before another run can rewrite a tracked page
    rows = []
    for name, instances in sets:
        decoded = {rule: evaluate_policy(policy, instances, **opts)[1] for rule, opts in options.items()}
        base = decoded[args.rules[0]]
        for rule in args.rules:
            rows.append(paired_row(name, rule, base, decoded[rule], args.seed))
            print(name, rule, {k: v for k, v in rows[-1].items() if k not in ("set", "rule")}, flush=True)
    command = "python experiments/decode_rules.py " + " ".join(
        ["--checkpoint", str(args.checkpoint), *[f"--set '{spec}'" for spec in specs], "--rules", *args.rules])
    text = markdown(rows, args.rules, command, commit)
    print(text)
    if args.out:
        write_report(args.out, text, {"checkpoint": str(args.checkpoint), "rules": args.rules, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
