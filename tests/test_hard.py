"""The hard regime end to end: data/hard labels, its CLI, the experiment script, astar's bounded restart, the demo."""

import json
import sys
from pathlib import Path

import pytest
from bruteforce import brute_force_optimum
from hypothesis import HealthCheck, given, settings
from test_cli import assert_one_error_line, call
from test_solvers import tiny_instances

from gnncoord import load_instances
from gnncoord.dynamics import replay
from gnncoord.families import generate_family
from gnncoord.hard_datasets import hard_cell_seed, hard_instances, label_hard
from gnncoord.methods import BudgetExceeded, solve
from gnncoord.solvers import astar

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))
import hard_regime  # noqa: E402


# ---------------------------------------------------------------------- data/hard
def test_hard_cells_are_seeded_and_cover_every_family():
    a = [i.to_dict() for i in hard_instances(50, 8, hard_cell_seed(50, 8))]
    b = [i.to_dict() for i in hard_instances(50, 8, hard_cell_seed(50, 8))]
    assert a == b and [d["family"] for d in a] == ["roadmap", "grid", "random-paid"]
    assert all(len(set(d["goals"])) > 1 for d in a) and a[2]["support_cost"] > 0


def test_labels_are_proofs_and_plans():
    inst = generate_family("roadmap", 30, 6, seed=2)
    line = label_hard(inst, budget=0.5).meta
    best = replay(inst, line["best_plan"])
    assert best.reached and best.cost == pytest.approx(line["best_cost"])
    assert line["lower_bound"] <= line["best_cost"] + 1e-9 <= line["naive_cost"] + 2e-9
    assert line["label_budget_s"] == 0.5 and line["best_budget_s"] == 0.5
    for label in line["labels"].values():  # every method's bound is a proof against the best plan
        assert label["lower_bound"] is None or label["lower_bound"] <= line["best_cost"] + 1e-9
    if "optimal_cost" in line:
        assert line["optimal_cost"] == pytest.approx(solve(inst, "astar").cost)


def test_small_instance_label_is_proved_optimal():
    inst = generate_family("grid", 12, 3, seed=1)
    line = label_hard(inst, budget=5).meta
    assert line["optimal_cost"] == pytest.approx(solve(inst, "astar").cost)
    assert line["lower_bound_method"] == "astar"


def test_make_eval_set_hard_writes_labelled_cells(tmp_path, capsys):
    code, out, err = call(capsys, "make-eval-set", "--hard", "--nodes", 20, "--agents", 3, "--label-budget", 0.3,
                          "--workers", 1, "--out-dir", tmp_path)
    assert code == 0, err
    (path,) = tmp_path.glob("hard_n20_a3_s*.jsonl")
    lines = load_instances(path)
    assert len(lines) == 3 and all("lower_bound" in i.meta and "best_cost" in i.meta for i in lines)
    code, _, err = call(capsys, "make-eval-set", "--hard", "--nodes", 3, "--out-dir", tmp_path)
    assert_one_error_line(code, err, 2, "--nodes")


def test_resume_keeps_complete_cells(tmp_path, capsys):
    flags = ["make-eval-set", "--hard", "--nodes", 12, "--agents", 2, "--label-budget", 0.2, "--workers", 1,
             "--out-dir", tmp_path]
    assert call(capsys, *flags)[0] == 0
    (path,) = tmp_path.glob("hard_*.jsonl")
    path.write_text(path.read_text() + "")  # same content, new mtime
    before = path.stat().st_mtime_ns
    assert call(capsys, *flags, "--resume")[0] == 0
    assert path.stat().st_mtime_ns == before


def test_paid_support_with_a_crowd_stops_astar_instead_of_exhausting_memory():
    # 64 agents on 50 nodes with paid support: some joint states have astronomically many
    # supported steps. astar must give up cleanly (exit 3), the anytime methods keep their plans.
    inst = hard_instances(50, 64, hard_cell_seed(50, 64))[2]
    with pytest.raises(BudgetExceeded, match="supported steps"):  # whole steps: too many to enumerate
        solve(inst, "astar", time_limit=60, decompose=False)
    with pytest.raises(BudgetExceeded) as stopped:  # one mover at a time: the clock stops it, with a bound
        solve(inst, "astar", time_limit=3)
    result = solve(inst, "focal", time_limit=2)
    assert result.cost <= solve(inst, "naive").cost + 1e-9
    assert stopped.value.lower_bound <= result.cost + 1e-9


# ---------------------------------------------------------------------- CLI bad input
@pytest.mark.parametrize("flags, words", [
    (["--method", "focal", "--weight", "0.5"], "--weight"),
    (["--method", "astar", "--weight", "2"], "--weight"),
    (["--method", "focal", "--time-limit", "0"], "--time-limit"),
    (["--method", "subteam", "--time-limit", "-1"], "--time-limit"),
])
def test_solve_rejects_bad_anytime_flags(tmp_path, capsys, flags, words):
    path = tmp_path / "inst.json"
    path.write_text(json.dumps(generate_family("grid", 12, 2, seed=0).to_dict()))
    code, out, err = call(capsys, "solve", path, *flags)
    assert_one_error_line(code, err, 2, words)
    assert out == ""


