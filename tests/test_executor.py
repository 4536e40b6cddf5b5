"""The job engines (SPEC section 8): same answers on local processes and a 2-CPU local Ray, dead
workers retried, task errors raised, bad --ray / --workers flags as one error line, Ctrl-C leaving nothing."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_cli import assert_one_error_line, call

from gnncoord import load_instances
from gnncoord.datasets import label_all, make_eval_set
from gnncoord.executor import (
    Executor,
    ExecutorError,
    ProcessExecutor,
    RayExecutor,
    SerialExecutor,
    WorkerLost,
    as_executor,
    open_executor,
    usable_cpus,
)
from gnncoord.generator import generate

# Run apart from the parallel suite (`make test`'s second pass): a local Ray instance and the
# subprocesses here load both cores, which would skew the wall-clock limits other tests check.
pytestmark = pytest.mark.ray

ROOT = Path(__file__).resolve().parents[1]
GNNCOORD = [sys.executable, "-m", "gnncoord"]


def instances(count=8, nodes=7, agents=2, seed=5):
    rng = np.random.default_rng(seed)
    return [generate(None, rng, num_nodes=nodes, num_agents=agents, density="moderate") for _ in range(count)]


def without_times(value):
    """``value`` with every measured time (a key ending in ``_s``) dropped, at any depth: the one thing
    that may differ between engines."""
    if isinstance(value, dict):
        return {k: without_times(v) for k, v in value.items() if not k.endswith("_s")}
    if isinstance(value, list):
        return [without_times(v) for v in value]
    return value


# Task functions at module level: the process pool pickles them by name.
def slow_square(x):
    time.sleep(0.02 * (5 - x % 5))  # later items finish first
    return x * x


def die_once(job):
    """``x * x``, but the first call for ``x == 2`` kills its own worker process (a marker file says
    which call is first, across processes)."""
    marker, x = job
    if x == 2 and not Path(marker).exists():
        Path(marker).write_text("died")
        os._exit(1)
    return x * x


def die_always(x):
    os._exit(1)


def raise_value_error(x):
    if x == 1:
        raise ValueError(f"bad item {x}")
    return x


def seed_graph_stand_ins(folder: Path) -> Path:
    """5-node graphs tagged like the seed's file (``../shared`` is not part of a clone)."""
    from gnncoord import save_instances

    path = folder / "graphs.jsonl"
    save_instances(path, [generate(num_nodes=5, num_agents=a, density=d, seed=10 * a).with_meta(density=d)
                          for d in ("sparse", "dense") for a in (2, 3)])
    return path


# ---------------------------------------------------------------------- local engines
@pytest.mark.parametrize("engine", [SerialExecutor(), ProcessExecutor(2)], ids=["serial", "processes"])
def test_results_come_back_in_input_order(engine):
    with engine:
        assert engine.map(slow_square, range(12), progress=False) == [x * x for x in range(12)]
        assert list(engine.imap(slow_square, [3, 1], progress=False)) == [9, 1]  # the pool serves several jobs


def test_a_dead_local_worker_is_retried_with_the_same_result(tmp_path):
    jobs = [(str(tmp_path / "marker"), x) for x in range(10)]
    with ProcessExecutor(2) as engine:
        assert engine.map(die_once, jobs, progress=False) == [x * x for x in range(10)]
    assert (tmp_path / "marker").exists()  # the worker did die once


def test_a_task_that_always_kills_its_worker_fails_the_job():
    with ProcessExecutor(2, max_retries=1) as engine, pytest.raises(WorkerLost, match="died"):
        engine.map(die_always, range(3), progress=False)


def test_an_interrupted_job_leaves_no_pool_thread_running():
    # A pool thread still winding down when the interpreter exits races concurrent.futures' exit hook,
    # which then prints "Exception ignored ... Bad file descriptor" after the one error line.
    import threading

    engine = ProcessExecutor(2)
    jobs = engine.imap(slow_square, range(200), progress=False)
    next(jobs)
    with pytest.raises(KeyboardInterrupt):
        jobs.throw(KeyboardInterrupt)
    assert not [t for t in threading.enumerate() if "ExecutorManager" in type(t).__name__ and t.is_alive()]


