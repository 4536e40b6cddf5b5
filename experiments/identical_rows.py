"""How many result rows of two benchmark runs are identical apart from their timing fields (work budgets repeat exactly).

    python experiments/identical_rows.py docs/results/A.jsonl docs/results/B.jsonl

Rows are matched by (source, position, method, budget); a row is identical when every field but
:data:`gnncoord.benchmarking.TIMING_FIELDS` agrees. Prints the counts and the first differences.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from gnncoord.benchmarking import TIMING_FIELDS, run_key


def read(path: Path) -> dict[tuple, dict]:
    rows = {}
    for line in path.read_text().splitlines():
        r = json.loads(line)
        rows[run_key(r["source"], r["position"], r["method"], r["budget"])] = {
            k: v for k, v in r.items() if k not in TIMING_FIELDS}
    return rows


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("error: give two rows files (NAME.jsonl of experiments/bench.py)", file=sys.stderr)
        return 2
    try:
        a, b = (read(Path(p)) for p in argv)
    except (OSError, json.JSONDecodeError, KeyError) as exc:
        print(f"error: cannot read the rows files ({exc})", file=sys.stderr)
        return 2
    common = sorted(set(a) & set(b))
    same = [k for k in common if a[k] == b[k]]
    print(f"{len(same)} of {len(common)} matched rows identical apart from timing fields "
          f"({len(a) - len(common)} only in {argv[0]}, {len(b) - len(common)} only in {argv[1]})")
    for k in [k for k in common if a[k] != b[k]][:5]:
        fields = sorted(f for f in a[k] if a[k][f] != b[k].get(f))
        print(f"  differs: {k}: {', '.join(fields)}")
    return 0 if len(same) == len(common) else 1


if __name__ == "__main__":
    sys.exit(main())
