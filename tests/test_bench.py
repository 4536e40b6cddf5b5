"""The benchmark suite and its runner: seeded versioned cells, labels that are proofs, paired statistics,
rows that repeat exactly under work budgets (one process, two, and Ray), bad input as one error line."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gnncoord.bench_suite import (
    CALIBRATION_CELL,
    MAIN_CELLS,
    SUITE_FAMILIES,
    SUITE_NAME,
    SUITE_VERSION,
    draw,
    label,
    load_suite,
    make_suite,
)
from gnncoord.benchmarking import (
    BENCH_METHODS,
    TIMING_FIELDS,
    Budget,
    Run,
    instance_fingerprint,
    kept_limit,
    leader,
    pairs,
    parse_work_budget,
    run_one,
    summarise,
)
from gnncoord.dynamics import replay
from gnncoord.executor import ProcessExecutor, as_executor
from gnncoord.instance import InstanceError, load_instances, save_instances
from gnncoord.methods import solve
from gnncoord.solvers.bounds import baseline_lower_bound

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))
import bench  # noqa: E402
import budget_pairs  # noqa: E402


def without_timing(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]


# ---------------------------------------------------------------------- the suite
def test_the_suite_spans_the_cells_the_issue_asks_for():
    assert len(MAIN_CELLS) >= 8 and MAIN_CELLS[0] == (50, 8) and MAIN_CELLS[-1] == (2000, 128)
    assert {(1000, 64), (1000, 128), (2000, 128)} <= set(MAIN_CELLS)
    assert set(SUITE_FAMILIES) == {"roadmap", "grid", "random-paid", "voronoi"}


def test_a_draw_is_its_own_seed_and_names_the_suite():
    a, b = draw(50, 8, 5), draw(50, 8, 5)
    assert a.to_dict() == b.to_dict() and a.to_dict() != draw(50, 8, 6).to_dict()
    meta = a.meta
    assert (meta["suite"], meta["suite_version"], meta["cell"]) == (SUITE_NAME, SUITE_VERSION, "50x8")
    assert [draw(50, 8, i).meta["family"] for i in range(4)] == list(SUITE_FAMILIES)  # interleaved


def test_calibration_labels_are_proved_optima_above_the_baseline_bound():
    inst = draw(*CALIBRATION_CELL, 3)
    line = label(inst, "calibration").meta
    assert line["optimal_cost"] == pytest.approx(solve(inst, "astar").cost)
    assert line["baseline_bound"] == pytest.approx(baseline_lower_bound(inst))
    assert line["baseline_bound"] <= line["lower_bound"] + 1e-9 == line["optimal_cost"] + 1e-9
    assert replay(inst, line["optimal_plan"]).cost == pytest.approx(line["optimal_cost"])
    main = label(draw(100, 16, 0), "main").meta
    assert main["lower_bound_method"] == "baseline" and main["lower_bound"] <= main["naive_cost"]


def test_the_shipped_suite_is_the_one_the_code_builds():
    shipped = load_suite(ROOT / "data" / "bench")
    assert len(shipped) >= 9 * 30
    calibration = [i for i in shipped if i.meta["role"] == "calibration"]
    assert len(calibration) >= 30 and all("optimal_cost" in i.meta for i in calibration)
    for inst in (calibration[7], next(i for i in shipped if i.meta["cell"] == "500x64")):
        fresh = draw(inst.num_nodes, inst.num_agents, inst.meta["index"], inst.meta["attempt"])
        assert {k: v for k, v in fresh.to_dict().items() if k in ("edges", "starts", "goals", "risky_edges")} == \
            {k: v for k, v in inst.to_dict().items() if k in ("edges", "starts", "goals", "risky_edges")}


def test_make_suite_writes_byte_identical_cells_and_resumes(tmp_path, monkeypatch):
    import gnncoord.bench_suite as suite

    monkeypatch.setattr(suite, "MAIN_CELLS", ((12, 2), (16, 3)))
    monkeypatch.setattr(suite, "CALIBRATION_CELL", (10, 2))
    a = list(make_suite(tmp_path / "a", per_family=1, engine=1))
    b = list(make_suite(tmp_path / "b", per_family=1, engine=2))
    assert [p.name for p in a] == [p.name for p in b] and a[-1].name == "README.md"
    for x, y in zip(a, b):
        assert x.read_bytes() == y.read_bytes()
    assert "| 16x3 | main | 4 |" in a[-1].read_text()
    again = list(make_suite(tmp_path / "a", per_family=1, engine=1, resume=True))
    assert [p.name for p in again] == ["README.md"]  # every cell complete: nothing labelled again


def test_gzip_instance_files_round_trip_and_bad_ones_are_input_errors(tmp_path):
    insts = [draw(50, 8, i) for i in range(2)]
    save_instances(tmp_path / "x.jsonl.gz", insts)
    assert [i.to_dict() for i in load_instances(tmp_path / "x.jsonl.gz")] == [i.to_dict() for i in insts]
    (tmp_path / "bad.jsonl.gz").write_bytes(b"not gzip at all")
    with pytest.raises(InstanceError, match="bad.jsonl.gz: cannot read"):
        load_instances(tmp_path / "bad.jsonl.gz")


# ---------------------------------------------------------------------- statistics
def test_the_kept_limit_is_specs():
    assert kept_limit(1.1, 1.0) and not kept_limit(1.11, 1.0) and kept_limit(10.55, 10.0)


@pytest.mark.parametrize("text, words", [("w1", "LABEL:METHOD=N"), ("w1:nope=3", "nope"),
                                         ("w1:subteam=0", "finite number > 0"), ("w1:naive=3", "no work limit")])
def test_bad_work_budgets_say_what_is_wrong(text, words):
    with pytest.raises(ValueError, match=words):
        parse_work_budget(text)


def rows_of(costs: dict[str, list[float]], cell="10x2", budget="1s") -> list[dict]:
    out = []
    for method, values in costs.items():
        for i, c in enumerate(values):
            out.append({"source": "s", "position": i, "cell": cell, "method": method,
                        "budget": "-" if method == "naive" else budget, "cost": c, "lower_bound": 1.0,
                        "trace": [[0.0, c]], "time_limit_s": 1.0, "kept_limit": True, "time_to_best_s": 0.0,
                        "time_to_first_s": 0.0, "optimal": False})
    return out


def test_a_leader_is_named_only_when_its_paired_interval_excludes_one():
    n = 30
    clear = rows_of({"naive": [2.0] * n, "a": [1.00 + 0.001 * i for i in range(n)],
                     "b": [1.02 + 0.001 * i for i in range(n)]})
    bounds = {("s", i): 1.0 for i in range(n)}
    summary = summarise(clear, bounds)
    assert summary[("10x2", "a", "1s")].gap.estimate < summary[("10x2", "b", "1s")].gap.estimate
    pl = pairs(clear, "10x2", "1s", ["naive", "a", "b"])
    ab = next(p for p in pl if (p.a, p.b) == ("a", "b"))
    assert ab.ratio.high < 1 and (ab.wins, ab.ties, ab.losses) == (n, 0, 0)
    assert leader(summary, pl, "10x2", "1s", ["a", "b"]) == ("a", "clear")
    noisy = rows_of({"a": [1.0 + (0.05 if i % 2 else -0.05) for i in range(n)],
                     "b": [1.0 + (-0.05 if i % 2 else 0.05) for i in range(n)]})
    summary = summarise(noisy, bounds)
    best, sure = leader(summary, pairs(noisy, "10x2", "1s", ["a", "b"]), "10x2", "1s", ["a", "b"])
    assert sure == "tie" and "=" in best


# ---------------------------------------------------------------------- reproducible rows
@pytest.fixture(scope="module")
def small_runs():
    lines = [draw(50, 8, i).to_dict() for i in range(3)]
    work = (("subteam", 15), ("focal", 2000), ("gnn-lns", 15), ("gnn-beam", 60), ("astar", 300), ("mip", 0.3))
    budget = Budget("w", "work", work=work)
    return [Run(line, "small", i, m, budget, str(ROOT / "models" / "default"), "test", "here")
            for i, line in enumerate(lines) for m, _ in work]


def test_rows_under_a_work_budget_repeat_exactly_in_one_process_and_on_two(small_runs):
    serial = [run_one(r) for r in small_runs]
    with as_executor(ProcessExecutor(2)) as engine:
        parallel = engine.map(run_one, small_runs, progress=False)
    assert without_timing(serial) == without_timing(parallel)
    planned = [r for r in serial if r["cost"] is not None]
    # CP-SAT checks its deterministic time between its own steps: it may pass the limit by a step (0.302 of 0.3)
    assert all(r["work_used"] <= r["work_limit"] * (1.05 if r["method"] == "mip" else 1) + 1e-9
               for r in planned if r["work_used"] is not None)
    assert {r["method"] for r in planned} >= {"subteam", "focal", "gnn-lns", "gnn-beam", "mip"}
    assert all("work budget of 300 node expansions" in r["error"] for r in serial if r["cost"] is None)
    assert {r["work_unit"] for r in serial} >= {"LNS steps", "node expansions", "CP-SAT deterministic time"}


@pytest.mark.ray
def test_rows_under_a_work_budget_are_the_same_on_ray(small_runs):
    pytest.importorskip("ray")
    from gnncoord.executor import RayExecutor

    local = [run_one(r) for r in small_runs]
    with RayExecutor("local", cpus=2) as engine:
        on_ray = engine.map(run_one, small_runs, progress=False)
    assert without_timing(on_ray) == without_timing(local)


# ---------------------------------------------------------------------- the runner
def test_the_runner_scores_any_file_writes_its_report_and_resumes(tmp_path, capsys):
    path = tmp_path / "mine.jsonl"
    save_instances(path, [dataclasses.replace(draw(50, 8, i), meta={}) for i in range(4)])  # unlabelled
    flags = ["--instances", str(path), "--methods", "subteam,focal", "--budgets", "0.3",
             "--work", "w:subteam=10,focal=500", "--workers", "1", "--out", str(tmp_path / "out"), "--name", "t"]
    assert bench.main(flags) == 0
    text = (tmp_path / "out" / "t.md").read_text()
    assert "## Budget 0.3s" in text and "## Budget w" in text and "### Leaderboard at w" in text
    rows = [json.loads(x) for x in (tmp_path / "out" / "t.jsonl").read_text().splitlines()]
    assert len(rows) == 4 * (1 + 2 + 2)  # naive once; subteam and focal at both budgets
    assert all(r["kept_limit"] for r in rows if r["budget"] == "0.3s")
    assert (tmp_path / "out" / "t_0.3s.png").stat().st_size > 1000
    assert bench.main([*flags, "--resume"]) == 0  # nothing left to run
    again = [json.loads(x) for x in (tmp_path / "out" / "t.jsonl").read_text().splitlines()]
    assert len(again) == len(rows)
    capsys.readouterr()


def test_a_bench_stopped_by_sigterm_keeps_its_rows_and_resumes(tmp_path, capsys):
    path = tmp_path / "mine.jsonl"
    save_instances(path, [draw(50, 8, i) for i in range(8)])
    rows_path = tmp_path / "out" / "t.jsonl"
    flags = ["--instances", str(path), "--methods", "subteam", "--budgets", "1", "--workers", "2",
             "--out", str(tmp_path / "out"), "--name", "t"]
    proc = subprocess.Popen([sys.executable, str(ROOT / "experiments" / "bench.py"), *flags],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not rows_path.exists() or len(rows_path.read_text().splitlines()) < 4):
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)  # `kill PID`, or a batch system's stop
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    assert [x for x in err.splitlines() if x.startswith("error:")] == [
        "error: interrupted (the finished runs are kept in the rows file; continue with --resume)"]
    kept = [json.loads(x) for x in rows_path.read_text().splitlines()]
    assert 4 <= len(kept) < 16 and not (tmp_path / "out" / "t.md").exists()
    assert bench.main([*flags, "--resume"]) == 0
    rows = [json.loads(x) for x in rows_path.read_text().splitlines()]
    assert len(rows) == 16 and rows[:len(kept)] == kept  # naive and subteam per instance, the kept ones first
    capsys.readouterr()


def test_resume_runs_again_where_the_file_now_holds_another_instance(tmp_path, capsys):
    path = tmp_path / "mine.jsonl"
    save_instances(path, [draw(50, 8, i) for i in range(2)])
    flags = ["--instances", str(path), "--methods", "subteam", "--work", "w:subteam=5", "--workers", "1",
             "--out", str(tmp_path / "out"), "--name", "t", "--budgets"]  # the work budget alone
    assert bench.main(flags) == 0
    first = [json.loads(x) for x in (tmp_path / "out" / "t.jsonl").read_text().splitlines()]
    save_instances(path, [draw(50, 8, 2), draw(50, 8, 1)])  # position 0 redrawn, position 1 the same
    assert bench.main([*flags, "--resume"]) == 0
    assert "2 kept rows measured another instance" in capsys.readouterr().err
    rows = [json.loads(x) for x in (tmp_path / "out" / "t.jsonl").read_text().splitlines()]
    assert len(rows) == len(first) == 4  # naive and subteam per instance, none doubled
    at_zero = {r["fingerprint"] for r in rows if r["position"] == 0}
    assert at_zero == {instance_fingerprint(draw(50, 8, 2).to_dict())}
    assert [r for r in rows if r["position"] == 1] == [r for r in first if r["position"] == 1]


@pytest.mark.parametrize("flags, words", [
    (["--methods", "nope"], "--methods"), (["--budgets", "0"], "--budgets"), (["--work", "w1:subteam"], "--work"),
    (["--suite", "/nonexistent"], "/nonexistent"), (["--instances", "/nonexistent.jsonl"], "no such file"),
    (["--only", "7s=50x8"], "--only"), (["--checkpoint", "/nowhere", "--methods", "gnn-lns"], "--checkpoint"),
])
def test_bad_runner_input_exits_2_with_one_error_line(flags, words, tmp_path, capsys):
    assert bench.main([*flags, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and words in err[0]


def test_every_bench_method_is_a_registered_method():
    from gnncoord.methods import METHODS

    assert all(solver in METHODS for solver, _ in BENCH_METHODS.values())


def test_budget_pairs_pairs_one_method_across_two_budgets_instance_by_instance(tmp_path, capsys):
    def row(position, budget, cost, method="alns"):
        return {"source": "s.jsonl", "position": position, "cell": "50x8", "method": method, "budget": budget,
                "cost": cost}

    short = [row(i, "10s", 10.0 + i) for i in range(6)] + [row(0, "10s", 1.0, method="subteam")]
    long = [row(i, "60s", 9.0 + i) for i in range(5)]  # one instance without a long run: left out
    (tmp_path / "a.jsonl").write_text("".join(json.dumps(r) + "\n" for r in short))
    (tmp_path / "b.jsonl").write_text("".join(json.dumps(r) + "\n" for r in long))
    assert budget_pairs.main([str(tmp_path / "a.jsonl"), str(tmp_path / "b.jsonl"), "--method", "alns",
                              "--budgets", "10s", "60s"]) == 0
    out = capsys.readouterr().out
    assert "| 50x8 | 5 | **0." in out and "| 5 / 0 / 0 |" in out
    assert budget_pairs.main([str(tmp_path / "a.jsonl"), "--method", "alns", "--budgets", "10s", "60s"]) == 2
    assert capsys.readouterr().err.startswith("error: no instance has alns rows at both 10s and 60s")


def test_budget_pairs_against_pairs_two_runs_of_one_method_at_one_budget(tmp_path, capsys):
    def row(position, cost):
        return {"source": "s.jsonl", "position": position, "cell": "500x64", "method": "gnn", "budget": "1s",
                "cost": cost}

    (tmp_path / "old.jsonl").write_text("".join(json.dumps(row(i, 10.0)) + "\n" for i in range(6)))
    # the new checkpoint is dearer on every instance: its ratio over the old one is above 1, all losses
    (tmp_path / "new.jsonl").write_text("".join(json.dumps(row(i, 11.0 + i)) + "\n" for i in range(6)))
    assert budget_pairs.main([str(tmp_path / "old.jsonl"), "--against", str(tmp_path / "new.jsonl"),
                              "--method", "gnn", "--budgets", "1s"]) == 0
    out = capsys.readouterr().out
    assert "| 500x64 | 6 | **1." in out and "| 0 / 0 / 6 |" in out
    # the same file on both sides ties everywhere
    assert budget_pairs.main([str(tmp_path / "old.jsonl"), "--against", str(tmp_path / "old.jsonl"),
                              "--method", "gnn", "--budgets", "1s"]) == 0
    assert "| 0 / 6 / 0 |" in capsys.readouterr().out
    assert budget_pairs.main([str(tmp_path / "old.jsonl"), "--method", "gnn", "--budgets", "1s"]) == 2
    assert capsys.readouterr().err.startswith("error: --budgets")


def test_budget_pairs_counts_an_instance_held_by_several_files_once_at_the_geometric_mean(tmp_path, capsys):
    def row(position, cost):
        return {"source": "s.jsonl", "position": position, "cell": "200x32", "method": "gnn", "budget": "w",
                "cost": cost}

    # two seeds of one recipe: costs 4 and 9 on every instance, geometric mean 6; the other recipe costs 6
    for name, cost in (("a1", 4.0), ("a2", 9.0), ("b", 6.0)):
        (tmp_path / f"{name}.jsonl").write_text("".join(json.dumps(row(i, cost)) + "\n" for i in range(4)))
    assert budget_pairs.main([str(tmp_path / "b.jsonl"), "--against", str(tmp_path / "a1.jsonl"),
                              str(tmp_path / "a2.jsonl"), "--method", "gnn", "--budgets", "w"]) == 0
    assert "| 200x32 | 4 | 1.000 [1.000, 1.000] | 0 / 4 / 0 |" in capsys.readouterr().out