HOLDING_JOB = """
import os, sys, time
from pathlib import Path
from gnncoord.executor import ProcessExecutor

def hold(path):
    Path(path).write_text(str(os.getpid()))
    time.sleep(120)

if __name__ == "__main__":
    with ProcessExecutor(2) as engine:
        engine.map(hold, [str(Path(sys.argv[1]) / f"worker{i}") for i in range(2)], progress=False)
"""


def running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie that nobody has reaped yet counts as gone)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return "\nState:\tZ" not in status


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads process states from /proc")
@pytest.mark.parametrize("kill", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_workers_exit_when_their_parent_is_killed_outright(tmp_path, kill):
    # A parent killed with no clean-up (a batch system's SIGTERM, the OOM killer) left its workers waiting
    # for tasks forever, each holding memory and, here, a core.
    script = tmp_path / "job.py"
    script.write_text(HOLDING_JOB)
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path)], env={**os.environ, "PYTHONPATH": str(ROOT)})
    files = [tmp_path / "worker0", tmp_path / "worker1"]
    deadline = time.monotonic() + 60
    while not all(f.exists() and f.read_text() for f in files):
        assert proc.poll() is None and time.monotonic() < deadline, "the workers never started their tasks"
        time.sleep(0.1)
    workers = [int(f.read_text()) for f in files]
    proc.send_signal(kill)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 10
    while any(map(running, workers)) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [pid for pid in workers if running(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"workers {left} outlived their parent"


@pytest.mark.parametrize("engine", [SerialExecutor(), ProcessExecutor(2)], ids=["serial", "processes"])
def test_a_task_error_is_raised_not_retried(engine):
    with engine, pytest.raises(ValueError, match="bad item 1"):
        engine.map(raise_value_error, range(4), progress=False)


def test_engine_choice_from_the_flags():
    assert type(open_executor(None, None)) is ProcessExecutor and open_executor(None, None).slots == 2
    assert type(open_executor(1, None)) is SerialExecutor
    assert open_executor(None, None, default_workers=1).slots == 1
    with as_executor(3) as engine:  # capped at the CPUs (SPEC section 8)
        assert engine.slots == min(3, usable_cpus())
    with as_executor(3, tasks=2) as engine:
        assert engine.slots == 1  # too few tasks to start processes for
    mine = SerialExecutor()
    with as_executor(mine) as engine:
        assert engine is mine


@pytest.mark.parametrize("ray,workers,words", [
    ("10.0.0.1:6379", 2, ("--ray 10.0.0.1:6379", "conflicts with --workers 2")),
    ("auto", 4, ("--ray auto", "conflicts")),
    ("nonsense", None, ("--ray nonsense", "HOST:PORT")),
    ("host:99999", None, ("--ray host:99999", "HOST:PORT")),
])
def test_bad_engine_flags_raise_before_connecting(ray, workers, words):
    with pytest.raises(ExecutorError) as info:
        open_executor(workers, ray)
    for w in words:
        assert w in str(info.value)


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("command", [
    ["make-eval-set", "--nodes", "5", "--agents", "2", "--count", "2"],
    ["solve", str(ROOT / "data" / "n5_a2_sparse_s10052.jsonl")],
])
def test_an_unreachable_cluster_is_one_error_line_naming_the_address(command, tmp_path, capsys):
    address = f"127.0.0.1:{free_port()}"
    out_flag = ["--out", str(tmp_path / "x")] if command[0] == "make-eval-set" else []
    started = time.perf_counter()
    code, _, err = call(capsys, *command, *out_flag, "--ray", address)
    assert_one_error_line(code, err, 2, f"--ray {address}", "cannot reach")
    assert time.perf_counter() - started < 30  # not Ray's own minutes-long wait
    assert not (tmp_path / "x").exists()


def test_conflicting_flags_exit_2_in_every_job(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "experiments"))
    import hard_regime
    import table1

    from gnncoord.evaluate_cli import main as evaluate_main

    flags = ["--ray", "10.0.0.1:6379", "--workers", "2"]
    code, _, err = call(capsys, "make-eval-set", "--nodes", "5", "--agents", "2", "--out", tmp_path / "a", *flags)
    assert_one_error_line(code, err, 2, "--ray 10.0.0.1:6379", "--workers")
    code, _, err = call(capsys, "solve", ROOT / "data" / "n5_a2_sparse_s10052.jsonl", *flags)
    assert_one_error_line(code, err, 2, "--ray 10.0.0.1:6379")
    assert evaluate_main(["--data", str(ROOT / "data" / "n5_a2_sparse_s10052.jsonl"), *flags]) == 2
    assert_one_error_line(2, capsys.readouterr().err, 2, "--ray 10.0.0.1:6379")
    hard = tmp_path / "hard"
    call(capsys, "make-eval-set", "--hard", "--nodes", 12, "--agents", 2, "--label-budget", 0.1, "--workers", 1,
         "--out-dir", hard)
    assert hard_regime.main(["--data", str(hard), "--methods", "naive", "--out", str(tmp_path), *flags]) == 2
    assert_one_error_line(2, capsys.readouterr().err, 2, "--ray 10.0.0.1:6379")
    assert table1.main(["--graphs", str(seed_graph_stand_ins(tmp_path)), "--methods", "naive", "--out", str(tmp_path),
                        *flags]) == 2
    assert_one_error_line(2, capsys.readouterr().err, 2, "--ray 10.0.0.1:6379")
    assert table1.main(["--graphs", str(tmp_path / "missing.jsonl"), "--out", str(tmp_path)]) == 2
    assert_one_error_line(2, capsys.readouterr().err, 2, "missing.jsonl", "no such file")


# ---------------------------------------------------------------------- Ray
@pytest.fixture(scope="module")
def ray_engine():
    ray = pytest.importorskip("ray")
    # Ray's workers cannot import this test module: its task functions travel by value.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with RayExecutor("local", cpus=2) as engine:
        yield engine


def test_ray_local_has_the_cpus_asked_for(ray_engine):
    assert ray_engine.kind == "ray" and ray_engine.slots == 2
    assert "local Ray instance (2 CPUs)" in ray_engine.description


def test_ray_gives_the_same_labels_as_local_processes(ray_engine, tmp_path):
    insts = instances(10)
    local = [i.to_dict() for i in label_all(insts, 2)]
    on_ray = [i.to_dict() for i in label_all(insts, ray_engine)]
    assert without_times(on_ray) == without_times(local)
    assert all(d["optimal_cost"] > 0 for d in on_ray)
    # The labelled file of make-eval-set: the same lines, in the same order.
    a = make_eval_set(6, 2, "dense", 6, 123, tmp_path / "a", engine=2)
    b = make_eval_set(6, 2, "dense", 6, 123, tmp_path / "b", engine=ray_engine)
    assert a.name == b.name
    assert without_times([i.to_dict() for i in load_instances(b)]) == \
        without_times([i.to_dict() for i in load_instances(a)])


def test_ray_gives_the_same_evaluation_summary(ray_engine):
    from gnncoord.evaluation import ensure_labels, evaluate_policy
    from gnncoord.policy.solver import load_policy

    policy = load_policy(ROOT / "models" / "default")
    insts = instances(6, nodes=6, seed=9)
    summaries = []
    for engine in (ProcessExecutor(2), ray_engine):
        labelled = ensure_labels(insts, engine)
        # beam search ends when its widest round does: the same answer whenever that fits the time limit
        summary, rows = evaluate_policy(policy, labelled, decode="beam", time_limit=5.0,
                                        checkpoint=ROOT / "models" / "default", engine=engine)
        summaries.append((summary["mean_optimality"], summary["success_rate"], [r["policy_cost"] for r in rows]))
    assert summaries[0] == summaries[1]


def test_ray_retries_a_task_whose_worker_died(ray_engine, tmp_path):
    jobs = [(str(tmp_path / "marker"), x) for x in range(8)]
    assert ray_engine.map(die_once, jobs, progress=False) == [x * x for x in range(8)]
    assert (tmp_path / "marker").exists()


def test_ray_raises_a_task_error_as_its_own_type(ray_engine):
    with pytest.raises(ValueError, match="bad item 1"):
        ray_engine.map(raise_value_error, range(4), progress=False)


def test_ray_version_mismatch_names_the_address_and_node(ray_engine, monkeypatch):
    import gnncoord.executor as executor

    real = executor._versions()
    monkeypatch.setattr(executor, "driver_versions", lambda: {**real, "gnncoord": "0.0.0"})
    with pytest.raises(ExecutorError) as info:
        ray_engine._check_versions()
    text = str(info.value)
    assert text.startswith("--ray local: version mismatch on node") and "0.0.0 here" in text


def test_an_executor_is_an_executor():
    assert issubclass(RayExecutor, Executor) and issubclass(ProcessExecutor, Executor)


@pytest.mark.slow
def test_solve_on_ray_prints_what_local_processes_print(tmp_path):
    pytest.importorskip("ray")
    path = ROOT / "data" / "n10_a3_dense_s12103.jsonl"
    runs = []
    for flags in (["--workers", "2"], ["--ray", "local", "--workers", "2"]):
        out = subprocess.run([*GNNCOORD, "solve", str(path), "--json", *flags], capture_output=True, text=True,
                             timeout=300, cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        runs.append(without_times([json.loads(line) for line in out.stdout.splitlines()]))
    assert runs[0] == runs[1] and len(runs[0]) == len(load_instances(path))


@pytest.mark.slow
def test_evaluate_on_ray_labels_and_summarises_as_local_processes(tmp_path):
    pytest.importorskip("ray")
    from gnncoord import save_instances

    unlabelled = tmp_path / "set.jsonl"
    save_instances(unlabelled, instances(6, nodes=8, agents=3, seed=21))
    summaries = []
    for flags in (["--workers", "2"], ["--ray", "local", "--workers", "2"]):
        out = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), "--data", str(unlabelled), "--json", *flags],
                             capture_output=True, text=True, timeout=300, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-2000:]
        summary = json.loads(out.stdout)
        summaries.append(without_times({k: v for k, v in summary.items() if k != "instance_files"}))
    assert summaries[0] == summaries[1] and summaries[0]["n_instances"] == 6


