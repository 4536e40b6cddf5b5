"""The experiment scripts: bad flags exit 2 with one error line, and a small Table I run is complete."""

import csv
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from gnncoord import load_instances
from gnncoord.generator import generate
from gnncoord.instance import save_instances
from gnncoord.methods import solve

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
sys.path.insert(0, str(ROOT / "experiments"))
import bound_strength  # noqa: E402
import general_mlp  # noqa: E402
import seed_budgets  # noqa: E402
import table1  # noqa: E402


@pytest.mark.parametrize("flags, message", [
    (["--qlearning-overrides", "{bad json"], "--qlearning-overrides"),
    (["--qlearning-overrides", '{"initial_values": "optimistic"}'], "initial_values"),
    (["--qlearning-overrides", "[1, 2]"], "JSON object"),
    (["--ppo-overrides", '{"no_such_field": 1}'], "no_such_field"),
])
def test_table1_rejects_bad_overrides(flags, message, tmp_path, capsys):
    assert table1.main([*flags, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]
    assert not (tmp_path / "table1.csv").exists()


def test_seed_budgets_without_a_table_exits_2(tmp_path, capsys):
    assert seed_budgets.main(["--table", str(tmp_path / "missing.csv"), "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("error: ")


def test_small_table1_run_has_every_cell_and_passes_overrides(tmp_path):
    # stand-ins for the seed's 5-node graphs (../shared is not part of a clone), tagged as its file is
    graphs = tmp_path / "graphs.jsonl"
    save_instances(graphs, [generate(num_nodes=5, num_agents=a, density=d, seed=10 * a + i).with_meta(density=d)
                            for i, d in enumerate(("sparse", "moderate", "dense")) for a in (2, 3, 4)])
    flat = '{"initial_values": "flat", "max_episodes": 3, "min_episodes": 10}'
    assert table1.main(["--graphs", str(graphs), "--methods", "naive,astar,qlearning", "--out", str(tmp_path),
                        "--qlearning-overrides", flat]) == 0
    rows = list(csv.DictReader(open(tmp_path / "table1.csv")))
    assert {(r["density"], r["agents"], r["method"]) for r in rows} == {
        (d, str(a), m) for d in ("sparse", "moderate", "dense") for a in (2, 3, 4) for m in ("naive", "astar", "qlearning")}
    assert all(r["status"] == "ok" and float(r["optimality"]) == 1.0 for r in rows if r["method"] == "astar")
    # three flat-initialised episodes cannot reach the goals of every cell (no plan: a budget error, the
    # seed's "--"): the overrides got through
    assert any(r["status"] == "budget" for r in rows if r["method"] == "qlearning")
    assert "--qlearning-overrides" in (tmp_path / "table1.md").read_text()


def test_table1_markdown_shows_only_the_methods_run():
    rows = [{"density": "sparse", "nodes": 5, "agents": 2, "method": m, "status": "ok", "time_s": 0.5,
             "optimality": 1.0, "published_time_s": table1.published("sparse", 5, 2, m)} for m in ("astar", "qlearning")]
    header = table1.markdown(rows, None, 0.0).splitlines()[0]
    assert header == "| graph | nodes | A* 2 | Q 2 | Q 2 pub |"
    assert [line.split("**")[1] for line in table1.summary(rows)] == ["astar", "qlearning"]


def test_general_mlp_needs_a_labelled_set_for_every_cell(tmp_path, capsys):
    assert general_mlp.main(["--nodes", "7", "--data", str(DATA), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "n7_a2_sparse" in err[0]


def test_general_mlp_scores_every_instance_of_the_set(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    lines = next(DATA.glob("n5_a2_moderate_s*.jsonl")).read_text().splitlines()[:3]
    (data / "n5_a2_moderate_s1.jsonl").write_text("\n".join(lines) + "\n")
    assert general_mlp.main(["--nodes", "5", "--densities", "moderate", "--total-timesteps", "512", "--jobs", "1",
                             "--data", str(data), "--out", str(tmp_path), "--name", "g"]) == 0
    [row] = list(csv.DictReader(open(tmp_path / "g.csv")))
    instances = load_instances(data / "n5_a2_moderate_s1.jsonl")
    naive = sum(inst.meta["optimal_cost"] / solve(inst, "naive").cost for inst in instances) / 3
    assert row["instances"] == "3" and row["global_step"] == "512"
    assert float(row["naive_optimality"]) == pytest.approx(naive)
    assert 0.0 <= float(row["optimality"]) <= 1.0 and float(row["success"]) in (0.0, 1 / 3, 2 / 3, 1.0)


@pytest.mark.slow
def test_general_mlp_compare_over_seeds_reports_mean_spread_and_every_seed(tmp_path):
    seeddist = tmp_path / "seeddist"
    seeddist.mkdir()
    lines = (DATA / "seeddist" / "seeddist_n5_a2_x200_s50005.jsonl").read_text().splitlines()[:4]
    (seeddist / "seeddist_n5_a2_x4_s1.jsonl").write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    argv = ["--compare", "--nodes", "5", "--learners", "ppo-mlp", "--train-seconds", "2", "--seeds", "0", "1",
            "--jobs", "1", "--seeddist", str(seeddist), "--data", str(tmp_path / "none"), "--out", str(out),
            "--name", "g"]
    assert general_mlp.main(argv) == 0
    rows = [r for r in csv.DictReader(open(out / "g.csv")) if r["method"] == "ppo-mlp"]
    assert sorted(r["seed"] for r in rows) == ["0", "1"]
    values = [float(r["optimality"]) for r in sorted(rows, key=lambda r: r["seed"])]
    mean = sum(values) / 2
    report = (out / "g.md").read_text()
    assert "2 training seeds (0, 1)" in report
    assert f"{mean:.3f} ± {abs(values[0] - values[1]) / 2 ** 0.5:.3f} ({values[0]:.3f}, {values[1]:.3f})" in report
    assert general_mlp.main(["--summarize", "g=two seeds", "--summary-nodes", "5", "--out", str(out),
                             "--name", "h"]) == 0
    table = (out / "h.md").read_text()
    assert "| two seeds | [g](g.md) | 2 |" in table and f"{values[0]:.3f}, {values[1]:.3f}" in table
    assert general_mlp.main(["--seeds", "0", "1", "--nodes", "5"]) == 2


def test_bound_strength_reports_the_detour_bound_against_the_baseline_and_the_optimum(tmp_path, capsys):
    from gnncoord.families import generate_family

    instances = [generate_family("grid", 16, 2, seed=s) for s in range(3)]
    labelled = [inst.with_meta(optimal_cost=solve(inst, "astar").cost) for inst in instances]
    path = tmp_path / "cell.jsonl"
    save_instances(path, labelled)
    assert bound_strength.main([str(path)]) == 0
    row = capsys.readouterr().out.splitlines()[-1].split(" | ")
    assert row[0] == "| cell.jsonl" and row[1] == "3"
    ratio, slack_base, slack_detour = float(row[2].split()[0]), float(row[3]), float(row[4])
    assert ratio >= 1.0 and 0.0 <= slack_detour <= slack_base + 1e-12
    assert bound_strength.main([str(tmp_path / "missing.jsonl")]) == 2
    assert capsys.readouterr().err.startswith("error: ")


def test_stopping_the_seed_runner_hands_every_run_ctrl_c_first(tmp_path):
    """stop_runs sends SIGINT to each run's own process group (train.py then saves last.pt and exits), and kills
    only what outlives the grace period."""
    import subprocess
    import time

    import training_seeds

    script = ("import signal, sys, time, pathlib\n"
              "def stop(*_):\n"
              f"    pathlib.Path({str(tmp_path / 'saved')!r}).write_text('x'); sys.exit(130)\n"
              "signal.signal(signal.SIGINT, stop)\n"
              f"pathlib.Path({str(tmp_path / 'up')!r}).write_text('x')\n"
              "time.sleep(60)\n")
    polite = subprocess.Popen([sys.executable, "-c", script], start_new_session=True)
    stubborn = subprocess.Popen([sys.executable, "-c", "import signal, time\nsignal.signal(signal.SIGINT, "
                                 "signal.SIG_IGN)\ntime.sleep(60)\n"], start_new_session=True)
    for _ in range(100):
        if (tmp_path / "up").exists():
            break
        time.sleep(0.1)
    time.sleep(0.5)
    training_seeds.stop_runs([(polite, "a"), (stubborn, "b")], grace_s=2.0)
    assert polite.returncode == 130 and (tmp_path / "saved").exists()
    assert stubborn.returncode == -9


def test_a_stopped_seed_runner_ends_with_one_error_line_and_exit_130(tmp_path, monkeypatch, capsys):
    import signal

    import training_seeds

    stopped = []

    def interrupted_loop(pending, running, runs, parallel, env):
        raise KeyboardInterrupt

    monkeypatch.setattr(training_seeds, "_train_loop", interrupted_loop)
    monkeypatch.setattr(training_seeds, "stop_runs", lambda running: stopped.append(running))
    ctrl_c = signal.getsignal(signal.SIGINT)
    try:
        with pytest.raises(SystemExit) as exc:
            training_seeds.train_all([("quick", 1)], tmp_path, parallel=1)
    finally:
        signal.signal(signal.SIGINT, ctrl_c)  # interrupted() ignores later Ctrl-Cs
    assert exc.value.code == 130 and stopped == [[]]
    assert capsys.readouterr().err.startswith("error: interrupted (every run saved its last iteration")


def test_recipes_are_compared_instance_by_instance_with_seeds_averaged():
    import training_seeds

    def run(values):
        return {group: {"optimality": float(np.mean(values)), "per_instance": list(values)}
                for group in training_seeds.EVAL_GROUPS}

    scored = {"new": {1: run([1.0, 0.9, 0.8, 1.0]), 2: run([1.0, 0.7, 0.8, 1.0])},
              "old": {1: run([1.0, 0.8, 0.6, 1.0]), 2: run([0.9, 0.8, 0.6, 1.0])}}
    lines = training_seeds.compare(scored, "new", "old")
    row = next(line for line in lines if line.startswith("| data/ |"))
    # seed-averaged per instance: new 1.0 0.8 0.8 1.0, old 0.95 0.8 0.6 1.0 -> differences 0.05 0 0.2 0
    cells = [c.strip() for c in row.split("|")]
    assert cells[2] == "4" and cells[3] == "+0.0625" and cells[5] == "2 / 0"
    assert cells[6] == "[+0.0250, +0.1000]"  # seed pairs: 0.925-0.85, 0.925-0.825, 0.875-0.85, 0.875-0.825
    scored["old"][1]["data/"].pop("per_instance")
    scored["old"][2]["data/"].pop("per_instance")
    assert "no per-instance scores" in " ".join(training_seeds.compare(scored, "new", "old"))


def test_training_seeds_eval_groups_are_parsed_and_bad_ones_named():
    import training_seeds

    assert training_seeds.parse_groups([]) == training_seeds.EVAL_GROUPS
    groups = training_seeds.parse_groups(["held=data/n5_a2_*.jsonl", "data/=data/n*_a*.jsonl"])
    assert list(groups) == ["held", "data/"]
    with pytest.raises(ValueError, match="expected NAME=GLOB"):
        training_seeds.parse_groups(["data/n5_a2_*.jsonl"])
    with pytest.raises(ValueError, match="no file matches"):
        training_seeds.parse_groups(["held=data/none_*.jsonl"])
    assert training_seeds.main(["--skip-training", "--eval", "held=nowhere/*.jsonl"]) == 2


def test_training_seeds_scores_a_group_a_run_lacks_and_keeps_it(tmp_path):
    import training_seeds

    from gnncoord.policy.checkpoint import save_checkpoint
    from gnncoord.policy.network import GNNPolicy, PolicyConfig
    from gnncoord.training.ppo import Args

    run = tmp_path / "runs" / "tiny_s1"
    run.mkdir(parents=True)
    save_checkpoint(run / "best.pt", GNNPolicy(PolicyConfig(hidden=8, layers=1)), None, Args(hidden=8, layers=1),
                    {"iteration": 0})
    (run / "score.json").write_text(json.dumps({"train_seconds": 1.0, "kept": {"optimality": 0.5}}))
    rel = os.path.relpath(run.parent, training_seeds.ROOT)
    assert training_seeds.main(["--presets", "tiny", "--seeds", "1", "--skip-training", "--runs", rel,
                                "--eval", "held=data/n5_a2_dense_*.jsonl"]) == 0
    kept = json.loads((run / "score.json").read_text())
    assert kept["kept"] == {"optimality": 0.5}  # what was there stays
    assert kept["held"]["instances"] == 50 and len(kept["held"]["per_instance"]) == 50
    # the final weights are scored apart, and the best checkpoint's scores stay as they were
    (run / "last.pt").write_bytes((run / "best.pt").read_bytes())
    assert training_seeds.main(["--presets", "tiny", "--seeds", "1", "--skip-training", "--runs", rel,
                                "--eval", "held=data/n5_a2_dense_*.jsonl", "--checkpoint", "last.pt"]) == 0
    last = json.loads((run / "score_last.json").read_text())
    assert last["held"]["per_instance"] == kept["held"]["per_instance"]
    assert json.loads((run / "score.json").read_text()) == kept


def test_a_run_on_uncommitted_code_says_so_in_its_commit(tmp_path, monkeypatch):
    import subprocess as sp

    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
    sp.run(["git", "init", "-q"], cwd=repo, check=True)
    (repo / "a.py").write_text("x = 1\n")
    sp.run(git + ["add", "a.py"], cwd=repo, check=True)
    sp.run(git + ["commit", "-qm", "a"], cwd=repo, check=True)
    monkeypatch.setattr(table1, "ROOT", repo)
    clean = table1.current_commit()
    assert clean and "+" not in clean and clean != "unknown"
    (repo / "b.py").write_text("untracked files do not count\n")
    assert table1.current_commit() == clean
    (repo / "a.py").write_text("x = 2\n")
    assert table1.current_commit() == clean + "+uncommitted"


def _training_speed_ab():
    import importlib.util

    spec = importlib.util.spec_from_file_location("training_speed_ab", ROOT / "benchmarks" / "training_speed_ab.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _fake_checkout(path, quick_rate: float, cell_rate: float):
    """A checkout whose policy_speed.py writes fixed rates (and records the order it was run in)."""
    (path / "benchmarks").mkdir(parents=True)
    (path / "benchmarks" / "policy_speed.py").write_text(f"""
import json, sys
from pathlib import Path
out = Path(sys.argv[sys.argv.index("--out") + 1])
threads = sys.argv[sys.argv.index("--sps-threads") + 1].split(",")
with open({str(path.parent / "order.txt")!r}, "a") as log:
    log.write({path.name!r} + "\\n")
out.with_suffix(".json").write_text(json.dumps({{"sps": {{t: {{"1": {quick_rate} * int(t)}} for t in threads}},
                                                 "sized_sps": {{"16x100": {{"1": {cell_rate}}}}}}}))
""")
    return path


def test_training_speed_ab_alternates_the_checkouts_and_reports_each_ratio(tmp_path, capsys):
    module = _training_speed_ab()
    base, new = _fake_checkout(tmp_path / "base", 100.0, 40.0), _fake_checkout(tmp_path / "new", 150.0, 50.0)
    out = tmp_path / "ab.md"
    assert module.main(["--base", str(base), "--new", str(new), "--rounds", "3", "--out", str(out)]) == 0
    assert (tmp_path / "order.txt").read_text().split() == ["base", "new", "new", "base", "base", "new"]
    text = out.read_text()
    assert "| quick, 1 thread | 100 | 150 | 1.50 x | 1.50-1.50 |" in text
    assert "| quick, 2 threads | 200 | 300 | 1.50 x |" in text
    assert "| 16x100 | 40 | 50 | 1.25 x |" in text
    assert json.loads(out.with_suffix(".json").read_text())["runs"]["16x100"]["ratios"] == [1.25] * 3


def test_training_speed_ab_rejects_a_folder_that_is_not_a_checkout(tmp_path, capsys):
    module = _training_speed_ab()
    assert module.main(["--base", str(tmp_path), "--new", str(ROOT)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --base") and "not a gnncoord checkout" in err[0]


def test_naive_losses_scores_every_plan_and_names_bad_input(tmp_path, capsys):
    import naive_losses

    instances = [generate(num_nodes=8, num_agents=3, density="moderate", seed=s) for s in range(3)]
    labelled = tmp_path / "set.jsonl"
    save_instances(labelled, [inst.with_meta(optimal_cost=solve(inst, "astar").cost) for inst in instances])
    out = tmp_path / "losses.md"
    assert naive_losses.main(["--instances", str(labelled), "--out", str(out)]) == 0
    assert " of 3 plans are worse than naive" in out.read_text()
    data = json.loads(out.with_suffix(".json").read_text())
    assert data["instances"] == 3 and all(r["excess"] > 0 for r in data["rows"])
    capsys.readouterr()
    unlabelled = tmp_path / "raw.jsonl"
    save_instances(unlabelled, instances)
    assert naive_losses.main(["--instances", str(unlabelled)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no optimal_cost" in err and err.count("\n") == 1
    assert naive_losses.main(["--instances", str(tmp_path / "none*.jsonl")]) == 2
    assert capsys.readouterr().err.startswith("error: ")


def test_decode_rules_pairs_every_rule_with_the_first_on_every_set_and_names_bad_input(tmp_path, capsys):
    import decode_rules

    instances = [generate(num_nodes=8, num_agents=3, density="dense", seed=s) for s in range(4)]
    labelled = tmp_path / "set.jsonl"
    save_instances(labelled, [inst.with_meta(optimal_cost=solve(inst, "astar").cost) for inst in instances])
    out = tmp_path / "rules.md"
    assert decode_rules.main(["--set", f"tiny={labelled}", "--rules", "plain", "guard", "guard+cut",
                              "--out", str(out)]) == 0
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert [(r["set"], r["rule"], r["instances"]) for r in rows] == [("tiny", rule, 4) for rule in
                                                                     ("plain", "guard", "guard+cut")]
    plain = rows[0]
    assert plain["difference"] == 0 and plain["equal"] == 4
    for row in rows[1:]:
        assert row["better"] + row["equal"] + row["worse"] == 4
        assert row["low"] <= row["difference"] <= row["high"]
        assert row["difference"] == pytest.approx(row["optimality"] - plain["optimality"])
    assert "guard+cut" in out.read_text()
    capsys.readouterr()
    assert decode_rules.main(["--set", str(labelled)]) == 2  # no NAME=
    assert "NAME=PATTERN" in capsys.readouterr().err
    assert decode_rules.main(["--set", f"tiny={labelled}", "--rules", "plain", "guard+bogus"]) == 2
    assert "guard+bogus" in capsys.readouterr().err
    raw = tmp_path / "raw.jsonl"
    save_instances(raw, instances)
    assert decode_rules.main(["--set", f"raw={raw}"]) == 2
    assert "no optimal_cost" in capsys.readouterr().err


def test_optimum_gaps_sorts_every_plan_short_of_the_optimum_and_names_bad_input(tmp_path, capsys):
    import optimum_gaps

    from gnncoord.evaluation import evaluate_policy
    from gnncoord.policy.solver import load_policy

    labelled = Path(__file__).resolve().parents[1] / "data" / "n10_a2_moderate_s11102.jsonl"  # with optimal plans
    out = tmp_path / "gaps.md"
    assert optimum_gaps.main(["--instances", str(labelled), "--rule", "cut+support", "--out", str(out)]) == 0
    data = json.loads(out.with_suffix(".json").read_text())
    summary, rows = evaluate_policy(load_policy(), load_instances(labelled), cut_walks=True, support_pass=True)
    short = sum(r["optimality"] < 1 - 1e-9 for r in rows)
    assert short > 0 and sum(r["plans"] for r in data["by_kind"]) == short  # models/default misses a few
    assert [(r["agents"], r["density"], r["plans"]) for r in data["by_group"]] == [(2, "moderate", len(rows))]
    mean_gap = 1 - summary["mean_optimality"]
    assert sum(r["gap_share"] for r in data["by_kind"]) == pytest.approx(mean_gap)
    assert sum(r["gap_share"] for r in data["by_group"]) == pytest.approx(mean_gap)
    assert all(r["kind"].startswith("policy ") and " / optimum " in r["kind"] for r in data["by_kind"])
    capsys.readouterr()
    assert optimum_gaps.main(["--instances", str(labelled), "--rule", "bogus"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--rules" in err and err.count("\n") == 1
