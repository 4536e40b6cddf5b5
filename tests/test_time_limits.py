"""Time and memory budgets on large teams (SPEC sections 5 and 7): every method returns within
``T * 1.05 + 0.05`` s of its own start, anytime methods answer with their best plan (the naive one at
least), and a method without a plan, out of time or memory, exits 3 with one ``error: ... budget`` line.

Wall times are measured around the solve call, after the libraries are imported and the policy is
loaded (SPEC section 7 leaves both out of the limit).
"""

import json
import time

import numpy as np
import pytest

from gnncoord.cli import main
from gnncoord.dynamics import replay
from gnncoord.families import generate_family
from gnncoord.generator import generate
from gnncoord.methods import METHODS, BudgetExceeded, solve
from gnncoord.solvers.bounds import baseline_lower_bound
from gnncoord.solvers.clock import Deadline
from gnncoord.solvers.support_pass import improve_support
from gnncoord.solvers.tables import nominal_shortest_paths

pytestmark = pytest.mark.usefixtures("collector_off_the_old_heap")  # every test here is timed (conftest)


def within(limit: float) -> float:
    """SPEC section 7: a method returns within its limit plus 5% plus 50 ms."""
    return limit * 1.05 + 0.05


@pytest.fixture(scope="module")
def big_team():
    """1,000 agents on a 2,000-node roadmap: hundreds of distinct goals, ~45,000 entries in the naive plan."""
    return generate_family("roadmap", 2000, 1000, seed=1)


@pytest.fixture(scope="module", autouse=True)
def warm_imports():
    """Import what the methods import on use, so that the timed calls measure the methods alone."""
    import networkx  # noqa: F401
    from ortools.sat.python import cp_model  # noqa: F401



def timed_solve(inst, method, limit, **options):
    started = time.perf_counter()
    try:
        result = solve(inst, method, time_limit=limit, **options)
    except BudgetExceeded as exc:
        result = exc
    return result, time.perf_counter() - started


def check_plan(inst, result):
    rep = replay(inst, result.plan)
    assert rep.reached and rep.cost == pytest.approx(result.cost)
    assert result.lower_bound is not None and result.lower_bound <= result.cost + 1e-6


# ---------------------------------------------------------------------- the deadline helpers
def test_an_expired_deadline_stops_dijkstra_and_leaves_a_partial_bound(big_team):
    expired = Deadline(0.0, "test", end=time.perf_counter() - 1)
    with pytest.raises(BudgetExceeded, match="test: time budget of 0 s exceeded"):
        nominal_shortest_paths(big_team, sources=list(range(big_team.num_nodes)), deadline=expired)
    assert baseline_lower_bound(big_team, expired) == 0.0  # nothing proved yet, still a proof
    assert 0.0 < baseline_lower_bound(big_team)


def test_the_support_pass_stops_at_its_deadline_and_keeps_the_rest(path4):
    plan = [[1, 1], [2, 2], [3, 3]]
    expired = Deadline(0.0, "test", end=time.perf_counter() - 1)
    assert improve_support(path4, plan, expired) == plan
    assert replay(path4, improve_support(path4, plan)).cost <= replay(path4, plan).cost


def _reference_support_pass(inst, plan):
    """The support pass as it was written first (idle agents scanned one by one), for comparison."""
    n, cs = inst.num_nodes, inst.support_cost
    cost_of = {(u, v): c for u, v, c in inst.edges}
    risky = {(r.u, r.v): (cost_of[(r.u, r.v)] - r.reduced_cost, frozenset(r.support_nodes))
             for r in inst.risky_edges if r.reduced_cost < cost_of[(r.u, r.v)]}
    positions, out = list(inst.starts), []
    for joint in plan:
        joint = list(joint)
        crossings = []
        for k, (v, a) in enumerate(zip(positions, joint)):
            edge = risky.get((min(v, a), max(v, a))) if a not in (n, v) else None
            if edge is not None:
                crossings.append((edge[0], edge[1], k))
        supporters = [k for k, a in enumerate(joint) if a == n]
        if cs > 0:
            for k in supporters:
                if not any(positions[k] in nodes and mover != k for _, nodes, mover in crossings):
                    joint[k] = positions[k]
            supporters = [k for k in supporters if joint[k] == n]
        uncovered = [c for c in crossings if not any(positions[s] in c[1] and s != c[2] for s in supporters)]
        idle = [k for k, a in enumerate(joint) if a == positions[k]]
        while uncovered and idle:
            best, best_gain = None, cs
            for k in idle:
                gain = sum(saving for saving, nodes, mover in uncovered if positions[k] in nodes and mover != k)
                if gain > best_gain:
                    best, best_gain = k, gain
            if best is None:
                break
            joint[best] = n
            idle.remove(best)
            uncovered = [c for c in uncovered if not (positions[best] in c[1] and c[2] != best)]
        out.append(joint)
        positions = [p if a == n else a for p, a in zip(positions, joint)]
    return out


