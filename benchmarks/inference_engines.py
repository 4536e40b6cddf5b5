"""The greedy policy in torch and in numpy: `solve --method gnn` start-up end to end, the plans on the
labelled sets, and decode time at scale, each engine beside the other in one run.

    python benchmarks/inference_engines.py --repeats 3 --out docs/results/inference_engines.md

Start-up is the wall time of the whole command (`/usr/bin/time`-like, from a fresh interpreter) on one
small instance, median of ``--repeats``; `naive` beside it is the floor of the package's own imports.
"""

from __future__ import annotations

import argparse
import glob
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from gnncoord.bench_suite import SUITE_FAMILIES  # noqa: E402
from gnncoord.evaluation import evaluate_policy  # noqa: E402
from gnncoord.families import generate_family  # noqa: E402
from gnncoord.instance import Instance, load_instances  # noqa: E402
from gnncoord.methods import solve  # noqa: E402
from gnncoord.policy.checkpoint import load_checkpoint  # noqa: E402
from gnncoord.policy.decoding import run_policy  # noqa: E402
from gnncoord.policy.numpy_policy import NumpyPolicy  # noqa: E402


def start_up(path: Path, repeats: int) -> list[tuple[str, float, float]]:
    """``(command, median seconds, max seconds)`` of the command from a fresh interpreter."""
    rows = []
    commands = (("naive", ["--method", "naive"]), ("gnn, --inference torch", ["--method", "gnn", "--inference", "torch"]),
                ("gnn, --inference numpy (the default here)", ["--method", "gnn"]))
    for label, extra in commands:
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            subprocess.run([sys.executable, "-m", "gnncoord", "solve", str(path), *extra], check=True, cwd=ROOT,
                           capture_output=True)
            times.append(time.perf_counter() - started)
        rows.append((label, statistics.median(times), max(times)))
    return rows


def agreement(torch_policy, numpy_policy, pattern: str) -> dict:
    """Both engines' greedy decodes of every instance of ``pattern``: plans that differ, optimality, time."""
    instances = [inst for path in sorted(glob.glob(str(ROOT / pattern))) for inst in load_instances(path)]
    out = {"instances": len(instances)}
    plans = {}
    for name, policy in (("torch", torch_policy), ("numpy", numpy_policy)):
        started = time.perf_counter()
        summary, rows = evaluate_policy(policy, instances)
        out[name] = {"optimality": summary["mean_optimality"], "worse": summary["worse_than_naive_rate"],
                     "seconds": time.perf_counter() - started}
        plans[name] = [r["plan"] for r in rows]
    out["differ"] = sum(a != b for a, b in zip(plans["torch"], plans["numpy"]))
    return out


def scale_instances(cells: list[str], per_cell: int, unseen: int, unseen_seed: int) -> list[tuple[str, str, object]]:
    """``(cell, label, instance)``: the first ``per_cell`` suite instances of each cell, then ``unseen`` drawn as
    the suite draws them (its families in turn) from seeds ``(unseen_seed, nodes, agents, index)``."""
    out = []
    for cell in cells:
        nodes, agents = (int(x) for x in cell.split("x"))
        suite = load_instances(ROOT / f"data/bench/tcgre-bench_v1_n{nodes}_a{agents}.jsonl.gz")[:per_cell]
        out += [(cell, f"suite {k} ({inst.name.split('-')[0]})", inst) for k, inst in enumerate(suite)]
        kinds = list(SUITE_FAMILIES)
        for k in range(unseen):
            family, options = SUITE_FAMILIES[kinds[k % len(kinds)]]
            inst = generate_family(family, nodes, agents, np.random.default_rng([unseen_seed, nodes, agents, k]),
                                   **options)
            out.append((cell, f"unseen {k} ({kinds[k % len(kinds)]})", inst))
    return out


