"""data/shifted: the shifted small families, their labels, the CLI, and "worse than naive" in the evaluation report."""

import json
import re
from pathlib import Path

import pytest
import torch
from test_cli import assert_one_error_line, call

from gnncoord import Instance, load_instances
from gnncoord.datasets import (
    GRID_SHAPES,
    SHIFTED_AGENTS,
    SHIFTED_FAMILIES,
    SHIFTED_NODES,
    SHIFTED_SEED_BASE,
    make_shifted_sets,
    shifted_instances,
    shifted_path,
    shifted_seed,
)
from gnncoord.dynamics import replay
from gnncoord.evaluate_cli import main as evaluate_main
from gnncoord.evaluation import markdown_table, summarise, worse_than_naive
from gnncoord.generator import generate
from gnncoord.instance import save_instances
from gnncoord.methods import solve

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "data" / "shifted").glob("*.jsonl"))
TIMES = ("solve_time_s", "naive_time_s")  # measured, so the only keys a seed does not fix


def own_goals(insts):
    """Some team of two or more has more than one start or more than one goal."""
    return any(len(set(i.starts)) > 1 or len(set(i.goals)) > 1 for i in insts if i.num_agents > 1)


def common_goals(inst):
    return len(set(inst.starts)) == 1 and len(set(inst.goals)) == 1


def jittered(inst):
    return any(cost not in (1.0, 2.0) for _, _, cost in inst.edges)


@pytest.fixture(scope="module")
def drawn():
    return {family: shifted_instances(family, 40) for family in SHIFTED_FAMILIES}


def test_every_family_is_valid_and_in_range(drawn):
    assert len(SHIFTED_FAMILIES) >= 5
    seeds = [shifted_seed(f) for f in SHIFTED_FAMILIES]
    assert len(set(seeds)) == len(seeds) and all(30_000 <= s < 31_000 for s in seeds)
    for family, insts in drawn.items():
        for i, inst in enumerate(insts):
            assert Instance.from_dict(json.loads(json.dumps(inst.to_dict()))).to_dict() == inst.to_dict()
            assert SHIFTED_NODES[0] <= inst.num_nodes <= SHIFTED_NODES[1]
            assert SHIFTED_AGENTS[0] <= inst.num_agents <= SHIFTED_AGENTS[1]
            assert inst.meta["family"] == family and inst.meta["index"] == i
            assert inst.meta["seed"] == shifted_seed(family)
        # sizes and teams really vary within a family
        assert len({i.num_nodes for i in insts}) > 5 and {i.num_agents for i in insts} == {1, 2, 3, 4}


def test_family_properties(drawn):
    tree = drawn["tree"]
    assert all(len(i.edges) == i.num_nodes - 1 and jittered(i) for i in tree) and own_goals(tree)
    assert any(len(r.support_nodes) > 2 for i in tree for r in i.risky_edges)  # neighbours support too

    anywhere = drawn["any_support"]
    assert all(1 <= len(r.support_nodes) <= 3 for i in anywhere for r in i.risky_edges)
    assert any(not {r.u, r.v} <= set(r.support_nodes) for i in anywhere for r in i.risky_edges)
    assert all(common_goals(i) for i in anywhere)

    paid = drawn["dense_paid"]
    assert all(0.1 <= i.support_cost <= 0.5 for i in paid) and len({i.support_cost for i in paid}) > 5
    assert all(len(i.edges) >= len(generate(num_nodes=i.num_nodes, num_agents=1, density="moderate").edges)
               for i in paid)

    grids = drawn["grid"]
    for inst in grids:
        rows, cols = inst.meta["family_options"]["rows"], inst.meta["family_options"]["cols"]
        assert (rows, cols) in GRID_SHAPES and inst.num_nodes == rows * cols
        assert len(inst.edges) == rows * (cols - 1) + cols * (rows - 1) and jittered(inst)
        assert all(s % cols == 0 for s in inst.starts) and all(g % cols == cols - 1 for g in inst.goals)
    assert own_goals(grids) and len({i.num_nodes for i in grids}) > 5

    own = drawn["jitter_own_goals"]
    assert own_goals(own) and all(jittered(i) and i.support_cost == 0 for i in own)

    mixed = drawn["mixed"]
    options = [i.meta["family_options"] for i in mixed]
    assert {o["kind"] for o in options} == {"random", "grid"}
    assert {o["support"] for o in options} == {"endpoints", "neighbors", "any"}
    assert any(i.support_cost > 0 for i in mixed) and any(i.support_cost == 0 for i in mixed)
    assert own_goals(mixed) and any(common_goals(i) and i.num_agents > 1 for i in mixed)
    for inst, o in zip(mixed, options):  # the recorded options are the ones the instance has
        assert inst.support_cost == o["support_cost"]
        if o["common_endpoints"]:
            assert common_goals(inst)


