"""One engine for jobs made of independent tasks: in this process, local processes or a Ray cluster.

Every job of many independent instances (labelling, evaluation searches, experiment grids; SPEC
section 8) maps a module-level function over picklable items through an :class:`Executor`:

- :class:`SerialExecutor`: in this process (``--workers 1``);
- :class:`ProcessExecutor`: ``--workers K`` local processes (the default);
- :class:`RayExecutor`: ``--ray ADDRESS`` (a running cluster) or ``--ray local`` (a Ray instance
  started here, ``--workers`` CPUs).

``imap`` yields results **in input order**, whichever task finishes first, so a job writes the same
files with the same lines whichever engine ran it; a progress bar counts finished tasks. A task
whose worker process dies (killed, out of memory, a crashed node) is re-run, up to ``max_retries``
times; an exception raised by the task itself is a bug or bad input and is raised at once, never
retried. On Ctrl-C, queued tasks are cancelled and the engine is shut down before the interrupt
propagates, so callers (whose writes are atomic) leave no partial output; a worker whose parent was
killed outright exits too.
"""

from __future__ import annotations

import contextlib
import heapq
import os
import platform
import signal
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

#: Re-runs of a task whose worker died, before the job fails.
MAX_RETRIES = 3
#: Seconds to wait for a TCP connection to a ``--ray host:port`` address before calling it unreachable.
CONNECT_TIMEOUT_S = 5.0
#: Seconds every node of a cluster gets to answer the version probe (a cold node starts a worker first).
PROBE_TIMEOUT_S = 120.0


class ExecutorError(Exception):
    """The engine cannot run: bad flags, an unreachable or incompatible cluster. One line, exit 2."""


class WorkerLost(RuntimeError):
    """A task's worker died more than ``max_retries`` times."""


class Executor:
    """Maps a function over items; subclasses decide where the calls run."""

    #: ``serial``, ``processes`` or ``ray``.
    kind = "serial"

    def __init__(self, slots: int = 1, max_retries: int = MAX_RETRIES):
        self.slots = max(1, int(slots))
        self.max_retries = max_retries

    @property
    def description(self) -> str:
        """A short text for reports: what ran the job."""
        return "this process" if self.slots == 1 else f"{self.slots} local processes"

    def imap(self, fn: Callable[[Any], Any], items: Iterable, *, desc: str | None = None,
             progress: bool = True) -> Iterator:
        """``fn(item)`` for every item, yielded in input order as soon as each is available."""
        # imported on use: progress bars load only for long jobs
        from tqdm import tqdm

        items = list(items)
        with tqdm(total=len(items), desc=desc, leave=False, file=sys.stderr, disable=not (progress and items)) as bar:
            for result in self._ordered(fn, items):
                bar.update()
                yield result

    def map(self, fn: Callable[[Any], Any], items: Iterable, **kwargs) -> list:
        """``list(imap(...))``."""
        return list(self.imap(fn, items, **kwargs))

    def _ordered(self, fn, items: list) -> Iterator:
        for item in items:
            yield fn(item)

    def close(self) -> None:
        """Release the engine's processes (or its connection); the executor cannot be used after."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


SerialExecutor = Executor


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one, else the CPU count)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def warn(message: str) -> None:
    """One ``warning:`` line on stderr (the job goes on)."""
    print(f"warning: {message}", file=sys.stderr)


#: Seconds between a worker's checks that the process that started it is still alive.
PARENT_POLL_S = 0.5


def _exit_with_parent(parent: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent:
            os._exit(1)  # no clean-up to run: the task's result has nobody to go to


def _worker_init() -> None:
    """Worker initializer. Ctrl-C is the parent's to handle (it terminates the workers); a worker that took
    it too would print its own traceback for every task it was running. A parent killed outright (SIGTERM,
    SIGKILL, out of memory) runs no clean-up, and its workers, which hold both ends of the task pipe, would
    wait for tasks forever: each watches its parent and exits when it is gone. A forked worker inherits the
    parent's SIGTERM handler (a command turns SIGTERM into Ctrl-C); the pool's terminate is a SIGTERM, so
    the default action comes back: the worker ends at once, with no traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True,
                     name="exit-with-parent").start()