@pytest.mark.parametrize("seed", range(6))
def test_the_support_pass_keeps_its_choices_with_per_node_gains(seed):
    inst = generate_family("grid", 36, 12, seed=seed, support_cost=0.3 * (seed % 2))
    plan = solve(inst, "subteam", time_limit=0.5, seed=seed).plan
    stripped = [[p if a == inst.num_nodes else a for p, a in zip(pos, step)]  # supporters back to idle
                for pos, step in zip(replay(inst, plan).positions, plan)]
    assert improve_support(inst, stripped) == _reference_support_pass(inst, stripped)


# ---------------------------------------------------------------------- anytime methods on a big team
@pytest.mark.parametrize("method", ["subteam", "alns", "focal", "mip"])
def test_anytime_methods_keep_a_short_limit_on_a_thousand_agents(big_team, method):
    naive = solve(big_team, "naive")
    result, elapsed = timed_solve(big_team, method, 1.0)
    assert elapsed <= within(1.0), f"{method} took {elapsed:.2f} s for a 1 s limit"
    assert not isinstance(result, BudgetExceeded), result
    assert result.time_s <= within(1.0)
    check_plan(big_team, result)
    assert result.cost <= naive.cost + 1e-6  # the naive plan is the first incumbent


def test_subteam_holds_the_naive_plan_when_the_limit_is_too_short_for_more():
    crowd = generate_family("roadmap", 200, 1000, seed=2)  # a small graph: the naive plan takes ~0.1 s
    result, elapsed = timed_solve(crowd, "subteam", 0.5)
    assert elapsed <= within(0.5)
    check_plan(crowd, result)
    assert result.cost <= solve(crowd, "naive").cost + 1e-6


def test_subteam_groups_side_by_side_on_a_team_too_big_to_run_one_after_another(monkeypatch):
    import gnncoord.solvers.lns as lns

    inst = generate_family("roadmap", 100, 16, seed=3)
    monkeypatch.setattr(lns, "SEQUENTIAL_MAX_ENTRIES", 0)  # every composition side by side
    result = solve(inst, "subteam", time_limit=1.0)
    check_plan(inst, result)
    assert result.cost < solve(inst, "naive").cost
    assert max(len(g) for g in result.stats["groups"]) > 1


def test_no_plan_in_time_is_exit_3_with_one_budget_line(tmp_path, capsys, big_team):
    path = tmp_path / "big.json"
    path.write_text(json.dumps(big_team.to_dict()))
    code = main(["solve", str(path), "--method", "subteam", "--time-limit", "0.0001", "--json"])
    out, err = capsys.readouterr()
    assert code == 3 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "budget" in lines[0], err
    assert "before the first plan" in lines[0]


def test_gnn_keeps_a_short_limit_on_a_thousand_agents(big_team):
    from gnncoord.policy.solver import load_policy

    load_policy()  # outside the limit (and reported as stats["load_s"])
    for search in ("sample", "lns"):
        result, elapsed = timed_solve(big_team, "gnn", 1.0, search=search)
        assert elapsed <= within(1.0), f"gnn --search {search} took {elapsed:.2f} s for a 1 s limit"
        check_plan(big_team, result)
        assert "load_s" in result.stats