@pytest.mark.slow
@pytest.mark.parametrize("engine", [["--workers", "2"], ["--ray", "local", "--workers", "2"]], ids=["processes", "ray"])
def test_ctrl_c_leaves_no_partial_output(tmp_path, deliverable_ctrl_c, engine):
    out_dir = tmp_path / "out"
    # one cell of 6 instances, each labelled for up to 4 x 2 s: the interrupt comes mid-cell
    proc = subprocess.Popen([*GNNCOORD, "make-eval-set", "--hard", "--nodes", "50", "--agents", "8", "--count", "2",
                             "--label-budget", "2", *engine, "--out", str(out_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            start_new_session=True)
    try:
        deadline = time.time() + 120
        seen = ""
        while "labelling data/hard" not in seen and time.time() < deadline:  # the progress bar: labelling began
            seen += os.read(proc.stderr.fileno(), 4096).decode(errors="replace")
        assert "labelling data/hard" in seen, seen
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal sends: the whole process group
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130
    assert "error: interrupted" in proc.stderr.read()
    assert not out_dir.exists() or not any(out_dir.iterdir())  # no cell file, no temporary file


@pytest.mark.slow
def test_the_experiment_grids_run_on_ray_with_the_local_answers(tmp_path, capsys):
    pytest.importorskip("ray")
    sys.path.insert(0, str(ROOT / "experiments"))
    import hard_regime
    import table1

    hard = tmp_path / "hard"
    call(capsys, "make-eval-set", "--hard", "--nodes", 12, "--agents", 2, "--label-budget", 0.2, "--workers", 1,
         "--out-dir", hard)
    grids = {
        "hard_regime": (["--data", str(hard), "--methods", "naive,astar", "--budgets", "5", "--figure-budget", "5"],
                        lambda out: [(r["cell"], r["index"], r["method"], r["cost"])
                                     for r in hard_regime.load_rows(out / "hard_regime.csv")]),
        "table1": (["--graphs", str(seed_graph_stand_ins(tmp_path)), "--methods", "naive,astar"],
                   lambda out: [{k: r[k] for k in ("density", "nodes", "agents", "method", "status", "cost")}
                                for r in table1.load_done(out / "table1.csv").values()]),
    }
    for name, (flags, read) in grids.items():
        script = ROOT / "experiments" / f"{name}.py"
        answers = []
        for engine in (["--workers", "1"], ["--ray", "local", "--workers", "2"]):
            out = tmp_path / f"{name}-{engine[1]}"
            run = subprocess.run([sys.executable, str(script), *flags, *engine, "--out", str(out)],
                                 capture_output=True, text=True, timeout=300)
            assert run.returncode == 0, run.stderr[-2000:]
            answers.append(read(out))
        assert answers[0] == answers[1] and answers[0], name
