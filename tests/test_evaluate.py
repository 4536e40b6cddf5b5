"""evaluate.py: SPEC section 6's summary, numbers recomputed by hand from replayed plans, and bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from plan_checks import revisits

from gnncoord.dynamics import replay
from gnncoord.generator import generate
from gnncoord.instance import save_instances
from gnncoord.methods import solve
from gnncoord.policy.checkpoint import load_checkpoint, save_checkpoint
from gnncoord.policy.decoding import run_policy
from gnncoord.policy.network import GNNPolicy, PolicyConfig
from gnncoord.training.ppo import Args

REPO = Path(__file__).resolve().parent.parent


def evaluate(*args):
    return subprocess.run([sys.executable, str(REPO / "evaluate.py"), *map(str, args)], capture_output=True,
                          text=True, cwd=REPO)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    folder = tmp_path_factory.mktemp("model")
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2))
    save_checkpoint(folder / "best.pt", policy, None, Args(hidden=16, layers=2), {"iteration": 0})
    return folder


@pytest.fixture(scope="module")
def instances():
    return [generate(num_nodes=n, num_agents=k, density=d, seed=s) for s, (n, k, d) in
            enumerate([(5, 2, "sparse"), (5, 2, "dense"), (6, 3, "moderate"), (7, 2, "dense"), (6, 3, "sparse")])]


def test_summary_matches_a_hand_computation(tmp_path, checkpoint, instances):
    labelled = [i.with_meta(optimal_cost=solve(i, "jsg").cost) for i in instances]
    path = tmp_path / "set.jsonl"
    save_instances(path, labelled)
    out = tmp_path / "report"
    result = evaluate("--checkpoint", checkpoint, "--instances", path, "--json", "--out", out)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)

    policy, _ = load_checkpoint(checkpoint)
    ratios, reached = [], []
    for inst, outcome in zip(labelled, run_policy(policy, labelled)):
        rep = replay(inst, outcome.plan)
        opt = inst.meta["optimal_cost"]
        ratio = (1.0 if rep.cost == opt == 0 else opt / rep.cost) if rep.reached else 0.0
        ratios.append(ratio)
        reached.append(rep.reached)
    assert summary["n_instances"] == 5
    assert summary["mean_optimality"] == pytest.approx(sum(ratios) / 5)
    assert summary["success_rate"] == pytest.approx(sum(reached) / 5)
    groups = {(g["nodes"], g["agents"]): g for g in summary["groups"]}
    assert set(groups) == {(5, 2), (6, 3), (7, 2)}
    assert groups[(5, 2)]["n_instances"] == 2
    assert groups[(5, 2)]["mean_optimality"] == pytest.approx((ratios[0] + ratios[1]) / 2)
    for key in ("median_optimality", "worst", "naive_optimality", "median_policy_time_s", "success_rate"):
        assert key in groups[(6, 3)]
    for name in ("summary.json", "table.md", "results.csv", "generalization.png", "optimality_vs_time.png",
                 "examples.png"):
        assert (out / name).stat().st_size > 0


def test_unlabelled_instances_are_labelled_first(tmp_path, checkpoint, instances):
    path = tmp_path / "raw.jsonl"
    save_instances(path, instances)
    labelled = tmp_path / "labelled.jsonl"
    save_instances(labelled, [i.with_meta(optimal_cost=solve(i, "jsg").cost) for i in instances])
    raw = json.loads(evaluate("--checkpoint", checkpoint, "--instances", path, "--json", "--workers", 1).stdout)
    ref = json.loads(evaluate("--checkpoint", checkpoint, "--instances", labelled, "--json").stdout)
    assert raw["mean_optimality"] == pytest.approx(ref["mean_optimality"])
    assert raw["groups"][0]["median_exact_time_s"] is not None


def test_bad_input_exits_2_and_writes_nothing(tmp_path, checkpoint, instances):
    good = tmp_path / "good.jsonl"
    save_instances(good, instances[:1])
    bad_json = tmp_path / "bad.jsonl"
    bad_json.write_text('{"num_nodes": 3}\n')
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00garbage")
    other = tmp_path / "other"
    other.mkdir()
    (other / "best.pt").write_bytes((checkpoint / "best.pt").read_bytes())
    saved = json.loads((checkpoint / "args.json").read_text())
    saved["policy_config"]["layers"] = 5
    (other / "args.json").write_text(json.dumps(saved))
    out = tmp_path / "out"
    cases = [
        (["--checkpoint", tmp_path / "missing.pt", "--instances", good], "missing.pt"),
        (["--checkpoint", corrupt, "--instances", good], "corrupt.pt"),
        (["--checkpoint", other, "--instances", good], "architecture"),
        (["--checkpoint", checkpoint, "--instances", tmp_path / "nope.jsonl"], "nope.jsonl"),
        (["--checkpoint", checkpoint, "--instances", bad_json], "bad.jsonl line 1"),
        (["--checkpoint", checkpoint, "--instances", good, "--decode", "bogus"], "--decode"),
        (["--checkpoint", checkpoint, "--instances", good, "--decode", "lns", "--time-limit", "0"], "--time-limit"),
        (["--checkpoint", checkpoint, "--instances", good, "--samples", "0"], "--samples"),
        (["--checkpoint", checkpoint, "--instances", good, "--decode", "sample", "--decisions", "points"],
         "--decisions"),
        (["--checkpoint", checkpoint, "--instances", good, "--decisions", "some"], "--decisions"),
        (["--checkpoint", checkpoint, "--instances", good, "--decode", "sample", "--risky-guard"], "--risky-guard"),
        (["--checkpoint", checkpoint, "--instances", good, "--decode", "beam", "--cut-walks"], "--cut-walks"),
        (["--checkpoint", checkpoint, "--instances", good, "--decode", "sample", "--support-pass"], "--support-pass"),
    ]
    for args, words in cases:
        result = evaluate(*args, "--out", out)
        assert result.returncode == 2, (args, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0], result.stderr
        assert not out.exists()


def test_sampled_decoding_is_never_worse_than_greedy(tmp_path, checkpoint, instances):
    labelled = tmp_path / "set.jsonl"
    save_instances(labelled, [i.with_meta(optimal_cost=solve(i, "jsg").cost) for i in instances])
    greedy = json.loads(evaluate("--checkpoint", checkpoint, "--instances", labelled, "--json").stdout)
    sampled = json.loads(evaluate("--checkpoint", checkpoint, "--instances", labelled, "--json",
                                  "--decode", "sample", "--samples", 4).stdout)
    assert sampled["mean_optimality"] >= greedy["mean_optimality"] - 1e-12
    assert sampled["success_rate"] >= greedy["success_rate"]


def test_greedy_decoding_breaks_cycles():
    """An untrained policy loops under plain greedy decoding; cycle breaking never re-enters a state."""
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2))
    insts = [generate(num_nodes=8, num_agents=k, density=d, seed=s)
             for s, (k, d) in enumerate([(2, "sparse"), (3, "moderate"), (2, "dense"), (3, "sparse")] * 3)]
    plain = run_policy(policy, insts, break_cycles=False)
    broken = run_policy(policy, insts)
    looped = [revisits(i, o.plan) for i, o in zip(insts, plain)]
    escaped = [revisits(i, o.plan) for i, o in zip(insts, broken)]
    assert sum(looped) > 0
    # a revisit is left only where none of the escape samples led anywhere new
    assert sum(escaped) < sum(looped) / 4
    # escaping explores: more distinct joint states than the looping plans, and never fewer goals
    distinct = lambda i, o: len({tuple(p) for p in replay(i, o.plan).positions})
    assert sum(distinct(i, o) for i, o in zip(insts, broken)) > sum(distinct(i, o) for i, o in zip(insts, plain))
    assert sum(o.reached for o in broken) >= sum(o.reached for o in plain)
    again = run_policy(policy, insts)  # the escape samples are seeded: same plans every time
    assert [o.plan for o in again] == [o.plan for o in broken]


def test_the_points_decode_is_evaluated_and_named_in_the_summary(tmp_path, checkpoint, instances):
    labelled = tmp_path / "set.jsonl"
    save_instances(labelled, [i.with_meta(optimal_cost=solve(i, "jsg").cost) for i in instances])
    result = evaluate("--checkpoint", checkpoint, "--instances", labelled, "--json", "--decisions", "points")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["decisions"] == "points" and summary["success_rate"] == 1.0


def test_detours_are_the_moves_that_cost_more_than_the_way_home_they_make():
    from conftest import make

    from gnncoord.evaluation import detours

    # 0 - 1 - 3 is the shortest way home (2.0); 0 - 2 costs 1 and 2 = 3 is risky (5.0, 4.0 when node 0 supports),
    # so from 2 the way home is back through 0 and 1 (3.0), and even a supported crossing is 1.0 over it
    inst = make(4, [(0, 1, 1.0), (1, 3, 1.0), (0, 2, 1.0), (2, 3, 5.0)], [(2, 3, 4.0, (0,))], starts=(0, 0),
                goals=(3, 0))
    assert detours(inst, [[1, 0], [3, 0]]) == []  # the shortest path
    # to 2 (1 + 3 - 2 = 2 over), then across 2 = 3 with nobody supporting (5 + 0 - 3 = 2 over)
    found = detours(inst, [[2, 0], [3, 0]])
    assert [(d["step"], d["agent"], d["risky"], d["supported"]) for d in found] == [(0, 0, False, False),
                                                                                     (1, 0, True, False)]
    assert [d["extra"] for d in found] == pytest.approx([2.0, 2.0])
    # agent 1 supports from node 0 while agent 0 crosses: the crossing is supported and 1.0 over, at c~
    found = detours(inst, [[2, 0], [3, 4]])
    assert [(d["step"], d["risky"], d["supported"]) for d in found] == [(0, False, False), (1, True, True)]
    assert found[1]["extra"] == pytest.approx(1.0)
    # a wait is no move, and a supporter's own support is none either
    assert detours(inst, [[0, 4], [1, 0], [3, 0]]) == []


def detour_instance():
    from conftest import make

    # as in the test above: from node 2 the way home to 3 is back through 0 and 1 (3.0), not across 2 = 3 (5.0)
    return make(4, [(0, 1, 1.0), (1, 3, 1.0), (0, 2, 1.0), (2, 3, 5.0)], [(2, 3, 4.0, (0,))], starts=(2, 0),
                goals=(3, 0))


def test_the_risky_guard_turns_an_unsupported_risky_detour_into_the_shortest_path_move(path4):
    import numpy as np

    from gnncoord.policy.decoding import guard_risky_detours

    inst = detour_instance()
    positions = np.array([2, 0])
    assert guard_risky_detours(inst, positions, np.array([3, 0])).tolist() == [0, 0]  # home the short way
    assert guard_risky_detours(inst, positions, np.array([3, 4])).tolist() == [3, 4]  # supported: it stands
    assert guard_risky_detours(inst, positions, np.array([0, 0])).tolist() == [0, 0]  # not risky
    # leaving the goal across the risky edge: it stays home
    assert guard_risky_detours(inst, np.array([3, 0]), np.array([2, 0])).tolist() == [3, 0]
    # an unsupported risky edge on the shortest path (0 - 1 = 2 - 3, nobody to support) is the naive move: it stands
    assert guard_risky_detours(path4, np.array([1, 0]), np.array([2, 0])).tolist() == [2, 0]


def test_guarded_greedy_plans_never_cross_a_risky_edge_unsupported_off_the_way_home(checkpoint):
    from gnncoord.evaluation import detours
    from gnncoord.families import generate_family

    policy, _ = load_checkpoint(checkpoint)
    instances = [generate_family(family, 12, 3, seed=s) for s, family in enumerate(["random", "grid"] * 4)]
    # the cycle escapes come after the guard and are not guarded (a guarded escape could re-enter a visited state)
    plain = run_policy(policy, instances, break_cycles=False, max_steps=40)
    guarded = run_policy(policy, instances, risky_guard=True, break_cycles=False, max_steps=40)
    assert sum(o.reached for o in guarded) >= sum(o.reached for o in plain) - 1  # an untrained policy wanders

    def risky_unsupported(outcomes):
        return sum(d["risky"] and not d["supported"] for inst, o in zip(instances, outcomes)
                   for d in detours(inst, o.plan))
    assert risky_unsupported(plain) > 0  # the untrained policy makes such crossings: the check can fail
    assert risky_unsupported(guarded) == 0


def test_cut_walks_never_raises_a_greedy_plan_and_cuts_an_untrained_policys_wandering(checkpoint):
    from gnncoord.families import generate_family

    policy, _ = load_checkpoint(checkpoint)
    instances = [generate_family(family, 12, 3, seed=s) for s, family in enumerate(["random", "grid"] * 4)]
    plain = run_policy(policy, instances, max_steps=60)
    cut = run_policy(policy, instances, cut_walks=True, max_steps=60)
    lower = 0
    for a, b in zip(plain, cut):
        assert b.reached == a.reached
        if a.reached:
            assert b.cost <= a.cost + 1e-9
            lower += b.cost < a.cost - 1e-9
        else:
            assert b.plan == a.plan  # a plan that does not arrive is not touched
    assert lower > 0  # the untrained policy wanders: the check can fail
    from gnncoord.evaluation import evaluate_policy

    labelled = [inst.with_meta(optimal_cost=solve(inst, "astar").cost) for inst in instances[:2]]
    summary, rows = evaluate_policy(policy, labelled, cut_walks=True)
    assert summary["cut_walks"] is True
    assert [r["plan"] for r in rows] == [o.plan for o in run_policy(policy, labelled, cut_walks=True)]
    with pytest.raises(ValueError, match="cut_walks"):
        evaluate_policy(policy, labelled, decode="sample", cut_walks=True)


def test_the_support_pass_keeps_the_decodes_moves_and_lowers_its_cost_where_a_stayer_could_support():
    from gnncoord.evaluation import evaluate_policy
    from gnncoord.instance import load_instances
    from gnncoord.policy.solver import load_policy

    policy = load_policy()  # models/default: with c' = 0 it leaves free supports in a few of these plans
    instances = load_instances(Path(__file__).resolve().parents[1] / "data" / "n10_a2_moderate_s11102.jsonl")
    plain = run_policy(policy, instances)
    passed = run_policy(policy, instances, support_pass=True)
    lower = 0
    for inst, a, b in zip(instances, plain, passed):
        assert (replay(inst, b.plan).positions == replay(inst, a.plan).positions).all()  # nobody moves otherwise
        assert b.reached and b.cost <= a.cost + 1e-9
        lower += b.cost < a.cost - 1e-9
    assert lower > 0
    summary, rows = evaluate_policy(policy, instances, support_pass=True)
    assert summary["support_pass"] is True and [r["plan"] for r in rows] == [o.plan for o in passed]
    with pytest.raises(ValueError, match="support_pass"):
        evaluate_policy(policy, instances, decode="sample", support_pass=True)
