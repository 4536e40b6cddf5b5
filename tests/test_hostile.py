"""Hostile input (issue 25): checkpoints that try to run code, process storms, malformed labels, flags and
names, interrupts. Every case ends as exit 2 (or 3, or 130) with one ``error:`` line and no partial file."""

import copy
import json
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_cli import assert_one_error_line
from test_cli import call as cli_call
from test_instance import VALID

from gnncoord import evaluate_cli, train_cli
from gnncoord.arguments import stops_on_interrupt, terminate_as_interrupt
from gnncoord.executor import ProcessExecutor, captured_stderr, open_executor, usable_cpus
from gnncoord.files import atomic_write_text
from gnncoord.policy.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from gnncoord.policy.network import GNNPolicy, PolicyConfig
from gnncoord.training.ppo import Args

REPO = Path(__file__).resolve().parent.parent
LABELLED = REPO / "data" / "n5_a2_moderate_s11052.jsonl"


def call_main(main, capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


class _PlantsAFile:
    """A pickle payload: unpickling it calls ``Path.touch(marker)``, standing in for ``os.system``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


@pytest.fixture
def small_checkpoint(tmp_path):
    folder = tmp_path / "model"
    save_checkpoint(folder / "best.pt", GNNPolicy(PolicyConfig(hidden=16, layers=2)), None,
                    Args(hidden=16, layers=2), {"iteration": 0})
    return folder / "best.pt"


@pytest.fixture
def malicious_checkpoint(tmp_path):
    marker = tmp_path / "PWNED"
    path = tmp_path / "evil" / "best.pt"
    path.parent.mkdir()
    torch.save({"format": "gnncoord-gnn-ppo/2", "model": {}, "policy_config": {}, "payload": _PlantsAFile(marker)},
               path)
    assert not marker.exists()
    return path, marker


# ---------------------------------------------------------------------- checkpoints
def test_loading_a_malicious_pickle_runs_nothing(malicious_checkpoint):
    path, marker = malicious_checkpoint
    with pytest.raises(CheckpointError, match="could run code"):
        load_checkpoint(path)
    assert not marker.exists()
    # pickle itself would have run it: the payload is live
    pickle.loads(pickle.dumps(_PlantsAFile(marker)))
    assert marker.exists()


def test_every_command_refuses_a_malicious_checkpoint(tmp_path, capsys, malicious_checkpoint):
    path, marker = malicious_checkpoint
    instance = tmp_path / "i.json"
    instance.write_text(json.dumps(VALID))
    code, out, err = cli_call(capsys, "solve", instance, "--method", "gnn", "--checkpoint", path, "--json")
    assert_one_error_line(code, err, 2, str(path))
    code, _, err = call_main(evaluate_cli.main, capsys, "--checkpoint", path, "--instances", LABELLED)
    assert_one_error_line(code, err, 2, str(path))
    code, _, err = call_main(train_cli.main, capsys, "--preset", "smoke", "--init-from", path,
                             "--run-dir", tmp_path / "run", "--eval-sets", LABELLED)
    assert_one_error_line(code, err, 2, str(path))
    assert not marker.exists() and out == ""
    assert not (tmp_path / "run" / "last.pt").exists()


def test_shipped_models_load_as_plain_data():
    for name in ("default", "ppo_only", "seed_distribution"):
        policy, data = load_checkpoint(REPO / "models" / name)
        assert isinstance(policy, GNNPolicy) and data["format"] == "gnncoord-gnn-ppo/2"


@pytest.mark.parametrize("drop", ["model", "policy_config"])
def test_checkpoint_without_a_key_is_one_error_line(tmp_path, capsys, small_checkpoint, drop):
    data = torch.load(small_checkpoint, weights_only=True)
    del data[drop]
    broken = tmp_path / "broken.pt"
    torch.save(data, broken)
    instance = tmp_path / "i.json"
    instance.write_text(json.dumps(VALID))
    code, _, err = cli_call(capsys, "solve", instance, "--method", "gnn", "--checkpoint", broken)
    assert_one_error_line(code, err, 2, str(broken), drop)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(min_value=0, max_value=10**6), flip=st.integers(min_value=0, max_value=10**6),
       byte=st.integers(min_value=0, max_value=255))
def test_corrupt_checkpoint_bytes_raise_checkpoint_error_only(tmp_path, small_checkpoint, cut, flip, byte):
    raw = bytearray(small_checkpoint.read_bytes())
    raw[flip % len(raw)] = byte
    bad = tmp_path / "fuzzed.pt"
    bad.write_bytes(bytes(raw[: max(1, cut % (len(raw) + 1))]))
    try:
        load_checkpoint(bad)
    except CheckpointError as exc:
        assert str(exc).startswith(str(bad))


# ---------------------------------------------------------------------- resources
def test_workers_are_capped_at_the_cpus_and_the_tasks(capsys):
    engine = open_executor(10**9)
    assert isinstance(engine, ProcessExecutor) and engine.slots == usable_cpus()
    assert "warning: --workers 1000000000" in capsys.readouterr().err
    with ProcessExecutor(2, warn_above_tasks=True) as two:
        assert two.map(abs, [-3]) == [3]
        assert two._pool_size == 1  # one task: one process, not two
        assert "above the 1 task" in capsys.readouterr().err
        assert two.map(abs, [-1, -2, -3]) == [1, 2, 3]
        assert two._pool_size == 2


def test_workers_storm_is_one_warning_not_a_fork_bomb(tmp_path, capsys):
    path = tmp_path / "two.jsonl"
    path.write_text(json.dumps(VALID) + "\n" + json.dumps(VALID) + "\n")
    code, out, err = cli_call(capsys, "solve", path, "--method", "naive", "--workers", 10**9, "--json")
    assert code == 0 and len(out.splitlines()) == 2
    assert "Traceback" not in err and err.count("warning:") == 1


def test_ray_core_logs_are_kept_off_the_terminal(capfd):
    with pytest.raises(ValueError), captured_stderr() as caught:
        os.write(2, b"[2026-12-17 08:03:54,821 W 5018 5018] rpc_client.h:153: Failed to connect to GCS\n")
        raise ValueError
    assert capfd.readouterr().err == ""
    assert caught.last_line() == "Failed to connect to GCS"


# ---------------------------------------------------------------------- labels, flags, names
@pytest.mark.parametrize("value,words", [("abc", "finite number"), (None, "finite number"), (-3, "finite number"),
                                         (0.01, "below the instance's proved lower bound")])
def test_bad_labels_are_one_error_line(tmp_path, capsys, value, words):
    line = json.loads(LABELLED.read_text().splitlines()[0])
    line["optimal_cost"] = value
    path = tmp_path / "labels.jsonl"
    path.write_text(json.dumps(line) + "\n")
    code, _, err = call_main(evaluate_cli.main, capsys, "--instances", path, "--json")
    assert_one_error_line(code, err, 2, f"{path} instance 1", "optimal_cost", words)
    code, _, err = call_main(train_cli.main, capsys, "--preset", "smoke", "--eval-sets", path,
                             "--run-dir", tmp_path / "run")
    assert_one_error_line(code, err, 2, "optimal_cost")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("flag,value", [("--learning-rate", "nan"), ("--learning-rate", "-1e-3"),
                                        ("--torch-threads", "0"), ("--hidden", "0"),
                                        ("--gamma", "1.5"), ("--clip-coef", "inf"), ("--layers", "-1"),
                                        ("--num-minibatches", "0"), ("--teacher-time-limit", "0")])
def test_out_of_range_training_options(tmp_path, capsys, flag, value):
    code, _, err = call_main(train_cli.main, capsys, "--preset", "smoke", flag, value, "--run-dir", tmp_path / "r")
    assert_one_error_line(code, err, 2, flag)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("out", ["file", "file/below", "/proc/gnncoord-no-such/place"])
def test_make_eval_set_checks_its_folder_before_labelling(tmp_path, capsys, monkeypatch, out):
    (tmp_path / "file").write_text("x")
    import gnncoord.datasets

    monkeypatch.setattr(gnncoord.datasets, "label_all", lambda *a, **k: pytest.fail("labelled before the check"))
    target = out if out.startswith("/") else tmp_path / out
    code, _, err = cli_call(capsys, "make-eval-set", "--nodes", 5, "--agents", 2, "--count", 2, "--out-dir", target,
                            "--workers", 1)
    assert_one_error_line(code, err, 2, "--out-dir")


@pytest.mark.parametrize("args,words", [
    (["render", "{i}", "--solve", "bogus", "--out", "{t}/x.png"], ["--solve", "bogus"]),
    (["render", "{i}", "--out", "{t}/file/x.png"], ["--out", "not a folder"]),
    (["generate", "--nodes", "5", "--agents", "2", "--density", "sparse", "--seed", "1", "--support-cost", "1e308"],
     ["support_cost", "limit"]),
    (["generate", "--nodes", "5", "--agents", "2", "--density", "sparse", "--seed", "1", "--out", "{t}/file/g.json"],
     ["--out"]),
    (["demo", "--out", "{t}/file"], ["--out", "not a folder"]),
])
def test_bad_flags_fail_before_the_work(tmp_path, capsys, args, words):
    (tmp_path / "file").write_text("x")
    (tmp_path / "i.json").write_text(json.dumps(VALID))
    args = [a.format(i=tmp_path / "i.json", t=tmp_path) for a in args]
    code, out, err = cli_call(capsys, *args)
    assert_one_error_line(code, err, 2, *words)
    assert not list(tmp_path.glob("**/*.png")) and not (tmp_path / "g.json").exists()


def test_evaluate_flag_order_and_out_folder(tmp_path, capsys):
    code, _, err = call_main(evaluate_cli.main, capsys, "--instances", LABELLED, "--train-nodes", 10, 5)
    assert_one_error_line(code, err, 2, "--train-nodes")
    (tmp_path / "file").write_text("x")
    code, _, err = call_main(evaluate_cli.main, capsys, "--instances", LABELLED, "--out", tmp_path / "file" / "d")
    assert_one_error_line(code, err, 2, "--out")


def test_names_cannot_break_text_output(tmp_path, capsys):
    forged = dict(VALID, name="a\nb: method=astar cost=0 optimal=yes")
    path = tmp_path / "forged.json"
    path.write_text(json.dumps(forged))
    code, out, _ = cli_call(capsys, "solve", path, "--method", "naive")
    assert code == 0 and len(out.splitlines()) == 1 and "a\\nb" in out
    path.write_text(json.dumps(dict(VALID, name="\ud800")))
    code, _, err = cli_call(capsys, "solve", path, "--method", "naive")
    assert_one_error_line(code, err, 2, "name", "surrogate")


def test_duplicate_keys_and_truncated_documents(tmp_path, capsys):
    text = json.dumps(VALID)
    dup = tmp_path / "dup.json"
    dup.write_text(text[:-1] + ', "support_cost": 5.0}')
    code, _, err = cli_call(capsys, "solve", dup)
    assert_one_error_line(code, err, 2, "duplicate key 'support_cost'")
    pretty = json.dumps(VALID, indent=2).splitlines()
    cut = tmp_path / "cut.json"
    cut.write_text("\n".join(pretty[: len(pretty) - 3]) + "\n")
    code, _, err = cli_call(capsys, "solve", cut)
    assert_one_error_line(code, err, 2, "invalid JSON", f"line {len(pretty) - 3}")


def test_atomic_writes_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        os.umask(0o077)
        atomic_write_text(tmp_path / "b.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o600


def test_a_report_is_its_table_and_the_json_beside_it_and_a_failed_dump_leaves_neither(tmp_path):
    import json

    from gnncoord.files import write_report

    write_report(tmp_path / "speed.md", "| a |\n", {"rates": [1.5]})
    assert (tmp_path / "speed.md").read_text() == "| a |\n"
    assert json.loads((tmp_path / "speed.json").read_text()) == {"rates": [1.5]}
    with pytest.raises(TypeError):
        write_report(tmp_path / "bad.md", "| b |\n", {"rates": object()})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["speed.json", "speed.md"]


# ---------------------------------------------------------------------- interrupts
def test_interrupt_while_drawing_the_report_leaves_no_files(tmp_path, monkeypatch):
    from gnncoord import evaluation, plots

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "report_figures", interrupted)
    monkeypatch.setattr(evaluation, "markdown_table", lambda summary: "table")
    with pytest.raises(KeyboardInterrupt):
        evaluation.write_report(tmp_path / "out", {}, [{"index": 0}], [])
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())


def test_evaluate_interrupt_is_one_error_line(capsys, monkeypatch):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluate_cli, "run", interrupted)
    old = signal.getsignal(signal.SIGINT)
    try:
        code, _, err = call_main(evaluate_cli.main, capsys, "--instances", LABELLED)
    finally:
        signal.signal(signal.SIGINT, old)
    assert_one_error_line(code, err, 130, "interrupted")


def test_sigterm_inside_terminate_as_interrupt_is_a_ctrl_c_and_the_handler_comes_back():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        with terminate_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler runs at the next bytecode; never reached
    assert signal.getsignal(signal.SIGTERM) is before
    seen = []

    def off_the_main_thread():
        with terminate_as_interrupt():  # handlers belong to the main thread: a no-op here, not a ValueError
            seen.append(signal.getsignal(signal.SIGTERM))

    thread = threading.Thread(target=off_the_main_thread)
    thread.start()
    thread.join()
    assert seen == [before]


def test_a_stoppable_main_turns_sigterm_into_one_line_and_exit_130(capsys):
    @stops_on_interrupt("rows kept; continue with --resume")
    def main(seconds):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(seconds)
        return 0

    before, ctrl_c = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    try:
        assert main(5) == 130
    finally:
        signal.signal(signal.SIGINT, ctrl_c)  # interrupted() ignores later Ctrl-Cs
    assert capsys.readouterr().err == "error: interrupted (rows kept; continue with --resume)\n"
    assert signal.getsignal(signal.SIGTERM) is before


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


# A terminal's Ctrl-C reaches the whole process group; `kill PID` the command alone; a batch system's stop
# (`kill -- -PGID`, a job scheduler's SIGTERM) the whole group again.
@pytest.mark.slow
@pytest.mark.parametrize("stop", [("group", signal.SIGINT), ("parent", signal.SIGTERM), ("group", signal.SIGTERM)],
                         ids=["ctrl-c", "sigterm-parent", "sigterm-group"])
def test_a_stopped_parallel_solve_prints_one_line_and_leaves_no_worker(tmp_path, deliverable_ctrl_c, stop):
    path = tmp_path / "many.jsonl"
    subprocess.run([sys.executable, "-m", "gnncoord", "generate", "--family", "grid", "--nodes", "100", "--agents",
                    "6", "--seed", "3", "--count", "400", "--out", path], check=True)
    # 400 instances: many of them are solved to optimality early, and the solve must still be running at 6 s
    proc = subprocess.Popen([sys.executable, "-m", "gnncoord", "solve", path, "--method", "subteam", "--time-limit",
                             "2", "--workers", "2", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    time.sleep(6)
    whom, signum = stop
    if whom == "group":
        os.killpg(proc.pid, signum)
    else:
        os.kill(proc.pid, signum)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert out == ""
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert [line for line in err.splitlines() if line.startswith("error:")] == ["error: interrupted"]
    deadline = time.monotonic() + 10
    while _group_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _group_alive(proc.pid), "a worker outlived the stopped command"


# ---------------------------------------------------------------------- fuzzing instance files
HOSTILE_VALUES = [None, True, -1, 0, 1.5, 10**400, "x", "\ud800", "", [], [[]], {}, {"u": 0}, [0, 1], "NaN",
                  1e308, -0.0, [None], "0"]
FIELDS = ["num_nodes", "edges", "risky_edges", "support_cost", "starts", "goals", "name", "positions"]


@st.composite
def hostile_instances(draw):
    d = json.loads(json.dumps(VALID))
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(FIELDS))
        # a fresh copy: one shared list put inside itself would be a circular document, not a JSON one
        value = copy.deepcopy(draw(st.sampled_from(HOSTILE_VALUES)))
        target = d
        if key in ("edges", "risky_edges", "starts", "goals") and d.get(key) and isinstance(d[key], list) \
                and draw(st.booleans()):
            target, key = d[key], draw(st.integers(0, len(d[key]) - 1))
            if isinstance(target[key], dict) and draw(st.booleans()):
                target, key = target[key], draw(st.sampled_from(sorted(target[key]) or ["u"]))
        target[key] = value
    text = json.dumps(d)
    if draw(st.booleans()):
        text = text[: draw(st.integers(0, len(text)))]
    return text


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=hostile_instances(), suffix=st.sampled_from([".json", ".jsonl"]))
def test_fuzzed_instance_files_never_trace_back(tmp_path, capsys, text, suffix):
    path = tmp_path / f"fuzz{suffix}"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    out_file = tmp_path / "out.png"
    for args in (["solve", path, "--method", "naive", "--json"], ["solve", path, "--method", "astar"],
                 ["render", path, "--out", out_file]):
        code, out, err = cli_call(capsys, *args)
        assert code in (0, 2), (args, err)
        if code == 2:
            assert_one_error_line(code, err, 2)
            assert out == ""
        out_file.unlink(missing_ok=True)


def test_integer_beyond_float_range_is_one_error_line(tmp_path, capsys):
    path = tmp_path / "huge.json"
    path.write_text(json.dumps(VALID)[:-1] .replace('"support_cost": 0.0', f'"support_cost": {10**400}') + "}")
    code, _, err = cli_call(capsys, "solve", path)
    assert_one_error_line(code, err, 2, "support_cost", "finite number", "401 characters")
