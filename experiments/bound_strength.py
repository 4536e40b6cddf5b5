"""How much a lower bound proves: the detour bound against SPEC section 7's baseline bound, per cell.

For every instance of the given files: the baseline bound, :func:`gnncoord.solvers.bounds.detour_bound` and
their ratio, with the optimum where the file's labels prove one (then also ``optimum / bound - 1``, the
share of a gap that is the bound's). Prints one Markdown row per file.

    python experiments/bound_strength.py data/bench/tcgre-bench_v1_calibration_n30_a4.jsonl.gz \\
        data/bench/tcgre-bench_v1_n50_a8.jsonl.gz
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

from gnncoord.instance import InstanceError, load_instances
from gnncoord.solvers.bounds import baseline_lower_bound, detour_bound


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+")
    args = parser.parse_args(argv)
    print("| file | instances | detour / baseline: mean [min, max] | optimum / baseline - 1 | optimum / detour - 1 "
          "| seconds per instance |")
    print("|---|---|---|---|---|---|")
    for path in args.files:
        try:
            instances = load_instances(path)
        except (InstanceError, OSError) as exc:
            print(f"error: {path}: {exc}", file=sys.stderr)
            return 2
        ratios, slack_base, slack_detour, seconds = [], [], [], []
        for inst in instances:
            base = baseline_lower_bound(inst)
            started = time.perf_counter()
            detour = detour_bound(inst)
            seconds.append(time.perf_counter() - started)
            ratios.append(detour / base if base > 0 else 1.0)
            optimum = inst.meta.get("optimal_cost")
            if optimum is not None and base > 0:
                slack_base.append(optimum / base - 1)
                slack_detour.append(optimum / detour - 1)
        proved = (f"{statistics.mean(slack_base):.4f} | {statistics.mean(slack_detour):.4f}" if slack_base
                  else "- | -")
        print(f"| {path.rsplit('/', 1)[-1]} | {len(instances)} | {statistics.mean(ratios):.4f} [{min(ratios):.4f}, "
              f"{max(ratios):.4f}] | {proved} | {statistics.median(seconds):.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
