"""``solve --method gnn``: the shipped policy as an anytime solver; ``--device`` on every policy command."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gnncoord.dynamics import replay
from gnncoord.instance import load_instances
from gnncoord.methods import solve, solve_many

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "n10_a3_dense_s12103.jsonl"


def run(*args, module=("-m", "gnncoord")):
    return subprocess.run([sys.executable, *module, *map(str, args)], capture_output=True, text=True, cwd=ROOT)


def one_error_line(result, code=2, *words):
    assert result.returncode == code, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in result.stderr, result.stderr
    for w in words:
        assert w in lines[0]


def test_solve_gnn_on_a_jsonl_prints_replayed_plans_with_bounds(tmp_path):
    instances = load_instances(DATA)[:6]
    path = tmp_path / "six.jsonl"
    path.write_text("".join(json.dumps(i.to_dict()) + "\n" for i in instances))
    result = run("solve", path, "--method", "gnn", "--json")
    assert result.returncode == 0, result.stderr
    records = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(records) == 6
    for inst, rec in zip(instances, records):
        assert rec["method"] == "gnn" and rec["optimal"] is False and rec["reached"]
        assert replay(inst, rec["plan"]).cost == pytest.approx(rec["cost"])
        assert rec["lower_bound"] <= rec["cost"] + 1e-9 and rec["cost"] >= inst.meta["optimal_cost"] - 1e-9
        assert rec["time_to_best_s"] is not None and rec["proved_gap"] >= 1.0


def test_batched_decoding_gives_the_same_plans_as_one_at_a_time():
    instances = load_instances(DATA)[:8]
    batched = solve_many(instances, "gnn")
    for inst, b in zip(instances, batched):
        assert solve(inst, "gnn").plan == b.plan


def test_a_time_limit_samples_and_never_returns_worse_than_greedy():
    from gnncoord.solvers.bounds import baseline_lower_bound

    # an instance whose greedy plan is not proved optimal by the bound (the search stops at a proof)
    candidates = load_instances(ROOT / "data" / "n30_a4_sparse_s10304.jsonl")
    inst = next(i for i in candidates if solve(i, "gnn").cost > baseline_lower_bound(i) + 1e-6)
    # 1.5 s: under a loaded parallel test run the 38-step greedy decode alone has taken 0.44 s
    result = solve(inst, "gnn", time_limit=1.5, seed=1)
    assert result.stats["samples"] > 0
    assert result.cost <= result.stats["greedy_cost"] + 1e-9
    assert result.time_s < 3.0


def test_torch_is_imported_only_on_the_gnn_path(tmp_path):
    path = tmp_path / "one.json"
    path.write_text(json.dumps(load_instances(DATA)[0].to_dict()))
    probe = ("import sys; from gnncoord.cli import main; code = main(['solve', sys.argv[1], '--method', 'astar']); "
             "assert 'torch' not in sys.modules, 'torch was imported'; sys.exit(code)")
    result = subprocess.run([sys.executable, "-c", probe, str(path)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_bad_checkpoint_device_and_flag_combinations_exit_2(tmp_path):
    path = tmp_path / "one.json"
    path.write_text(json.dumps(load_instances(DATA)[0].to_dict()))
    one_error_line(run("solve", path, "--method", "gnn", "--checkpoint", tmp_path / "nope"), 2, "nope")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    one_error_line(run("solve", path, "--method", "gnn", "--checkpoint", junk), 2, "junk.pt")
    one_error_line(run("solve", path, "--method", "astar", "--checkpoint", junk), 2, "--checkpoint")
    one_error_line(run("solve", path, "--method", "gnn", "--device", "tpu"), 2, "--device")
    one_error_line(run("solve", path, "--method", "alns", "--cut-walks", "off"), 2, "--cut-walks")
    one_error_line(run("solve", path, "--method", "gnn", "--cut-walks", "maybe"), 2, "--cut-walks")


def test_the_walk_cut_never_raises_the_greedy_answer_and_names_itself_in_the_source():
    from gnncoord.families import generate_family

    instances = [generate_family(family, 60, 12, seed=s) for s, family in enumerate(["roadmap", "grid"] * 3)]
    cut = solve_many(instances, "gnn", search="greedy", decisions="points")
    plain = solve_many(instances, "gnn", search="greedy", decisions="points", cut_walks=False)
    for inst, a, b in zip(instances, plain, cut):
        assert replay(inst, b.plan).cost == pytest.approx(b.cost)
        assert b.cost <= a.cost + 1e-9
        if b.cost < a.cost - 1e-9:  # (a cut plan may also tie: the offer's support pass can make up the same saving)
            assert "+cut" in b.stats["source"]
        assert "+cut" not in a.stats["source"] and b.stats["cut_walks"] and not a.stats["cut_walks"]
    assert any(b.cost < a.cost - 1e-9 for a, b in zip(plain, cut))  # the shipped policy's plans hold walks to cut
    searched = solve(instances[0], "gnn", search="alns", decisions="points", work_limit=20)
    assert searched.stats["cut_walks"] is False  # off by default under alns, whose repairs left it no gain


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="checks the error on a machine without CUDA")
def test_device_cuda_without_a_gpu_is_a_clear_error_everywhere(tmp_path):
    path = tmp_path / "one.json"
    path.write_text(json.dumps(load_instances(DATA)[0].to_dict()))
    one_error_line(run("solve", path, "--method", "gnn", "--device", "cuda"), 2, "CUDA")
    one_error_line(run("--instances", path, "--device", "cuda", module=("evaluate.py",)), 2, "CUDA")
    one_error_line(run("--preset", "smoke", "--device", "cuda", "--run-dir", tmp_path / "r", module=("train.py",)),
                   2, "CUDA")


def test_device_cpu_runs_every_policy_command(tmp_path):
    path = tmp_path / "one.jsonl"
    path.write_text(json.dumps(load_instances(DATA)[0].to_dict()) + "\n")
    assert run("solve", path, "--method", "gnn", "--device", "cpu").returncode == 0
    result = run("--instances", path, "--device", "cpu", "--json", module=("evaluate.py",))
    assert result.returncode == 0, result.stderr
    assert isinstance(json.loads(result.stdout), dict)


def test_a_checkpoint_of_the_old_architecture_is_refused_with_the_reason(tmp_path):
    import torch

    old = tmp_path / "old.pt"
    torch.save({"format": "gnncoord-gnn-ppo/1", "model": {}, "policy_config": {}}, old)
    path = tmp_path / "one.json"
    path.write_text(json.dumps(load_instances(DATA)[0].to_dict()))
    one_error_line(run("solve", path, "--method", "gnn", "--checkpoint", old), 2, "per-agent-copy", "retrain")
