"""PPO training throughput of two checkouts, measured in alternating rounds on one machine.

Each round runs ``benchmarks/policy_speed.py --sps`` (quick preset at each ``--threads`` count, and each
``--cells`` size) once in each checkout, in alternating order (base first in odd rounds), so a machine whose
speed drifts during the run (a shared host) moves both alike. It prints, per measure, both medians and the
median of the per-round ratios new / base with their range: the ratio is the result, the absolute rates
are the machine's at that hour.

    git worktree add /tmp/base <commit>
    python benchmarks/training_speed_ab.py --base /tmp/base --new . --rounds 5 --out docs/results/training_speed_ab.md
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))

from table1 import current_commit  # noqa: E402

from gnncoord.files import write_report  # noqa: E402


def rates(tree: Path, iterations: int, threads: str, cells: str) -> dict[str, float]:
    """One ``policy_speed.py --sps`` run in ``tree``: env steps/s per measure (``quick, T threads`` / ``AxN``)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "speed.md"
        command = [sys.executable, "benchmarks/policy_speed.py", "--cells", "", "--sps", "--sps-iterations",
                   str(iterations), "--sps-threads", threads, "--sps-cells", cells, "--out", str(out)]
        done = subprocess.run(command, cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)},
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{tree}: policy_speed.py exited {done.returncode}: {done.stderr.strip()[-400:]}")
        data = json.loads(out.with_suffix(".json").read_text())
    found = {f"quick, {t} thread{'s' if int(t) > 1 else ''}": by_workers["1"]
             for t, by_workers in data["sps"].items()}
    found.update({cell: by_workers["1"] for cell, by_workers in data["sized_sps"].items()})
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="checkout of the baseline commit")
    parser.add_argument("--new", required=True, help="checkout of the commit measured against it")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=8, help="timed PPO iterations per measure and run")
    parser.add_argument("--threads", default="1,2", help="N,...: torch threads for the quick preset")
    parser.add_argument("--cells", default="16x100", help="AGENTSxNODES,...: also these sizes (1 thread)")
    parser.add_argument("--out", default="", help="write the markdown table here (and JSON beside it)")
    args = parser.parse_args(argv)
    trees = {"base": Path(args.base).resolve(), "new": Path(args.new).resolve()}
    for name, tree in trees.items():
        if not (tree / "benchmarks" / "policy_speed.py").is_file():
            print(f"error: --{name} {tree}: not a gnncoord checkout (no benchmarks/policy_speed.py)", file=sys.stderr)
            return 2
    if args.rounds < 1 or args.iterations < 1:
        print("error: --rounds and --iterations must be >= 1", file=sys.stderr)
        return 2
    runs: dict[str, list[dict[str, float]]] = {"base": [], "new": []}
    for round_ in range(args.rounds):
        for name in ("base", "new") if round_ % 2 == 0 else ("new", "base"):
            try:
                runs[name].append(rates(trees[name], args.iterations, args.threads, args.cells))
            except (RuntimeError, OSError, ValueError, KeyError) as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            print(f"round {round_ + 1} {name}: " + ", ".join(f"{k} {v:,.0f}" for k, v in runs[name][-1].items()),
                  file=sys.stderr, flush=True)
    labels = {name: current_commit(tree) for name, tree in trees.items()}
    lines = [f"Training throughput, {labels['new']} against {labels['base']}: {platform.machine()}, Python "
             f"{platform.python_version()}, {args.rounds} alternating rounds of {args.iterations} PPO iterations "
             f"per measure (env steps/s on the run's own training clock).", "",
             "| measure | base median | new median | new / base, median of rounds | range |", "|---|---|---|---|---|"]
    table = {}
    for measure in runs["base"][0]:
        base = [r[measure] for r in runs["base"]]
        new = [r[measure] for r in runs["new"]]
        ratios = [n / b for n, b in zip(new, base)]
        table[measure] = {"base": base, "new": new, "ratios": ratios}
        lines.append(f"| {measure} | {statistics.median(base):,.0f} | {statistics.median(new):,.0f} | "
                     f"{statistics.median(ratios):.2f} x | {min(ratios):.2f}-{max(ratios):.2f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        write_report(args.out, text, {"labels": labels, "rounds": args.rounds, "runs": table})
    return 0


if __name__ == "__main__":
    sys.exit(main())