def test_same_seed_same_file(tmp_path):
    families = ["tree", "grid"]
    first = make_shifted_sets(tmp_path / "a", count=3, engine=1, families=families)
    again = make_shifted_sets(tmp_path / "b", count=3, engine=1, families=families)
    other = make_shifted_sets(tmp_path / "c", count=3, engine=1, families=families, seed_base=SHIFTED_SEED_BASE + 1)
    assert [p.name for p in first] == [p.name for p in again]
    assert first[0].name == f"shifted_tree_n5-30_a1-4_x3_s{SHIFTED_SEED_BASE}.jsonl"
    assert other[0].name == f"shifted_tree_n5-30_a1-4_x3_s{SHIFTED_SEED_BASE + 1}.jsonl"

    def untimed(path):
        lines = [json.loads(line) for line in path.read_text().splitlines()]
        for line in lines:
            assert all(line.pop(key) >= 0 for key in TIMES)
        return lines

    for a, b, c in zip(first, again, other):
        assert untimed(a) == untimed(b)
        assert untimed(a) != untimed(c)
    # re-serialised without the measured times, the files are byte for byte the same
    strip = lambda p: "".join(json.dumps(line) + "\n" for line in untimed(p))
    assert strip(first[1]) == strip(again[1])


@pytest.mark.skipif(not SHIPPED, reason="data/shifted not built")
def test_shipped_files_are_labelled_exactly():
    assert {p.name for p in SHIPPED} == {shifted_path("", f, 40, shifted_seed(f)).name for f in SHIFTED_FAMILIES}
    for path in SHIPPED:
        family = re.match(r"shifted_(.+)_n5-30", path.name).group(1)
        lines = load_instances(path)
        assert len(lines) == 40
        for inst in lines:
            m = inst.meta
            assert m["family"] == family and m["solver"] == "astar" and m["solve_time_s"] >= 0
            assert m["naive_cost"] >= m["optimal_cost"] - 1e-9
            rep = replay(inst, m["optimal_plan"])
            assert rep.reached and rep.cost == pytest.approx(m["optimal_cost"], abs=1e-9)
            assert m["naive_cost"] == pytest.approx(solve(inst, "naive").cost, abs=1e-9)
        assert sum(i.meta["naive_cost"] > i.meta["optimal_cost"] + 1e-9 for i in lines) >= 10  # coordination pays


def row(index, cost, naive, optimal=1.0, reached=True, set_name="a"):
    from gnncoord.policy.decoding import optimality

    return {"index": index, "name": f"i{index}", "nodes": 5, "agents": 2, "optimality": optimality(optimal, cost),
            "reached": reached, "naive_optimality": optimality(optimal, naive), "policy_time_s": 0.01,
            "exact_time_s": 0.001, "worse_than_naive": worse_than_naive(cost if reached else None, naive),
            "set": set_name}


def test_worse_than_naive_share_by_hand():
    assert worse_than_naive(None, 5.0) and worse_than_naive(float("inf"), 5.0) and worse_than_naive(6.0, 5.0)
    assert not worse_than_naive(5.0, 5.0) and not worse_than_naive(5.0 + 1e-12, 5.0) and not worse_than_naive(3, 5)
    rows = [row(0, None, 5.0, reached=False), row(1, 5.0, 5.0), row(2, 6.0, 5.0, set_name="b"),
            row(3, 3.0, 5.0, optimal=3.0, set_name="b"), row(4, 5.0 + 1e-12, 5.0, set_name="b")]
    summary = summarise(rows, by_set=True)
    assert summary["worse_than_naive_rate"] == pytest.approx(2 / 5)
    assert summary["groups"][0]["worse_than_naive_rate"] == pytest.approx(2 / 5)
    sets = {s["set"]: s for s in summary["sets"]}
    assert list(sets) == ["a", "b"]
    assert sets["a"]["worse_than_naive_rate"] == pytest.approx(1 / 2) and sets["a"]["success_rate"] == 0.5
    assert sets["b"]["worse_than_naive_rate"] == pytest.approx(1 / 3) and sets["b"]["n_instances"] == 3
    table = markdown_table(summary)
    assert "worse than naive" in table.splitlines()[0] and "| **all** | | 5 |" in table
    assert "| b | 3 |" in table and table.count("40.0%") == 3  # the group, the total, the set total
    assert "sets" not in summarise(rows)


