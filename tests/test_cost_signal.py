"""The objective-aligned RL signal: its returns are minus the plan's excess cost over the bound, exactly."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import make, scaled

from gnncoord.dynamics import joint_step
from gnncoord.envs import BatchedTeamCoordEnv, InstanceSampler
from gnncoord.generator import generate
from gnncoord.methods import solve
from gnncoord.solvers.bounds import baseline_lower_bound, joint_heuristic
from gnncoord.training.cost_signal import CostSignal, CostTables
from gnncoord.training.ppo import Args, train
from gnncoord.training.rollout import generator_options


def episode_return(signal, inst, plan, truncate_after=None):
    """Sum of step rewards of ``plan`` (cut after ``truncate_after`` steps, which then truncate)."""
    pos = np.asarray(inst.starts)
    total, steps = 0.0, plan if truncate_after is None else plan[:truncate_after]
    for t, actions in enumerate(steps):
        out = joint_step(inst, pos, np.asarray(actions))
        done = bool(np.array_equal(out.next_positions, inst.goals))
        last = truncate_after is not None and t == len(steps) - 1 and not done
        r, _ = signal.step_rewards([inst], pos[None], out.next_positions[None], np.atleast_1d(out.team_cost),
                                   np.array([done]), np.array([last]))
        total += float(r[0])
        pos = out.next_positions
    return total


@pytest.mark.parametrize("seed", range(6))
def test_the_return_of_a_finished_plan_is_minus_its_excess_over_the_bound(seed):
    inst = generate(None, seed, num_nodes=8, num_agents=3, common_endpoints=seed % 2 == 0, support_cost=0.1 * (seed % 3),
                    cost_jitter=0.3)
    result = solve(inst, "astar")
    scale = float(inst.edge_cost.mean())
    got = episode_return(CostSignal(), inst, result.plan)
    assert got == pytest.approx(-(result.cost - baseline_lower_bound(inst)) / scale, abs=1e-9)
    assert got <= 1e-9  # the bound is admissible: no plan earns a positive return


def test_the_bound_tables_agree_with_the_solvers_bound():
    inst = generate(None, 3, num_nodes=12, num_agents=4, common_endpoints=False, support_cost=0.2)
    tables = CostTables(inst)
    rng = np.random.default_rng(0)
    for _ in range(10):
        pos = rng.integers(inst.num_nodes, size=inst.num_agents)
        assert tables.lower_bound(pos) == pytest.approx(joint_heuristic(inst, pos))
    # a free supported crossing (c~ = 0, c' = 0) is a zero-weight edge, which the sparse graph must keep
    free = make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.0, (1, 0))], starts=(0, 1), goals=(3, 3))
    assert CostTables(free).lower_bound(np.array([0, 1])) == pytest.approx(joint_heuristic(free, [0, 1])) == 3.0


def test_scaling_every_cost_changes_no_reward():
    inst = generate(None, 5, num_nodes=9, num_agents=3, support_cost=0.2, cost_jitter=0.4)
    plan = solve(inst, "astar").plan
    a = episode_return(CostSignal(), inst, plan, truncate_after=2)
    b = episode_return(CostSignal(), scaled(inst, 7.5), plan, truncate_after=2)
    assert a == pytest.approx(b, rel=1e-9)


def test_truncation_charges_the_naive_completion_so_stalling_scores_as_naive(path4):
    team = dataclasses.replace(path4, starts=(0, 0), goals=(3, 3), meta={})
    stay = [[0, 0]] * 3
    got = episode_return(CostSignal("complete"), team, stay, truncate_after=3)
    naive = solve(team, "naive").cost
    assert got == pytest.approx(-(naive - baseline_lower_bound(team)) / float(team.edge_cost.mean()))
    # while the leapfrog (supported crossing) is strictly better than stalling
    best = solve(team, "astar")
    assert best.cost < naive
    assert episode_return(CostSignal("complete"), team, best.plan) > got
    # bootstrap mode leaves the future to the critic: stalling alone then looks free
    assert episode_return(CostSignal("bootstrap"), team, stay, truncate_after=3) == pytest.approx(0.0)


def test_bad_truncation_mode_is_refused():
    with pytest.raises(ValueError, match="truncation"):
        CostSignal("forever")
    with pytest.raises(ValueError, match="objective"):
        Args(objective="reward").validate()


def test_the_sampler_draws_every_family_seeded():
    options = dict(num_nodes=(5, 12), num_agents=(1, 4), family=["generator", "random", "roadmap", "grid"],
                   support_cost=[0.0, 0.2])
    draws = [InstanceSampler(**options).sample(np.random.default_rng(1)) for _ in range(2)]
    assert draws[0].to_dict() == draws[1].to_dict()
    rng = np.random.default_rng(2)
    names = {InstanceSampler(**options).sample(rng).name.split("-")[0] for _ in range(40)}
    assert {"roadmap", "grid", "random"} <= names
    with pytest.raises(ValueError, match="family"):
        InstanceSampler(family="mazes")
    env = BatchedTeamCoordEnv(4, seed=0, **options)
    env.reset()
    assert env.step(np.array([[p for p in row] for row in env.positions]))[1].shape == (4,)


@pytest.mark.parametrize("truncation", ["complete", "bootstrap"])
def test_ppo_on_the_cost_objective_runs_and_logs_plan_costs(tmp_path, truncation):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    args = Args(total_timesteps=512, num_envs=8, num_steps=8, hidden=16, layers=1, min_nodes=4, max_nodes=6,
                truncation=truncation, generator_options={"family": ["generator", "grid"]}, run_dir=str(tmp_path / "r"))
    run = train(args)
    events = EventAccumulator(str(run))
    events.Reload()
    assert "charts/episodic_team_cost" in events.Tags()["scalars"]
    costs = [e.value for e in events.Scalars("charts/episodic_team_cost")]
    assert all(np.isfinite(costs)) and min(costs) > 0


def test_imitation_values_under_the_cost_signal_are_minus_the_excess_to_go(path4):
    from gnncoord.training.imitation import plan_samples

    team = dataclasses.replace(path4, starts=(0, 0), goals=(3, 3), meta={})
    plan = solve(team, "astar").plan
    samples = plan_samples(team, np.asarray(team.starts), plan, CostSignal())
    scale = float(team.edge_cost.mean())
    assert samples[0].value == pytest.approx(-(solve(team, "astar").cost - baseline_lower_bound(team)) / scale)
    assert all(s.value <= 1e-9 for s in samples)


def test_a_curriculum_trains_its_stages_in_order(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    stages = [{"timesteps": 128}, {"timesteps": 64, "min_nodes": 8, "max_nodes": 9, "max_agents": 3,
                                   "generator_options": {"family": "roadmap"}}]
    args = Args(num_envs=8, num_steps=8, hidden=16, layers=1, min_nodes=4, max_nodes=5, curriculum=stages,
                run_dir=str(tmp_path / "r"))
    assert args.num_iterations == 3
    assert [args.stage(i)[0] for i in (1, 2, 3)] == [0, 0, 1]
    late = args.stage(3)[1]
    assert (late.min_nodes, late.max_nodes, late.max_agents, late.min_agents) == (8, 9, 3, args.min_agents)
    events = EventAccumulator(str(train(args)))
    events.Reload()
    assert [e.value for e in events.Scalars("charts/curriculum_stage")] == [0, 0, 1]


@pytest.mark.parametrize("stage, message", [({"min_nodes": 5}, "timesteps"), ({"timesteps": 64, "gamma": 0.5}, "gamma"),
                                             ({"timesteps": 0}, "timesteps"),
                                             ({"timesteps": 64, "min_nodes": 9, "max_nodes": 4}, "min_nodes")])
def test_a_bad_curriculum_stage_is_refused_on_the_command_line(tmp_path, stage, message, capsys):
    import json

    from gnncoord.train_cli import main

    code = main(["--preset", "smoke", "--run-dir", str(tmp_path / "r"), "--curriculum", json.dumps(stage)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: curriculum stage 1") and message in err[0]


def test_mixed_distributions_give_each_its_share_and_train(tmp_path):
    small = {"share": 0.25, "min_nodes": 4, "max_nodes": 5, "min_agents": 1, "max_agents": 2, "generator_options": {}}
    args = Args(num_envs=8, num_steps=8, hidden=16, layers=1, min_nodes=20, max_nodes=24, min_agents=3, max_agents=4,
                generator_options={"family": "roadmap"}, mix=[small], total_timesteps=128, run_dir=str(tmp_path / "r"))
    args.validate()
    (own_share, own), (share, part) = args.mixed_distributions()
    assert (own_share, share) == (0.75, 0.25)
    assert (own.min_nodes, own.generator_options, own.mix) == (20, {"family": "roadmap"}, [])
    assert (part.min_nodes, part.max_nodes, part.min_agents, part.max_agents, part.generator_options) == (4, 5, 1, 2, {})
    mixture = generator_options(args)["mixture"]
    assert [s for s, _ in mixture] == [0.75, 0.25] and mixture[1][1]["num_nodes"] == (4, 5)
    # A curriculum stage keeps the run's mix unless it sets its own.
    staged = dataclasses.replace(args, curriculum=[{"timesteps": 64}, {"timesteps": 64, "mix": []}])
    assert staged.stage(1)[1].mix == [small] and staged.stage(2)[1].mix == []
    assert (Path(train(args)) / "last.pt").exists()


@pytest.mark.parametrize("mix, message", [
    ([{"min_nodes": 5}], "share"), ([{"share": 0.5, "gamma": 0.5}], "gamma"), ([{"share": 1.0}], "share"),
    ([{"share": 0.6}, {"share": 0.5}], "sum"), ([{"share": 0.5, "min_nodes": 9, "max_nodes": 4}], "mix entry 1"),
    ([{"share": 0.5, "generator_options": {"risky_ratio": 7}}], "mix entry 1")])
def test_a_bad_mix_is_refused_on_the_command_line(tmp_path, mix, message, capsys):
    import json

    from gnncoord.train_cli import main

    code = main(["--preset", "smoke", "--run-dir", str(tmp_path / "r"), "--mix", *map(json.dumps, mix)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: ") and message in err[0], err


@pytest.mark.parametrize("extra, checked", [
    ([], [""]),
    (["--mix", '{"share": 0.5, "min_nodes": 4, "max_nodes": 5}'], ["", "mix entry 1: "]),
    (["--curriculum", '{"timesteps": 64}', '{"timesteps": 64, "max_nodes": 12}'],
     ["", "curriculum stage 1: ", "curriculum stage 2: "])])
def test_every_training_distribution_is_checked_once_before_a_run(tmp_path, monkeypatch, extra, checked):
    import gnncoord.train_cli as train_cli

    seen = []
    real = train_cli.check_distribution
    monkeypatch.setattr(train_cli, "check_distribution", lambda args, where: (seen.append(where), real(args, where)))
    train_cli.resolve_args(train_cli.build_parser().parse_args(["--preset", "smoke", "--run-dir", str(tmp_path / "r"),
                                                                *extra]))
    assert seen == checked
