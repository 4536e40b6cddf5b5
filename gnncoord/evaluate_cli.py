"""``evaluate.py``'s command line: checkpoint + instance files in, SPEC section 6 summary out."""

from __future__ import annotations

import glob
import json
import sys
from pathlib import Path

from .arguments import (
    Parser,
    UsageError,
    add_engine_arguments,
    int_at_least,
    interrupted,
    open_engine,
    printable,
    require_writable,
    terminate_as_interrupt,
)

REPO = Path(__file__).resolve().parent.parent
DEFAULT_CHECKPOINT = REPO / "models" / "default"
DECODES = ("greedy", "sample", "beam", "lns")
DEFAULT_DATA = REPO / "data"


def build_parser():
    parser = Parser(prog="evaluate.py", description="Evaluate a GNN policy against JSG-optimal labels.")
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT),
                        help="a .pt file or a folder with best.pt/last.pt and args.json (default: models/default)")
    parser.add_argument("--instances", "--data", dest="instances", nargs="+", default=None,
                        help="JSON / JSON Lines files, folders (their *.jsonl) or quoted glob patterns such as "
                             "'data/shifted/*.jsonl' (default: every data/*.jsonl); unlabelled ones are solved first")
    parser.add_argument("--decode", default="greedy",
                        help="greedy (the policy alone), sample (best of --samples), or beam / lns: solve --method gnn "
                             "--search beam|lns with --time-limit per instance (starts from the naive plan)")
    parser.add_argument("--decisions", choices=("all", "points"), default="all",
                        help="--decode greedy: ask the policy for every agent (default) or only for agents at decision "
                             "points (docs/decision_points.md)")
    parser.add_argument("--risky-guard", action="store_true",
                        help="--decode greedy: replace each unsupported risky crossing off the mover's shortest paths "
                             "home by its shortest-path move (decoding.guard_risky_detours; docs/decision_points.md)")
    parser.add_argument("--cut-walks", action="store_true",
                        help="--decode greedy: an agent whose walk helps nobody after some step goes home from there by "
                             "its shortest path where that lowers the plan's cost (walk_pass.cut_unpaid_walks)")
    parser.add_argument("--support-pass", action="store_true",
                        help="--decode greedy: then an agent that stays on a support node of its step's crossing "
                             "supports it where that pays (support_pass.improve_support; solve's plans pass both)")
    parser.add_argument("--time-limit", type=float, default=1.0, help="seconds per instance with --decode beam or lns")
    parser.add_argument("--samples", type=int_at_least(1), default=8, help="decodes per instance with --decode sample")
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="seed of sampled decoding")
    parser.add_argument("--out", default=None, help="folder for summary.json, table.md, results.csv and figures")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_engine_arguments(parser, default_workers=2, what="labelling and --decode beam|lns searches")
    parser.add_argument("--device", default="cpu", help="torch device of the policy: cpu, cuda[:N] or auto")
    parser.add_argument("--train-nodes", type=int_at_least(2), nargs=2, default=None, metavar=("MIN", "MAX"),
                        help="training size range to shade in the figures (default: from the checkpoint)")
    return parser


def expand_instance_args(items: list[str]) -> list[str]:
    """Files as given; a folder becomes its ``*.jsonl`` files and a pattern with ``*?[`` that names no
    file its matches (both sorted). A folder or pattern that yields nothing is a usage error."""

    files = []
    for item in items:
        if Path(item).is_dir():
            found = sorted(str(p) for p in Path(item).glob("*.jsonl"))
            if not found:
                raise UsageError(f"--instances {item}: a folder without *.jsonl files")
        elif not Path(item).exists() and any(c in item for c in "*?["):
            found = sorted(glob.glob(item))
            if not found:
                raise UsageError(f"--instances {item}: no file matches")
        else:
            found = [item]
        files += found
    return files


