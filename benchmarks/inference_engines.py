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

from gnncoord.evaluation import evaluate_policy  # noqa: E402
from gnncoord.instance import load_instances  # noqa: E402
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


def at_scale(torch_policy, numpy_policy, cells: list[str], per_cell: int) -> list[dict]:
    """Greedy decodes with ``--decisions points`` of the first ``per_cell`` suite instances of each cell."""
    rows = []
    for cell in cells:
        nodes, agents = cell.split("x")
        for k, inst in enumerate(load_instances(ROOT / f"data/bench/tcgre-bench_v1_n{nodes}_a{agents}.jsonl.gz")[:per_cell]):
            row = {"cell": cell, "index": k}
            for name, policy in (("torch", torch_policy), ("numpy", numpy_policy)):
                started = time.perf_counter()
                outcome = run_policy(policy, [inst], decisions="points")[0]
                row[name] = (time.perf_counter() - started, outcome.plan, len(outcome.plan))
            rows.append(row)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="start-up runs per command (median reported)")
    parser.add_argument("--checkpoint", default=str(ROOT / "models" / "default"))
    parser.add_argument("--cells", nargs="*", default=["1000x64", "2000x128"], help="suite cells timed at scale")
    parser.add_argument("--per-cell", type=int, default=4, help="suite instances per cell timed at scale")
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
    for pattern in ("data/n*.jsonl", "data/shifted/*.jsonl"):
        found = agreement(torch_policy, numpy_policy, pattern)
        t, n = found["torch"], found["numpy"]
        lines.append(f"| `{pattern}` | {found['instances']} | {found['differ']} | {t['optimality']:.4f} / "
                     f"{n['optimality']:.4f} | {t['worse']:.1%} / {n['worse']:.1%} | {t['seconds']:.1f} s / "
                     f"{n['seconds']:.1f} s |")

    lines += ["", "### Complete greedy plans at scale (`--decisions points`, no time limit)", "",
              "| cell | instance | steps | same plan | torch | numpy | numpy / torch |", "|---|---|---|---|---|---|---|"]
    for row in at_scale(torch_policy, numpy_policy, args.cells, args.per_cell):
        (tt, tplan, steps), (nt, nplan, _) = row["torch"], row["numpy"]
        lines.append(f"| {row['cell']} | {row['index']} | {steps} | {'yes' if tplan == nplan else 'no'} | "
                     f"{tt:.2f} s | {nt:.2f} s | {nt / tt:.2f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