def _drain_in_order(results: dict, next_index: int) -> tuple[list, int]:
    out = []
    while next_index in results:
        out.append(results.pop(next_index))
        next_index += 1
    return out, next_index


# ---------------------------------------------------------------------- local processes
class ProcessExecutor(Executor):
    """``workers`` local processes (a :class:`concurrent.futures.ProcessPoolExecutor`, started on first
    use and kept for the executor's life). A dead worker breaks the whole pool, so the pool is rebuilt
    and every unfinished task re-queued, each counting one retry."""

    kind = "processes"

    def __init__(self, workers: int = 2, max_retries: int = MAX_RETRIES, warn_above_tasks: bool = False):
        super().__init__(workers, max_retries)
        self._pool = None
        self._pool_size = 0
        self._wanted = self.slots
        self._warn_above_tasks = warn_above_tasks

    def _start(self):
        if self._pool is None:

            self._pool = ProcessPoolExecutor(max_workers=self._wanted, initializer=_worker_init)
            self._pool_size = self._wanted
        return self._pool

    def _size_for(self, tasks: int) -> None:
        """No more processes than tasks: a pool is (re)built with ``min(slots, tasks)`` workers."""
        self._wanted = max(1, min(self.slots, tasks))
        if self._warn_above_tasks and tasks < self.slots:
            warn(f"--workers {self.slots} is above the {tasks} task(s) of this job: starting {self._wanted} "
                 "process(es)")
            self._warn_above_tasks = False
        if self._pool is not None and self._pool_size < self._wanted:
            self.close()

    def _ordered(self, fn, items: list) -> Iterator:
        self._size_for(len(items))
        attempts = [0] * len(items)
        results: dict[int, Any] = {}
        todo = list(range(len(items)))  # a heap: re-queued tasks go first
        next_index = 0
        window = 4 * self.slots  # bounded queue: a 10^5-task job does not pickle everything up front
        running: dict = {}
        try:
            while todo or running:
                pool = self._start()
                while todo and len(running) < window:
                    i = heapq.heappop(todo)
                    running[pool.submit(fn, items[i])] = i
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                lost = []
                for future in finished:
                    i = running.pop(future)
                    try:
                        results[i] = future.result()
                    except BrokenProcessPool:
                        lost.append(i)
                if lost:  # every task in flight died with the pool: rebuild it and re-queue them all
                    lost += running.values()
                    running.clear()
                    self._abort()
                    for i in lost:
                        attempts[i] += 1
                        if attempts[i] > self.max_retries:
                            raise WorkerLost(f"task {i}: its worker process died {attempts[i]} times")
                    for i in lost:
                        heapq.heappush(todo, i)
                ready, next_index = _drain_in_order(results, next_index)
                yield from ready
        except BaseException:
            self._abort()
            raise

    def _abort(self) -> None:
        """Drop the pool now: queued tasks cancelled, workers still running a task terminated (after a
        Ctrl-C they would otherwise run the tasks already handed to them to the end)."""
        if self._pool is not None:
            processes = list((getattr(self._pool, "_processes", None) or {}).values())
            manager = getattr(self._pool, "_executor_manager_thread", None)
            self._pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:
                if process.is_alive():
                    process.terminate()
            # The pool's manager thread closes its wake-up pipe as it winds down; if the interpreter exits
            # meanwhile, concurrent.futures' exit hook writes to that pipe and prints "Bad file descriptor"
            # (a CPython race). With the workers terminated the thread ends at once, so wait for it here.
            if manager is not None and manager.is_alive():
                manager.join(timeout=10)
            self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


