"""Shared fixtures: small hand-made instances."""

import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs the same examples every time (a red run must be reproducible); local runs keep exploring.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

sys.path.insert(0, str(Path(__file__).parent))

from gnncoord import Instance  # noqa: E402


@pytest.fixture(autouse=True)
def keep_the_interrupt_handler():
    """Restore SIGINT's handler after every test: a command run in-process that handles Ctrl-C ignores later
    interrupts for the rest of its process (``arguments.interrupted``), and a subprocess started by a later
    test would inherit the ignored signal, so Ctrl-C would no longer reach it (a flaky Ctrl-C test)."""
    import signal

    before = signal.getsignal(signal.SIGINT)
    yield
    signal.signal(signal.SIGINT, before)


@pytest.fixture
def collector_off_the_old_heap():
    """For a test that times a solve against its limit: collect once, then keep the garbage collector off the
    objects earlier tests left. A full collection of a long session's heap (torch included) can take longer than
    the 5% + 50 ms a limit allows (SPEC section 7), and that pause is the session's, not the method's."""
    import gc

    gc.collect()
    gc.freeze()
    yield
    gc.unfreeze()


@pytest.fixture
def deliverable_ctrl_c():
    """Let SIGINT reach the subprocesses a test starts: a test run launched as a background job of a shell
    without job control inherits SIGINT ignored, and a Python started with it ignored never raises
    KeyboardInterrupt. A handler (unlike SIG_IGN) does not survive exec, so children start with the default."""
    import signal

    signal.signal(signal.SIGINT, signal.default_int_handler)


def make(num_nodes, edges, risky=(), support_cost=0.0, starts=(0, 0), goals=None, name="test"):
    """Build an instance from ``(u, v, cost)`` edges and ``(u, v, reduced, support_nodes)`` risky edges."""
    return Instance.from_dict({
        "num_nodes": num_nodes,
        "edges": [{"u": u, "v": v, "cost": c} for u, v, c in edges],
        "risky_edges": [{"u": u, "v": v, "reduced_cost": r, "support_nodes": list(z)} for u, v, r, z in risky],
        "support_cost": support_cost,
        "starts": list(starts),
        "goals": list(goals if goals is not None else [num_nodes - 1] * len(starts)),
        "name": name,
    })


def scaled(inst, factor):
    """``inst`` with every cost (nominal, reduced, support) multiplied by ``factor``."""
    d = inst.to_dict()
    for e in d["edges"]:
        e["cost"] *= factor
    for r in d["risky_edges"]:
        r["reduced_cost"] *= factor
    d["support_cost"] *= factor
    return Instance.from_dict(d)


@pytest.fixture
def path4():
    """0 - 1 = 2 - 3 with {1, 2} risky (2.0, 0.5 supported), support from 1 and 0."""
    return make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.5, (1, 0))])