def load_instance_files(files: list[str], require_optimal: bool = False) -> list[tuple[str, list]]:
    """Each of ``files`` with its instances, their cost labels checked (a :class:`UsageError` naming the file and
    instance of a bad one); with ``require_optimal``, also one naming the first instance without an
    ``optimal_cost`` label (the experiment scripts that score against labels without solving first)."""
    # imported on use: each command loads only what it runs
    from .datasets import check_labels
    from .instance import InstanceError, load_instances

    out = []
    for path in files:
        try:
            loaded = load_instances(path)
            check_labels(loaded, [f"{path} instance {k + 1}" for k in range(len(loaded))])
        except InstanceError as exc:
            raise UsageError(str(exc)) from None
        unlabelled = [k + 1 for k, inst in enumerate(loaded) if inst.meta.get("optimal_cost") is None]
        if require_optimal and unlabelled:
            raise UsageError(f"{path} instance {unlabelled[0]}: no optimal_cost label (label it with gnncoord "
                             "make-eval-set, or let evaluate.py solve it first)")
        out.append((path, loaded))
    return out


def run(args) -> dict:
    if args.decode not in DECODES:
        raise UsageError(f"--decode: unknown mode {args.decode!r} ({', '.join(DECODES)})")
    if args.decisions != "all" and args.decode != "greedy":
        raise UsageError(f"--decisions: only --decode greedy takes it (got --decode {args.decode})")
    for flag, on in (("--risky-guard", args.risky_guard), ("--cut-walks", args.cut_walks),
                     ("--support-pass", args.support_pass)):
        if on and args.decode != "greedy":
            raise UsageError(f"{flag}: only --decode greedy takes it (got --decode {args.decode})")
    if args.train_nodes and args.train_nodes[0] > args.train_nodes[1]:
        raise UsageError(f"--train-nodes: MIN {args.train_nodes[0]} is above MAX {args.train_nodes[1]}")
    if not (args.time_limit > 0 and args.time_limit < float("inf")):
        raise UsageError(f"--time-limit: must be a finite number of seconds > 0, got {args.time_limit}")
    files = expand_instance_args(args.instances) if args.instances else sorted(str(p) for p in DEFAULT_DATA.glob("*.jsonl"))
    if not files:
        raise UsageError(f"--instances: none given and no {DEFAULT_DATA}/*.jsonl")
    instances, sets = [], []
    for path, loaded in load_instance_files(files):
        instances += loaded
        sets += [Path(path).stem] * len(loaded)
    if args.out:
        require_writable(args.out, "--out", folder=True)

    # imported on use: torch loads only on learned paths
    from .evaluation import ensure_labels, evaluate_policy, write_report
    from .policy.checkpoint import CheckpointError, load_checkpoint
    from .policy.device import DeviceError, resolve_device

    try:
        policy, data = load_checkpoint(args.checkpoint, str(resolve_device(args.device)))
    except (CheckpointError, DeviceError) as exc:
        raise UsageError(str(exc)) from None
    with open_engine(args) as engine:
        instances = ensure_labels(instances, engine)
        summary, rows = evaluate_policy(policy, instances, decode=args.decode, samples=args.samples, seed=args.seed,
                                        sets=sets, checkpoint=args.checkpoint, time_limit=args.time_limit,
                                        engine=engine, decisions=args.decisions, risky_guard=args.risky_guard,
                                        cut_walks=args.cut_walks, support_pass=args.support_pass)
    summary["checkpoint"] = str(args.checkpoint)
    summary["instance_files"] = files
    if args.out:
        train = args.train_nodes or (data["args"]["min_nodes"], data["args"]["max_nodes"])
        try:
            write_report(args.out, summary, rows, instances, train_range=tuple(train))
        except OSError as exc:
            raise UsageError(f"--out {args.out}: cannot write ({exc.strerror})") from None
    return summary


@terminate_as_interrupt()
def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        summary = run(args)
    except UsageError as exc:
        print(f"error: {printable(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return interrupted()
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        # imported on use: torch loads only on learned paths
        from .evaluation import markdown_table

        print(markdown_table(summary), end="")
    return 0