def test_unknown_family_and_overflowing_costs_exit_2(tmp_path, capsys):
    code, _, err = call(capsys, "generate", "--family", "maze", "--nodes", 10, "--agents", 2, "--seed", 0)
    assert_one_error_line(code, err, 2, "--family")
    path = tmp_path / "huge.json"
    path.write_text(json.dumps({"num_nodes": 2, "edges": [{"u": 0, "v": 1, "cost": 1e308}],
                                "starts": [0, 0], "goals": [1, 1]}))
    for method in ("astar", "focal"):
        code, _, err = call(capsys, "solve", path, "--method", method)
        assert_one_error_line(code, err, 2, "costs too large")


def test_anytime_solve_prints_bound_gap_and_time_to_best(tmp_path, capsys):
    path = tmp_path / "inst.json"
    path.write_text(json.dumps(generate_family("roadmap", 40, 5, seed=1).to_dict()))
    code, out, err = call(capsys, "solve", path, "--method", "focal", "--weight", "1.5", "--time-limit", "5", "--json")
    assert code == 0, err
    record = json.loads(out)
    assert record["lower_bound"] <= record["cost"] and record["proved_gap"] <= 1.5 + 1e-9
    assert 0 <= record["time_to_best_s"] <= record["time_s"]


# ---------------------------------------------------------------------- astar behind an upper bound
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tiny_instances())
def test_astar_restart_behind_a_weighted_plan_stays_exact(inst):
    original = astar.INCUMBENT_AFTER_EXPANSIONS
    astar.INCUMBENT_AFTER_EXPANSIONS = 2  # take the restart path even on tiny instances
    try:
        result = solve(inst, "astar")
    finally:
        astar.INCUMBENT_AFTER_EXPANSIONS = original
    assert result.cost == pytest.approx(brute_force_optimum(inst), abs=1e-9)


def test_astar_restart_matches_plain_astar_on_larger_instances():
    for seed in range(3):
        inst = generate_family("roadmap", 30, 5, seed=seed)
        plain = solve(inst, "astar", incumbent=False)
        bounded = solve(inst, "astar")
        assert bounded.cost == pytest.approx(plain.cost, abs=1e-9)


# ---------------------------------------------------------------------- experiment and demo
def test_hard_regime_experiment_writes_its_table_figure_and_resumes(tmp_path, capsys):
    data = tmp_path / "hard"
    call(capsys, "make-eval-set", "--hard", "--nodes", 16, "--agents", 3, "--label-budget", 0.2, "--workers", 1,
         "--out-dir", data)
    flags = ["--data", str(data), "--budgets", "0.2", "0.4", "--only", "0.4=16x3", "--methods", "naive,astar,focal",
             "--workers", "1", "--figure-budget", "0.4", "--out", str(tmp_path / "out")]
    assert hard_regime.main(flags) == 0
    text = (tmp_path / "out" / "hard_regime.md").read_text()
    assert "## Budget 0.2 s" in text and "| 16x3 |" in text
    assert (tmp_path / "out" / "hard_regime.png").stat().st_size > 1000
    rows = hard_regime.load_rows(tmp_path / "out" / "hard_regime.csv")
    assert len(rows) == 3 * (1 + 2 + 2)  # naive once, astar and focal at both budgets
    assert hard_regime.main([*flags, "--resume"]) == 0  # nothing left to run, same rows
    assert len(hard_regime.load_rows(tmp_path / "out" / "hard_regime.csv")) == len(rows)


@pytest.mark.parametrize("flags", [["--methods", "nope"], ["--budgets", "0"], ["--data", "/nonexistent"]])
def test_hard_regime_bad_flags_exit_2(flags, capsys, tmp_path):
    assert hard_regime.main([*flags, "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("error: ")


@pytest.mark.slow
def test_demo_shows_every_method_with_failures_as_rows(tmp_path, capsys):
    from gnncoord.demo import run_demo
    from gnncoord.methods import METHODS

    rows = run_demo(out_dir=tmp_path, time_limit=1.0)
    out = capsys.readouterr().out
    assert {r["method"] for r in rows} == set(METHODS)
    assert len(rows) == 5 * len(METHODS)
    assert any("error" in r for r in rows)  # cjsg refuses 3 agents: shown, not dropped
    for method in ("focal", "subteam", "mip"):
        assert method in out
    assert (tmp_path / "instance.png").exists() and (tmp_path / "results.json").exists()


def test_work_limited_labels_repeat_exactly():
    inst = generate_family("grid", 30, 5, seed=3)
    work = {"astar": 300, "focal": 500, "subteam": 8, "mip": 0.3}

    def label_of():
        line = label_hard(inst, budget=60, work=work).meta
        return {k: v for k, v in line.items() if k != "labels"}, {
            m: {k: v for k, v in lab.items() if not k.endswith("_s")} for m, lab in line["labels"].items()}

    first, second = label_of(), label_of()
    assert first == second and first[0]["label_work"] == work
    assert all(lab.get("work_limit") == work[m] for m, lab in first[1].items() if m in work and "error" not in lab)
