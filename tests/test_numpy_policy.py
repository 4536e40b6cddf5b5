"""The torch-free inference engine: checkpoint reading, the same arithmetic as the torch policy, the same greedy
plans (escapes included), no torch import on the path that `solve --method gnn` takes without limits."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from gnncoord.families import generate_family
from gnncoord.instance import load_instances
from gnncoord.policy.checkpoint import load_checkpoint, save_checkpoint
from gnncoord.policy.decoding import run_policy
from gnncoord.policy.features import EDGE_CACHE_MIN_ROWS, build_batch, build_state_arrays, concat_batches
from gnncoord.policy.network import GNNPolicy, PolicyConfig, evaluate_actions
from gnncoord.policy.numpy_policy import NumpyDecider, NumpyPolicy
from gnncoord.policy.torch_decider import TorchDecider
from gnncoord.policy.weights import CHECKPOINT_FORMAT, WeightsUnreadable, read_checkpoint

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "models" / "default"


@pytest.fixture(scope="module")
def engines():
    torch_policy, _ = load_checkpoint(DEFAULT)
    return torch_policy.eval(), NumpyPolicy.from_checkpoint(DEFAULT)


def states():
    """Team states of several families and sizes, each at its start and after a few naive steps."""
    out = []
    for k, (family, nodes, agents) in enumerate([("grid", 16, 3), ("roadmap", 40, 6), ("random", 120, 12),
                                                  ("voronoi", 60, 8), ("random", 12, 4)]):
        inst = generate_family(family, nodes, agents, seed=k)
        out.append((inst, np.array(inst.starts)))
        rng = np.random.default_rng(k)
        out.append((inst, rng.integers(0, inst.num_nodes, inst.num_agents)))
    return out


def test_the_reader_gives_torch_loads_weights_and_data(tmp_path):
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2))
    optimizer = torch.optim.Adam(policy.parameters())
    policy(build_batch([generate_family("grid", 9, 2, seed=0)], [np.array([0, 1])])).sum().backward()
    optimizer.step()  # optimizer state: float and integer tensors, nested containers
    path = tmp_path / "run" / "last.pt"
    path.parent.mkdir()
    save_checkpoint(path, policy, optimizer, {"seed": 3}, {"iteration": 7, "best_optimality": 0.5})
    for file in (path, DEFAULT / "best.pt"):
        ours, theirs = read_checkpoint(file), torch.load(file, weights_only=True)
        assert set(ours["model"]) == set(theirs["model"])
        for key, value in theirs["model"].items():
            assert np.array_equal(ours["model"][key], value.numpy()), key
        assert {k: v for k, v in ours.items() if k not in ("model", "optimizer")} == \
            {k: v for k, v in theirs.items() if k not in ("model", "optimizer")}
    saved = read_checkpoint(path)["optimizer"]
    assert saved["param_groups"] == torch.load(path, weights_only=True)["optimizer"]["param_groups"]
    assert float(next(iter(saved["state"].values()))["step"]) == pytest.approx(1.0)


def test_the_reader_refuses_what_torch_weights_only_refuses_and_foreign_files(tmp_path):
    named = tmp_path / "named.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "model": {}, "where": torch.device("cpu")}, named)
    not_zip = tmp_path / "text.pt"
    not_zip.write_text("hello")
    other = tmp_path / "other.pt"
    torch.save({"format": "someone-else/1", "model": {}}, other)
    for path in (named, not_zip, other, tmp_path / "missing.pt"):
        with pytest.raises(WeightsUnreadable):
            read_checkpoint(path)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:  # a pickle that names os.system is never called
        z.writestr("archive/data.pkl", b"cos\nsystem\n(S'echo unsafe'\ntR.")
    evil = tmp_path / "evil.pt"
    evil.write_bytes(buf.getvalue())
    with pytest.raises(WeightsUnreadable, match="os.system"):
        read_checkpoint(evil)


def test_only_gine_policies_run_without_torch():
    with pytest.raises(WeightsUnreadable, match="gatv2"):
        NumpyPolicy({}, {"conv": "gatv2", "layers": 1}, DEFAULT, "spec")


@pytest.mark.parametrize("index", range(10))
def test_encodings_and_logits_match_the_torch_policy(engines, index):
    torch_policy, numpy_engine = engines
    inst, pos = states()[index]
    tb, nb = build_batch([inst], [pos]), build_state_arrays([inst], [pos])
    for key, value in vars(nb).items():
        if isinstance(value, np.ndarray):
            assert np.array_equal(value, getattr(tb, key).numpy()), key
    with torch.no_grad():
        encoded = torch_policy.encode(tb)
        rng = np.random.default_rng(index)
        chosen = np.where(rng.random(inst.num_agents) < 0.5, -1,
                          tb.slots[np.arange(inst.num_agents), 0].numpy())  # some agents decided (their first option)
        who = chosen < 0
        torch_logits = torch_policy.option_logits(tb, encoded, torch.from_numpy(chosen), torch.from_numpy(who))
    pre = numpy_engine.encode(nb)
    assert np.allclose(pre, encoded.pre.numpy(), atol=1e-4, rtol=1e-5)
    assert np.allclose(numpy_engine.option_logits(nb, pre, chosen, who), torch_logits.numpy(), atol=1e-3, rtol=1e-5)


def test_encodings_of_one_large_graph_step_after_step_match_the_torch_policy(engines):
    """On a graph above EDGE_CACHE_MIN_ROWS the engine keeps its edge rows (in destination order) between
    steps and rewrites only the rows whose support column changed: every step still encodes as torch does."""
    torch_policy, numpy_engine = engines
    inst = generate_family("roadmap", 300, 24, seed=7)
    rng = np.random.default_rng(0)
    sizes = set()
    for step in range(6):
        pos = rng.integers(0, inst.num_nodes, inst.num_agents)  # teammates on and off support nodes
        tb, nb = build_batch([inst], [pos]), build_state_arrays([inst], [pos])
        assert len(nb.edge_attr) >= EDGE_CACHE_MIN_ROWS and nb.graph_key is not None
        sizes.add(int(nb.edge_attr[:, -1].sum()))
        with torch.no_grad():
            expected = torch_policy.encode(tb).pre.numpy()
        assert np.allclose(numpy_engine.encode(nb), expected, atol=1e-4, rtol=1e-5), step
    assert len(sizes) > 1  # the support column did change between steps


def test_batches_of_several_graphs_and_numpy_concatenation_match_torch(engines):
    torch_policy, numpy_engine = engines
    picked = states()[:6]
    insts, poss = [s[0] for s in picked], [s[1] for s in picked]
    tb, nb = build_batch(insts, poss), build_state_arrays(insts, poss)
    doubled_t, doubled_n = concat_batches([tb, tb]), concat_batches([nb, nb])
    for key, value in vars(doubled_n).items():
        if isinstance(value, np.ndarray):
            assert np.array_equal(value, getattr(doubled_t, key).numpy()), key
    with torch.no_grad():
        actions, *_ = evaluate_actions(torch_policy, tb, greedy=True)
    chosen, _ = numpy_engine.decide_options(nb)
    assert np.array_equal(nb.cand_action[chosen], actions.numpy())


def test_sampled_escapes_draw_alike_in_both_engines(engines):
    torch_policy, numpy_engine = engines
    picked = states()[:4]
    insts, poss = [s[0] for s in picked], [s[1] for s in picked]
    visited = [{p.tobytes()} for p in poss]
    with torch.no_grad():
        ours = NumpyDecider(numpy_engine).escapes(insts, poss, visited, None)
        theirs = TorchDecider(torch_policy, None).escapes(insts, poss, visited, None)
    assert ours.keys() == theirs.keys() and len(ours) == len(insts)
    for i in ours:
        assert np.array_equal(ours[i], theirs[i])


@pytest.mark.parametrize("decisions", ["all", "points"])
def test_greedy_plans_are_the_torch_engines(engines, decisions, monkeypatch):
    torch_policy, numpy_engine = engines
    insts = [inst for path in sorted((ROOT / "data").glob("n1*_a*.jsonl"))[:9] for inst in load_instances(path)[:8]]
    insts += [generate_family("roadmap", 300, 24, seed=5)]
    escaped = []
    real = NumpyDecider.escapes
    monkeypatch.setattr(NumpyDecider, "escapes", lambda self, *a: escaped.append(1) or real(self, *a))
    theirs = run_policy(torch_policy, insts, decisions=decisions)
    ours = run_policy(numpy_engine, insts, decisions=decisions)
    assert [o.plan for o in ours] == [t.plan for t in theirs]
    assert [o.cost for o in ours] == [t.cost for t in theirs]
    if decisions == "all":
        assert escaped, "the set should include a decode that escapes a cycle"


def test_the_numpy_engine_decodes_greedily_only(engines):
    with pytest.raises(ValueError, match="greedily"):
        run_policy(engines[1], [generate_family("grid", 9, 2, seed=0)], greedy=False)


def test_solve_without_limits_never_imports_torch():
    code = ("import sys; from gnncoord.families import generate_family; from gnncoord.methods import solve; "
            "r = solve(generate_family('roadmap', 30, 4, seed=1), 'gnn'); "
            "assert r.reached and r.stats['inference'] == 'numpy', r.stats; "
            "assert 'torch' not in sys.modules; print(r.cost)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr


def cli(*args):
    return subprocess.run([sys.executable, "-m", "gnncoord", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=180)


def test_the_inference_flag(tmp_path):
    inst = generate_family("grid", 12, 3, seed=2)
    path = tmp_path / "one.json"
    path.write_text(json.dumps(inst.to_dict()))
    numpy_run, torch_run = (cli("solve", str(path), "--method", "gnn", "--json", "--inference", kind)
                            for kind in ("numpy", "torch"))
    assert numpy_run.returncode == torch_run.returncode == 0
    a, b = json.loads(numpy_run.stdout), json.loads(torch_run.stdout)
    assert (a["stats"]["inference"], b["stats"]["inference"]) == ("numpy", "torch")
    assert a["plan"] == b["plan"] and a["cost"] == b["cost"]
    timed = cli("solve", str(path), "--method", "gnn", "--inference", "numpy", "--time-limit", "1")
    assert timed.returncode == 2 and timed.stderr.strip().startswith("error: --inference numpy")
    assert len(timed.stderr.strip().splitlines()) == 1
    missing = cli("solve", str(path), "--method", "gnn", "--inference", "numpy", "--checkpoint", str(tmp_path / "nope"))
    assert missing.returncode == 2 and "nope" in missing.stderr and "Traceback" not in missing.stderr
    wrong = cli("solve", str(path), "--method", "naive", "--inference", "numpy")
    assert wrong.returncode == 2 and "--inference" in wrong.stderr



def test_a_policy_reading_the_support_demand_columns_runs_alike_in_both_engines(tmp_path):
    torch.manual_seed(3)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2, node_features=12)).eval()
    save_checkpoint(tmp_path / "best.pt", policy, None, {"objective": "cost"}, {})
    engine = NumpyPolicy.from_checkpoint(tmp_path)
    assert engine.node_features == 12
    for inst, pos in states()[:4]:
        tb, nb = build_batch([inst], [pos], node_features=12), build_state_arrays([inst], [pos], node_features=12)
        with torch.no_grad():
            assert np.allclose(engine.encode(nb), policy.encode(tb).pre.numpy(), atol=1e-4, rtol=1e-5)
    insts = [generate_family("grid", 16, 3, seed=1), generate_family("roadmap", 40, 6, seed=2)]
    theirs, ours = run_policy(policy, insts), run_policy(engine, insts)
    assert [o.plan for o in ours] == [t.plan for t in theirs]
