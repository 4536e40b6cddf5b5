"""keep_freed_memory: freed memory is reused instead of faulted in again (glibc only)."""

import ctypes.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Allocate and free arrays of 1-20 MB (the sizes of a PPO minibatch's edge tensors), then print the page faults.
CHURN = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from gnncoord.allocator import keep_freed_memory
    assert keep_freed_memory() and keep_freed_memory()  # in effect, and still reported so on a second call
start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(30):
    parts = [np.ones(int(size * 2**20) // 8) for size in (13, 5, 20, 13, 1, 3)]
    del parts[1], parts[3]
    more = [np.ones(int(size * 2**20) // 8) for size in (2, 17)]
    del parts, more
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start)
"""


def page_faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", CHURN, mode], cwd=ROOT, capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux") or "libc" not in (ctypes.util.find_library("c") or ""),
                    reason="glibc's mallopt")
def test_kept_memory_is_reused_instead_of_faulted_in_again():
    """Without it, glibc gives the freed blocks back and every round faults ~90 MB of pages in again."""
    default, kept = page_faults("default"), page_faults("keep")
    assert kept * 5 < default, (kept, default)
