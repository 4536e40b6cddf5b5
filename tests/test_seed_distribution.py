"""The seed's multi-EG distribution, its eval sets, the sb3-contrib baseline and the --compare experiment."""

import sys
from math import comb
from pathlib import Path

import numpy as np
import pytest
from test_cli import assert_one_error_line, call

from gnncoord import load_instances
from gnncoord.datasets import make_seed_dist_sets, seed_dist_instances
from gnncoord.dynamics import replay
from gnncoord.seed_distribution import (
    LADDER_EDGES,
    hops,
    ladder_instances,
    sample_seed_instance,
    seed_distribution_size,
    seed_graphs,
    seed_instances,
    training_pool,
)

ROOT = Path(__file__).resolve().parents[1]


def key(inst) -> tuple:
    return (tuple(sorted((e["u"], e["v"]) for e in inst.to_dict()["edges"])),
            tuple(sorted((r["u"], r["v"]) for r in inst.to_dict()["risky_edges"])))


def test_connected_labelled_graphs_have_the_known_counts():
    # OEIS A001187: connected labelled graphs on 4 and 5 nodes
    assert len(seed_graphs(4, min_distance=1)) == 38
    assert len(seed_graphs(5, min_distance=1)) == 728


def test_the_5_node_distribution_has_the_count_its_construction_implies():
    graphs = seed_graphs(5)
    # goal >= 2 hops from the start <=> no edge (0, 4), on a connected graph
    assert graphs == [g for g in seed_graphs(5, min_distance=1) if (0, 4) not in g]
    assert len(graphs) == 314
    implied = sum(comb(len(g), len(g) // 2) for g in graphs)
    instances = seed_instances(5)
    assert implied == seed_distribution_size(5) == len(instances) == 5216
    assert len({key(i) for i in instances}) == len(instances)  # no instance twice


def test_every_instance_is_the_seeds_construction():
    for inst in seed_instances(5)[::37]:
        d = inst.to_dict()
        edges = [(e["u"], e["v"]) for e in d["edges"]]
        dist = hops(5, edges)
        assert min(dist) >= 0 and dist[4] >= 2
        assert len(d["risky_edges"]) == len(edges) // 2
        assert all(r["support_nodes"] == [r["u"], r["v"]] for r in d["risky_edges"])
        assert d["starts"] == [0, 0] and d["goals"] == [4, 4]


def test_the_sampler_draws_from_the_same_distribution():
    enumerated = {key(i) for i in seed_instances(4)}
    rng = np.random.default_rng(3)
    drawn = [key(sample_seed_instance(4, rng)) for _ in range(3000)]
    assert set(drawn) == enumerated  # only members, and every member turns up
    counts = np.array([drawn.count(k) for k in enumerated])
    assert counts.max() < 3 * counts.mean()  # roughly uniform: rejection keeps uniformity
    a = [key(sample_seed_instance(10, np.random.default_rng(5))) for _ in range(2)]
    assert a[0] == a[1]  # seeded
    inst = sample_seed_instance(10, np.random.default_rng(5))
    assert hops(10, [(e["u"], e["v"]) for e in inst.to_dict()["edges"]])[9] >= 2


def test_the_seeds_public_ladder_set_has_the_count_its_construction_implies():
    instances = ladder_instances()
    assert len(instances) == comb(13, 4) == 715
    assert len({key(i) for i in instances}) == 715
    assert hops(10, LADDER_EDGES) == [0, 1, 2, 3, 4, 1, 2, 3, 4, 5]  # two rows of five joined by rungs
    for inst in instances[::50]:
        d = inst.to_dict()
        assert {(e["u"], e["v"]) for e in d["edges"]} == set(LADDER_EDGES)
        assert len(d["risky_edges"]) == 4 and all(r["support_nodes"] == [r["u"], r["v"]] for r in d["risky_edges"])
        assert d["starts"] == [0, 0] and d["goals"] == [9, 9]


def test_eval_sets_are_labelled_and_apart_from_training(tmp_path):
    paths = make_seed_dist_sets(tmp_path, nodes=(5, 10), count=12, engine=1)
    assert [p.name for p in paths] == ["ladder_n10_a2_x715.jsonl", "seeddist_n5_a2_x12_s50005.jsonl",
                                       "seeddist_n10_a2_x12_s50010.jsonl"]
    assert [key(i) for i in load_instances(paths[0])] == [key(i) for i in ladder_instances()]
    paths = paths[1:]
    for path in paths:
        for inst in load_instances(path):
            assert replay(inst, inst.meta["optimal_plan"]).cost == pytest.approx(inst.meta["optimal_cost"])
            assert inst.meta["naive_cost"] >= inst.meta["optimal_cost"] - 1e-9
    train = {key(i) for i in training_pool(10, seed=0, size=500)}
    assert not train & {key(i) for i in load_instances(paths[1])}
    assert [key(i) for i in seed_dist_instances(10, 12, 50010)] == [key(i) for i in load_instances(paths[1])]


def test_make_eval_set_seed_distribution_cli(tmp_path, capsys):
    code, out, _ = call(capsys, "make-eval-set", "--seed-distribution", "--nodes", 5, "--count", 4, "--workers", 1,
                        "--out", tmp_path)
    assert code == 0 and len(load_instances(tmp_path / "seeddist_n5_a2_x4_s50005.jsonl")) == 4
    code, _, err = call(capsys, "make-eval-set", "--seed-distribution", "--nodes", 2, "--out", tmp_path)
    assert_one_error_line(code, err, 2, "--nodes")
    code, _, err = call(capsys, "make-eval-set", "--seed-distribution", "--hard", "--out", tmp_path)
    assert_one_error_line(code, err, 2, "--hard")


def test_the_sb3_baseline_trains_a_few_steps_and_plays_valid_plans():
    pytest.importorskip("sb3_contrib")
    from gnncoord.seed_learners.sb3_maskable import Args, greedy_plan, train

    model, stats = train(Args(total_timesteps=256, n_steps=128, batch_size=32, seed=1))
    assert stats["global_step"] >= 256 and stats["train_instances"] == 5216
    inst = seed_instances(5)[100]
    plan, reached = greedy_plan(model, inst)
    replay(inst, plan)  # every action legal (the masks hold)
    assert 1 <= len(plan) <= 4 * inst.num_nodes and reached == replay(inst, plan).reached


def test_the_sb3_baseline_takes_the_local_observation_and_refuses_a_non_flat_one():
    pytest.importorskip("sb3_contrib")
    from gnncoord.seed_learners.sb3_maskable import Args, greedy_cost, greedy_plan, train

    model, _ = train(Args(total_timesteps=128, n_steps=64, batch_size=32, observation="local"))
    assert model.observation_space.shape != train(Args(total_timesteps=64, n_steps=64, batch_size=32))[0] \
        .observation_space.shape
    inst = seed_instances(5)[7]
    plan, reached = greedy_plan(model, inst, observation="local")
    assert reached == replay(inst, plan).reached
    assert (greedy_cost(model, inst, "local") is None) == (not reached)
    with pytest.raises(ValueError):  # a local-trained model cannot read full observations
        greedy_plan(model, inst)
    with pytest.raises(ValueError, match="observation"):
        train(Args(total_timesteps=64, observation="graph"))


def test_ppo_mlp_trains_on_the_seed_distribution():
    from gnncoord.seed_learners import ppo_mlp

    agent, stats = ppo_mlp.train(ppo_mlp.Args(distribution="seed", total_timesteps=512, num_nodes=5))
    assert stats["global_step"] >= 512
    with pytest.raises(ValueError, match="distribution"):
        ppo_mlp.train(ppo_mlp.Args(distribution="nope", total_timesteps=64))
    with pytest.raises(ValueError, match="10 nodes"):
        ppo_mlp.train(ppo_mlp.Args(distribution="ladder", total_timesteps=64, num_nodes=5))
    with pytest.raises(ValueError, match="observation"):
        ppo_mlp.train(ppo_mlp.Args(distribution="seed", observation="positions", total_timesteps=64))


def test_ppo_mlp_hypothesis_switches_train_and_change_what_is_learnt():
    from gnncoord.envs import TeamCoordEnv
    from gnncoord.seed_learners import ppo_mlp

    base = dict(distribution="seed", total_timesteps=512, num_nodes=5, log_dir=None)
    agent, _ = ppo_mlp.train(ppo_mlp.Args(**base, observation="edges"))
    inst = seed_instances(5)[7]
    plan, _, _ = ppo_mlp.greedy_rollout(agent, TeamCoordEnv(inst, "edges"))
    replay(inst, plan)  # the edges-trained policy plays legal plans on the edges view
    local, _ = ppo_mlp.train(ppo_mlp.Args(**{**base, "total_timesteps": 256}, observation="local"))
    replay(inst, ppo_mlp.greedy_rollout(local, TeamCoordEnv(inst, "local"))[0])
    plain, _ = ppo_mlp.train(ppo_mlp.Args(**base))
    exploring, _ = ppo_mlp.train(ppo_mlp.Args(**base, multi_exploring_starts=1.0))
    # same seed, same instances: only the exploring starts differ, so the learnt weights do
    assert not all(torch_equal(a, b) for a, b in zip(plain.parameters(), exploring.parameters()))
    again, _ = ppo_mlp.train(ppo_mlp.Args(**base))
    assert all(torch_equal(a, b) for a, b in zip(plain.parameters(), again.parameters()))


def torch_equal(a, b) -> bool:
    import torch

    return bool(torch.equal(a, b))


@pytest.mark.slow
def test_general_mlp_compare_writes_its_table_and_figure(tmp_path):
    sys.path.insert(0, str(ROOT / "experiments"))
    import general_mlp

    seeddist = tmp_path / "seeddist"
    make_seed_dist_sets(seeddist, nodes=(5,), count=6, engine=1)
    assert general_mlp.main(["--compare", "--nodes", "5", "--train-seconds", "3", "--jobs", "1", "--seeddist",
                             str(seeddist), "--out", str(tmp_path), "--name", "cmp"]) == 0
    text = (tmp_path / "cmp.md").read_text()
    assert "| seeddist n5 |" in text and "| data n5 dense |" in text and "Target at 5 nodes" in text
    rows = (tmp_path / "cmp.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 * 5  # 4 sets x (naive, jsg, sb3, ppo-mlp, gnn)
    assert (tmp_path / "cmp.png").stat().st_size > 1000
    assert general_mlp.main(["--compare", "--nodes", "7", "--seeddist", str(seeddist), "--out", str(tmp_path)]) == 2



def test_general_mlp_compare_rejects_unknown_learner_fields(capsys):
    sys.path.insert(0, str(ROOT / "experiments"))
    import general_mlp

    assert general_mlp.main(["--compare", "--sb3-overrides", '{"bogus": 1}']) == 2
    assert_one_error_line(2, capsys.readouterr().err, 2, "--sb3-overrides", "bogus")


def test_learning_curves_plot_tensorboard_tags(tmp_path, capsys):
    from torch.utils.tensorboard import SummaryWriter

    sys.path.insert(0, str(ROOT / "experiments"))
    import learning_curves

    for name, slope in (("a", 1.0), ("b", -1.0)):
        with SummaryWriter(str(tmp_path / name / "run0")) as writer:
            for step in range(10):
                writer.add_scalar("charts/success_rate", 0.5 + slope * step / 20, step * 100)
    out = tmp_path / "curves.png"
    assert learning_curves.main([str(tmp_path / "a"), str(tmp_path / "b"), "--tags", "charts/success_rate",
                                 "--smooth", "3", "--labels", "up", "down", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "up charts/success_rate: first 0.500, last 0.900 at step 900" in printed
    assert "down charts/success_rate: first 0.500, last 0.100" in printed and out.stat().st_size > 1000
    assert learning_curves.main([str(tmp_path / "missing"), "--tags", "x"]) == 2
    assert "error: " in capsys.readouterr().err


def test_general_mlp_summarize_tabulates_hypotheses_against_the_baseline(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "experiments"))
    import general_mlp
    from table1 import write_csv

    runs = {"base": [(0, 0.4, 1000)], "edges": [(0, 0.55, 1000)], "seeded": [(0, 0.6, 900), (1, 0.7, 1000), (2, 0.8, 1100)]}
    for name, seeds in runs.items():
        rows = [{"set": s, "nodes": 10, "method": "ppo-mlp", "seed": seed, "instances": 10, "optimality": score,
                 "success": 1.0, "time_s": 0.003, "train_s": 1080.0, "train_steps": steps}
                for seed, score, steps in seeds for s in ("seeddist n10", "data n10 dense")]
        rows.append({**rows[0], "method": "naive", "optimality": 0.5})
        write_csv(tmp_path / f"{name}.csv", rows, general_mlp.COMPARE_FIELDS)
        (tmp_path / f"{name}.md").write_text(f"# x\n\n- Command: `python experiments/general_mlp.py --name {name}` (c)\n")
    assert general_mlp.main(["--summarize", "base=baseline", "edges=edge lists", "seeded=three seeds",
                             "--out", str(tmp_path), "--name", "hyp"]) == 0
    text = (tmp_path / "hyp.md").read_text()
    assert "| edge lists | [edges](edges.md) | 1 | 1080 | 1,000 | 0.550 (100%) | - | 0.550 | +0.150 |  | 0.550 |" in text
    # several seeds: the mean, the sample standard deviation, every seed in order, the range of steps
    assert ("| three seeds | [seeded](seeded.md) | 3 | 1080 | 900-1,100 | 0.700 (100%) | 0.100 | "
            "0.600, 0.700, 0.800 | +0.300 |  | 0.700 |") in text
    assert "- baseline: `python experiments/general_mlp.py --name base`" in text
    capsys.readouterr()
    assert general_mlp.main(["--summarize", "absent", "--out", str(tmp_path)]) == 2
    assert_one_error_line(2, capsys.readouterr().err, 2, "absent")