@pytest.mark.slow
@pytest.mark.parametrize("method", ["subteam", "alns", "focal", "mip", "gnn"])
def test_ten_thousand_agents_answer_or_run_out_within_the_limit(method):
    inst = generate_family("roadmap", 500, 10_000, seed=2)
    if method == "gnn":
        from gnncoord.policy.solver import load_policy

        load_policy()
    result, elapsed = timed_solve(inst, method, 2.0)
    assert elapsed <= within(2.0), f"{method} took {elapsed:.2f} s for a 2 s limit"
    if isinstance(result, BudgetExceeded):  # not even the naive plan in time: the budget error
        assert "budget" in str(result)
    else:
        check_plan(inst, result)


# ---------------------------------------------------------------------- the seed learners
def _write(tmp_path, inst):
    path = tmp_path / "inst.json"
    path.write_text(json.dumps(inst.to_dict()))
    return str(path)


def test_qlearning_over_its_memory_budget_exits_3_at_once(tmp_path, capsys):
    inst = generate(num_nodes=100, num_agents=16, density="sparse", seed=0)  # 100^16 joint states
    started = time.perf_counter()
    code = main(["solve", _write(tmp_path, inst), "--method", "qlearning", "--time-limit", "5"])
    out, err = capsys.readouterr()
    assert time.perf_counter() - started < 5
    assert code == 3 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "memory budget" in lines[0], err


def test_qlearning_refuses_a_row_over_its_budgets_before_allocating_it():
    started = time.perf_counter()
    with pytest.raises(BudgetExceeded, match="memory budget"):  # 8^12 joint actions at the start
        solve(generate(num_nodes=20, num_agents=12, density="dense", seed=0), "qlearning", time_limit=5)
    with pytest.raises(BudgetExceeded, match="time budget of 5 s: a state with 16,777,216 joint actions"):
        solve(generate(num_nodes=20, num_agents=8, density="dense", seed=0), "qlearning", time_limit=5)
    assert time.perf_counter() - started < 2
    with pytest.raises(BudgetExceeded, match="memory budget of 1,000 entries"):  # --memory-limit's bytes
        solve(generate(num_nodes=10, num_agents=3, density="dense", seed=0), "qlearning",
              memory_budget=1000 * (24 + 8 * 3))


def test_qlearning_checks_its_clock_within_an_episode():
    inst = generate(num_nodes=15, num_agents=3, density="sparse", seed=2)
    limit = 0.3
    started = time.perf_counter()
    try:  # one episode of a million random steps would take many seconds
        solve(inst, "qlearning", time_limit=limit, overrides={"max_steps": 1_000_000, "epsilon_decay_episodes": 10**6,
                                                               "initial_values": "flat"})
    except BudgetExceeded as exc:
        assert "time budget of 0.3 s ran out" in str(exc)
    assert time.perf_counter() - started <= within(limit)


NO_PLAN = {"total_timesteps": 1, "max_steps": 1, "restarts": 1}  # one step of rollout: never at the goals


def test_ppo_mlp_without_a_plan_is_a_budget_error():
    inst = generate(num_nodes=8, num_agents=2, density="sparse", seed=0)
    assert any(g != s and g not in inst.neighbors[s] for s, g in zip(inst.starts, inst.goals))  # > 1 step away
    with pytest.raises(BudgetExceeded, match="budget of 1 timesteps ran out before a greedy rollout"):
        solve(inst, "ppo-mlp", overrides=NO_PLAN)


def test_ppo_mlp_without_a_plan_exits_3(tmp_path, capsys, monkeypatch):
    inst = generate(num_nodes=8, num_agents=2, density="sparse", seed=0)
    plain = METHODS["ppo-mlp"]
    monkeypatch.setitem(METHODS, "ppo-mlp", lambda i, **options: plain(i, **options, overrides=NO_PLAN))
    code = main(["solve", _write(tmp_path, inst), "--method", "ppo-mlp", "--json"])
    out, err = capsys.readouterr()
    assert code == 3 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "budget" in lines[0], err


def test_naive_plan_walks_every_agent_at_once():
    from gnncoord.solvers.base import walk_plan

    assert walk_plan([[0, 1, 2], [3], [4, 5]]) == [[1, 3, 5], [2, 3, 5]]
    assert walk_plan([[1], [2]]) == []
    assert all(isinstance(a, int) for a in walk_plan([[np.int64(0), np.int64(1)]])[0])
