"""Torch's intra-op thread count for small-network work on a shared CPU."""

from __future__ import annotations

import contextlib

import torch


@contextlib.contextmanager
def single_thread():
    """Run the block with one torch thread, then restore the caller's count.

    The networks here are small: extra threads cost more in synchronisation than they give, and on a
    2-core machine whose other core is busy, 2 threads made the same work 12x slower.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
