"""Keep freed memory in the process, so that tensors freed and reallocated every step reuse their pages."""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

#: glibc's ``mallopt`` parameters (``malloc.h``).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
#: Allocations up to this size come from the heap, not from their own ``mmap`` (the largest threshold that
#: ``mallopt(3)`` documents on 64-bit systems, ``DEFAULT_MMAP_THRESHOLD_MAX``).
HEAP_ALLOCATION_LIMIT = 32 * 2**20
#: Free memory at the heap's top is returned to the system only beyond this (about 2 GiB, the largest C int).
TRIM_LIMIT = 2**31 - 1

_kept = None


def keep_freed_memory() -> bool:
    """Tell glibc's allocator to keep freed memory for reuse instead of returning it to the system (once per
    process); True when it is in effect (glibc only; elsewhere a no-op returning False).

    PPO's minibatches free and reallocate tensors of 10-30 MB at every layer (messages over every edge row).
    By default glibc serves those with ``mmap`` or gives the heap's free top back, so each reallocation
    faults its pages in again: 3.7 times the page faults of a kept heap in quick-preset updates
    (``docs/learning_from_search.md``, section 3). The cost is that a process keeps its peak heap.
    """
    global _kept
    if _kept is not None:
        return _kept
    _kept = False
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _kept = bool(mallopt(M_MMAP_THRESHOLD, HEAP_ALLOCATION_LIMIT)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_LIMIT))
    return _kept