def test_evaluate_reads_naive_labels_and_reports_each_set(tmp_path, capsys):
    from gnncoord.policy.checkpoint import save_checkpoint
    from gnncoord.policy.network import GNNPolicy, PolicyConfig
    from gnncoord.training.ppo import Args

    torch.manual_seed(0)
    model = tmp_path / "model"
    save_checkpoint(model / "best.pt", GNNPolicy(PolicyConfig(hidden=16, layers=2)), None, Args(hidden=16, layers=2),
                    {"iteration": 0})
    insts = [generate(num_nodes=6, num_agents=2, density=d, seed=s) for s, d in enumerate(["sparse", "dense"] * 2)]
    labelled = [i.with_meta(optimal_cost=solve(i, "astar").cost) for i in insts]
    # labels the evaluation must use as they are: nothing beats a naive cost of 1e9, everything is worse than 0
    save_instances(tmp_path / "sets" / "cheap.jsonl", [i.with_meta(naive_cost=1e9) for i in labelled[:2]])
    save_instances(tmp_path / "sets" / "free.jsonl", [i.with_meta(naive_cost=0.0) for i in labelled[2:]])
    code = evaluate_main(["--checkpoint", str(model), "--instances", str(tmp_path / "sets" / "*.jsonl"), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    summary = json.loads(out)
    sets = {s["set"]: s for s in summary["sets"]}
    assert list(sets) == ["cheap", "free"] and summary["n_instances"] == 4
    assert sets["free"]["worse_than_naive_rate"] == 1.0
    assert sets["cheap"]["worse_than_naive_rate"] == pytest.approx(1 - sets["cheap"]["success_rate"])
    assert summary["worse_than_naive_rate"] == pytest.approx((sets["cheap"]["worse_than_naive_rate"] * 2 + 2) / 4)
    # a folder works as well; a pattern or folder that names nothing is one error line
    assert evaluate_main(["--checkpoint", str(model), "--data", str(tmp_path / "sets"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_instances"] == 4
    for bad in [str(tmp_path / "nothing" / "*.jsonl"), str(tmp_path / "model")]:
        code = evaluate_main(["--checkpoint", str(model), "--instances", bad])
        assert_one_error_line(code, capsys.readouterr().err, 2, bad)


def test_cli_writes_sets_and_rejects_bad_input(tmp_path, capsys):
    code, out, err = call(capsys, "make-eval-set", "--shifted", "--families", "dense_paid", "--count", 2,
                          "--workers", 1, "--out", tmp_path / "s")
    assert code == 0, err
    (path,) = (tmp_path / "s").glob("*.jsonl")
    assert out.strip() == f"wrote {path}"
    assert path.name == f"shifted_dense_paid_n5-30_a1-4_x2_s{SHIFTED_SEED_BASE + 20}.jsonl"
    assert all({"optimal_cost", "naive_cost", "family"} <= set(i.meta) for i in load_instances(path))
    a_file = tmp_path / "file"
    a_file.write_text("x")
    cases = [
        (["--shifted", "--hard"], "--hard"),
        (["--shifted", "--nodes", 10], "--nodes"),
        (["--shifted", "--densities", "dense"], "--densities"),
        (["--shifted", "--families", "nope"], "--families"),
        (["--families", "tree"], "--shifted"),
        (["--shifted", "--count", 0], "--count"),
        (["--shifted", "--workers", "two"], "--workers"),
        (["--shifted", "--out", a_file], "--out"),
        (["--shifted", "--out", a_file / "below"], "--out"),
    ]
    for args, word in cases:
        code, out, err = call(capsys, "make-eval-set", *args)
        assert_one_error_line(code, err, 2, word)
        assert out == ""