# ---------------------------------------------------------------------- Ray
def _versions() -> dict:
    """What a process runs: compared between the driver and every node of a cluster."""

    # imported on use: Ray loads only under --ray
    import ray

    # imported on use: the package imports this module
    from . import __version__

    return {"gnncoord": __version__, "ray": ray.__version__, "python": ".".join(platform.python_version_tuple()[:2])}


def _call(fn, item):
    return fn(item)


def check_address(address: str) -> None:
    """Raise :class:`ExecutorError` unless ``address`` is ``local``, ``auto`` or a reachable
    ``[ray://]host:port`` (Ray itself would wait minutes on an unreachable one)."""
    if address in ("local", "auto"):
        return
    text = address.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ExecutorError(f"--ray {address}: expected local, auto or HOST:PORT (e.g. 10.0.0.1:6379, the address "
                            "`ray start --head` prints)")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise ExecutorError(f"--ray {address}: cannot reach the cluster ({why}); is `ray start --head` running "
                            "there?") from None


class CapturedStderr:
    """What :func:`captured_stderr` caught: ``text``, filled when its block ends."""

    text = ""

    def last_line(self) -> str:
        """The last line written, without Ray's ``[time level pid] file:line:`` prefix."""
        lines = [line.strip() for line in self.text.splitlines() if line.strip()]
        if not lines:
            return ""
        return lines[-1].rsplit("] ", 1)[-1].split(": ", 1)[-1][:300]


@contextlib.contextmanager
def captured_stderr():
    """File descriptor 2 goes to a temporary file for the block (C++ writes bypass ``sys.stderr``)."""

    caught = CapturedStderr()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as log:
        os.dup2(log.fileno(), 2)
        try:
            yield caught
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            log.seek(0)
            caught.text = log.read().decode("utf-8", "replace")


class RayExecutor(Executor):
    """Tasks as Ray remote functions (one CPU each) on the cluster at ``address``, or on a Ray
    instance started here with ``address="local"`` and ``cpus`` CPUs. The connection is checked at
    once: every alive node must run the same gnncoord, Ray and Python versions as this process."""

    kind = "ray"

    def __init__(self, address: str = "local", cpus: int | None = None, max_retries: int = MAX_RETRIES):
        check_address(address)
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        try:
            # imported on use: Ray loads only under --ray
            import ray
        except ImportError:
            raise ExecutorError(f"--ray {address}: Ray is not installed (pip install 'gnncoord[ray]')") from None
        self.address = address
        self._ray = ray
        self._owns_cluster = False
        options = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR",
                   "ignore_reinit_error": False}
        if ray.is_initialized():
            raise ExecutorError(f"--ray {address}: this process is already connected to a Ray cluster")
        try:
            with captured_stderr() as ray_log:  # Ray's core logs its retries straight to fd 2
                if address == "local":
                    ray.init(num_cpus=cpus or usable_cpus(), **options)
                    self._owns_cluster = True
                else:
                    ray.init(address=address, **options)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            ray.shutdown()
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            last_log = ray_log.last_line()
            raise ExecutorError(f"--ray {address}: cannot connect ({first}"
                                f"{f'; Ray said: {last_log}' if last_log else ''})") from None
        try:
            self._check_versions()
            slots = int(ray.cluster_resources().get("CPU", 1))
        except BaseException:
            self.close()
            raise
        super().__init__(slots, max_retries)
        self._remote = ray.remote(max_retries=max_retries, retry_exceptions=False)(_call)

    @property
    def description(self) -> str:
        where = "a local Ray instance" if self._owns_cluster else f"the Ray cluster at {self.address}"
        return f"{where} ({self.slots} CPUs)"

    def _check_versions(self) -> None:
        # imported on use: Ray loads only under --ray
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        ray = self._ray
        mine = driver_versions()
        probe = ray.remote(num_cpus=0)(_versions)
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        refs = [probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)).remote()
                for n in nodes]
        try:
            answers = ray.get(refs, timeout=PROBE_TIMEOUT_S)
        except (ray.exceptions.RayError, TimeoutError) as exc:
            raise ExecutorError(f"--ray {self.address}: a node did not answer the version check within "
                                f"{PROBE_TIMEOUT_S:g} s ({type(exc).__name__})") from None
        for node, theirs in zip(nodes, answers):
            if theirs != mine:
                diff = ", ".join(f"{k} {theirs[k]} there, {mine[k]} here" for k in mine if theirs.get(k) != mine[k])
                raise ExecutorError(f"--ray {self.address}: version mismatch on node "
                                    f"{node.get('NodeManagerAddress', '?')}: {diff}")

    def _ordered(self, fn, items: list) -> Iterator:
        ray = self._ray
        fn_ref = ray.put(fn)
        results: dict[int, Any] = {}
        next_index, submitted = 0, 0
        window = 2 * self.slots + 8  # tasks queued on the cluster at a time: enough to keep every CPU busy
        running: dict = {}
        try:
            while submitted < len(items) or running:
                while submitted < len(items) and len(running) < window:
                    running[self._remote.remote(fn_ref, items[submitted])] = submitted
                    submitted += 1
                finished, _ = ray.wait(list(running), num_returns=1)
                for ref in finished:
                    i = running.pop(ref)
                    try:
                        results[i] = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        raise exc.as_instanceof_cause() from None
                    except ray.exceptions.RayError as exc:  # the worker or its node died on every try
                        raise WorkerLost(f"task {i}: its worker died {self.max_retries + 1} times ({exc})") from None
                ready, next_index = _drain_in_order(results, next_index)
                yield from ready
        except BaseException:
            for ref in running:
                ray.cancel(ref, force=True)
            raise

    def close(self) -> None:
        if self._ray.is_initialized():
            self._ray.shutdown()