def at_scale(torch_policy, numpy_policy, instances, repeats: int, rival_limit: float) -> list[dict]:
    """Greedy decodes with ``--decisions points``: numpy timed ``repeats`` times (median), torch once, each on a
    fresh copy of the instance (its distance tables built inside the time, as ``solve`` builds them); the naive
    plan and ``alns`` at ``rival_limit`` seconds (the best known plan) beside them."""
    rows = []
    for cell, label, inst in instances:
        row = {"cell": cell, "label": label}
        times = []
        for _ in range(repeats):
            fresh = Instance.from_dict(inst.to_dict())  # a new object: no distance tables or embeddings kept from before
            started = time.perf_counter()
            outcome = run_policy(numpy_policy, [fresh], decisions="points")[0]
            times.append(time.perf_counter() - started)
        row["numpy"] = (statistics.median(times), max(times), outcome)
        fresh = Instance.from_dict(inst.to_dict())
        started = time.perf_counter()
        torch_outcome = run_policy(torch_policy, [fresh], decisions="points")[0]
        row["torch"] = (time.perf_counter() - started, torch_outcome)
        row["naive"] = solve(inst, "naive")
        row["rival"] = solve(inst, "alns", time_limit=rival_limit, seed=0) if rival_limit > 0 else None
        rows.append(row)
        print(cell, label, f"{row['numpy'][0]:.2f} s", flush=True)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="start-up runs per command (median reported)")
    parser.add_argument("--checkpoint", default=str(ROOT / "models" / "default"))
    parser.add_argument("--cells", nargs="*", default=["1000x64", "2000x128"], help="suite cells timed at scale")
    parser.add_argument("--per-cell", type=int, default=8, help="suite instances per cell timed at scale")
    parser.add_argument("--unseen", type=int, default=4, help="instances per cell drawn from other seeds")
    parser.add_argument("--unseen-seed", type=int, default=91_000, help="seed base of the unseen instances")
    parser.add_argument("--scale-repeats", type=int, default=3, help="numpy decodes per instance (median)")
    parser.add_argument("--rival-limit", type=float, default=10.0,
                        help="seconds of alns for the best known plan (0: none)")
    parser.add_argument("--skip-labelled", action="store_true", help="leave out the labelled sets' agreement")
    parser.add_argument("--out", default=None, help="also write the tables to this markdown file")
    args = parser.parse_args(argv)

    torch_policy, _ = load_checkpoint(args.checkpoint)
    numpy_policy = NumpyPolicy.from_checkpoint(args.checkpoint)
    lines = [f"Machine: {platform.processor() or platform.machine()}, {platform.python_version()}; command: "
             f"`python benchmarks/inference_engines.py {' '.join(argv if argv is not None else sys.argv[1:])}`.", ""]

    first = load_instances(ROOT / "data/bench/tcgre-bench_v1_calibration_n30_a4.jsonl.gz")[0]
    with tempfile.TemporaryDirectory() as tmp:
        small = Path(tmp) / "small.json"
        small.write_text(json.dumps(first.to_dict()))
        rows = start_up(small, args.repeats)
    lines += [f"### Start-up: `solve FILE ...` end to end, one instance ({first.num_nodes} nodes x "
              f"{first.num_agents} agents), median of {args.repeats}", "",
              "| command | median | max |", "|---|---|---|"]
    lines += [f"| {label} | {median:.2f} s | {worst:.2f} s |" for label, median, worst in rows]

    lines += ["", "### Greedy plans of the labelled sets (the policy alone)", "",
              "| set | instances | plans that differ | optimality torch / numpy | worse than naive torch / numpy "
              "| decode time torch / numpy |", "|---|---|---|---|---|---|"]
    for pattern in () if args.skip_labelled else ("data/n*.jsonl", "data/shifted/*.jsonl"):
        found = agreement(torch_policy, numpy_policy, pattern)
        t, n = found["torch"], found["numpy"]
        lines.append(f"| `{pattern}` | {found['instances']} | {found['differ']} | {t['optimality']:.4f} / "
                     f"{n['optimality']:.4f} | {t['worse']:.1%} / {n['worse']:.1%} | {t['seconds']:.1f} s / "
                     f"{n['seconds']:.1f} s |")

    lines += ["", "### Complete greedy plans at scale (`--decisions points`, no time limit)", "",
              f"numpy: median and max of {args.scale_repeats} decodes; torch: one. Best known: `alns` at "
              f"{args.rival_limit:g} s, seed 0.", "",
              "| cell | instance | numpy median (max) | torch | same plan | steps | naive steps | cost / naive | "
              "best known steps | steps / best known | cost / best known |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in at_scale(torch_policy, numpy_policy, scale_instances(args.cells, args.per_cell, args.unseen,
                                                                    args.unseen_seed),
                        args.scale_repeats, args.rival_limit):
        (nt, worst, out), (tt, tout), naive, rival = row["numpy"], row["torch"], row["naive"], row["rival"]
        cost = out.cost if out.reached else float("nan")
        if rival is None:
            best = "- | - | - |"
        else:
            best = f"{rival.steps} | {len(out.plan) / max(rival.steps, 1):.2f} | {cost / rival.cost:.4f} |"
        lines.append(f"| {row['cell']} | {row['label']} | {nt:.2f} s ({worst:.2f}) | {tt:.2f} s | "
                     f"{'yes' if tout.plan == out.plan else 'no'} | {len(out.plan)} | {naive.steps} | "
                     f"{cost / naive.cost:.4f} | {best}")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