def driver_versions() -> dict:
    """This process's :func:`_versions` (a function of its own so tests can fake a mismatch)."""
    return _versions()


# ---------------------------------------------------------------------- construction and flags
def open_executor(workers: int | None = None, ray: str | None = None, default_workers: int = 2) -> Executor:
    """The engine that ``--workers`` and ``--ray`` name. ``ray=None``: local processes (``workers``,
    else ``default_workers``; 1 runs in this process). ``ray="local"``: a local Ray instance with
    ``workers`` CPUs (all cores if not given). ``ray=ADDRESS``: that cluster; ``workers`` then has no
    meaning (the cluster's CPUs decide) and giving it is an error."""
    if workers is not None and workers < 1:
        raise ExecutorError(f"--workers: expected an integer >= 1, got {workers}")
    cpus = usable_cpus()
    if workers is not None and workers > cpus and ray in (None, "local"):
        warn(f"--workers {workers} is above this machine's {cpus} CPUs: using {cpus}")
        workers = cpus
    if ray is None:
        explicit = workers is not None
        workers = default_workers if workers is None else workers
        return SerialExecutor() if workers <= 1 else ProcessExecutor(workers, warn_above_tasks=explicit)
    if ray != "local" and workers is not None:
        raise ExecutorError(f"--ray {ray}: conflicts with --workers {workers}: --workers counts local processes "
                            "(or a --ray local instance's CPUs), and the cluster's CPUs decide how many tasks run "
                            "at once; drop --workers")
    return RayExecutor(ray, cpus=workers)


def as_executor(engine: Executor | int | None, tasks: int | None = None, default_workers: int = 2):
    """A context manager giving an executor: ``engine`` itself (the caller keeps ownership), or a new
    local one for a worker count (closed on exit; in this process for fewer than 4 ``tasks``, where
    starting processes costs more than it saves). Library functions take either."""
    if isinstance(engine, Executor):
        return contextlib.nullcontext(engine)
    if tasks is not None and tasks < 4:
        return SerialExecutor()
    return open_executor(engine, None, default_workers)
