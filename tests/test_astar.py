"""The A* solver: optimal (against jsg and an independent brute force), admissible and consistent
heuristic, symmetry and step restriction exact, budgets enforced, CLI contract."""

import json
import math
import random

import numpy as np
import pytest
from bruteforce import brute_force_optimum
from conftest import make
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gnncoord import Instance
from gnncoord.cli import main
from gnncoord.dynamics import action_mask, joint_step
from gnncoord.generator import generate
from gnncoord.methods import METHODS, BudgetExceeded, solve
from gnncoord.solvers.astar import SearchModel, solve_astar
from gnncoord.solvers.bounds import agent_heuristics, joint_heuristic
from gnncoord.solvers.jsg import solve_jsg
from gnncoord.solvers.tables import heuristic_weights, nominal_shortest_paths

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def instances(draw, agents=st.integers(1, 3), max_nodes=7):
    """Random generator instances over every option that changes the cost model."""
    num_agents = draw(agents)
    # Keep jsg's n**N states small: 4 agents only on up to 5 nodes.
    top = min(max_nodes, 5 if num_agents >= 4 else max_nodes)
    return generate(
        seed=draw(st.integers(0, 2**31 - 1)),
        num_nodes=draw(st.integers(2, top)),
        num_agents=num_agents,
        density=draw(st.sampled_from(["sparse", "moderate", "dense"])),
        risky_ratio=draw(st.sampled_from([0.3, 0.6, 1.0])),
        support=draw(st.sampled_from(["endpoints", "neighbors", "any"])),
        support_size=draw(st.integers(1, 3)),
        reduced_cost=draw(st.sampled_from([0.0, 0.5, 1.5])),
        support_cost=draw(st.sampled_from([0.0, 0.0, 0.2, 1.0])),
        cost_jitter=draw(st.sampled_from([0.0, 0.3])),
        common_endpoints=draw(st.booleans()),
    )


def with_starts(inst: Instance, starts) -> Instance:
    return Instance.from_dict({**inst.to_dict(), "starts": [int(v) for v in starts]})


# ---------------------------------------------------------------------- optimality
@SETTINGS
@given(instances(agents=st.integers(1, 4)))
def test_astar_matches_jsg(inst):
    result = solve_astar(inst)
    assert result.optimal and result.reached
    assert math.isclose(result.cost, solve_jsg(inst).cost, rel_tol=1e-9, abs_tol=1e-9)
    assert {"expanded", "generated", "peak_open", "time_s"} <= set(result.stats)


@SETTINGS
@given(instances(agents=st.integers(1, 3), max_nodes=4))
def test_astar_matches_brute_force(inst):
    assert math.isclose(solve_astar(inst).cost, brute_force_optimum(inst), rel_tol=1e-9, abs_tol=1e-9)


@SETTINGS
@given(instances(agents=st.integers(2, 4), max_nodes=6))
def test_symmetry_reduction_is_exact(inst):
    reduced, full = solve_astar(inst), solve_astar(inst, symmetry=False)
    assert math.isclose(reduced.cost, full.cost, rel_tol=1e-9, abs_tol=1e-9)
    # (no per-instance bound on stored states: with different tie-breaking, the reduced search can
    # store a state or two more on a tiny instance; hypothesis found 13 vs 12. The saving is
    # checked on a fixed instance below.)


@pytest.mark.parametrize("seed", range(3))
def test_symmetry_reduction_stores_far_fewer_states_for_identical_agents(seed):
    inst = generate(num_nodes=12, num_agents=3, density="moderate", seed=seed, support="any", support_cost=0.2,
                    cost_jitter=0.5)
    reduced, full = solve_astar(inst), solve_astar(inst, symmetry=False)
    assert math.isclose(reduced.cost, full.cost, rel_tol=1e-9, abs_tol=1e-9)
    assert reduced.stats["stored"] * 2 < full.stats["stored"]  # measured: 86-105 vs 321-453


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(agents=st.integers(1, 3), max_nodes=5))
def test_step_restriction_is_exact(inst):
    """The canonical steps of the module docstring reach the optimum of every joint action."""
    pruned = solve_astar(inst)
    unpruned = solve_astar(inst, prune=False)
    assert math.isclose(pruned.cost, unpruned.cost, rel_tol=1e-9, abs_tol=1e-9)


def test_per_agent_goals_and_paid_support_are_solved_optimally():
    """Agents with different starts but a shared goal are pooled; paid support is used when worth it."""
    # Path 0 - 1 = 2 - 3: the risky 1-2 costs 10, or 0 + c' = 1 when supported from 1.
    inst = make(4, [(0, 1, 1.0), (1, 2, 10.0), (2, 3, 1.0)], [(1, 2, 0.0, (1,))], support_cost=1.0,
                starts=(0, 1, 3), goals=(3, 3, 0))
    result = solve_astar(inst)
    assert math.isclose(result.cost, solve_jsg(inst).cost)
    assert math.isclose(result.cost, brute_force_optimum(inst))
    assert result.cost < 30  # somebody was supported


# ---------------------------------------------------------------------- heuristic
def test_heuristic_distances_match_scipy():
    for seed in range(10):
        inst = generate(num_nodes=12, num_agents=3, density="moderate", seed=seed, support_cost=0.4,
                        common_endpoints=False, cost_jitter=0.3)
        weights = heuristic_weights(inst)
        dist, _ = nominal_shortest_paths(inst, np.array([weights[(u, v)] for u, v, _ in inst.edges]))
        table = agent_heuristics(inst)
        for k, g in enumerate(inst.goals):
            assert np.allclose(table[k], dist[:, g])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(agents=st.integers(1, 3), max_nodes=6), st.randoms(use_true_random=False))
def test_heuristic_is_admissible(inst, rnd):
    """h never exceeds the true cost-to-go (jsg from that joint position)."""
    n = inst.num_nodes
    for _ in range(3):
        state = [rnd.randrange(n) for _ in range(inst.num_agents)]
        truth = solve_jsg(with_starts(inst, state)).cost
        assert joint_heuristic(inst, state) <= truth + 1e-9


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(agents=st.integers(1, 4), max_nodes=7), st.randoms(use_true_random=False))
def test_heuristic_is_consistent(inst, rnd):
    """h(s) <= cost(s, a) + h(s') for random joint actions, replayed by the project's dynamics."""
    n, table = inst.num_nodes, agent_heuristics(inst)
    h = lambda pos: sum(table[k][v] for k, v in enumerate(pos))
    for _ in range(30):
        pos = np.array([rnd.randrange(n) for _ in range(inst.num_agents)])
        allowed = action_mask(inst, pos)
        actions = np.array([rnd.choice(np.flatnonzero(row).tolist()) for row in allowed])
        out = joint_step(inst, pos, actions)
        assert h(pos) <= float(out.team_cost) + h(out.next_positions) + 1e-9


# ---------------------------------------------------------------------- registration and budgets
def test_astar_is_the_default_method():
    assert next(iter(METHODS)) == "astar"
    assert solve(generate(num_nodes=6, num_agents=2, seed=0)).method == "astar"


def hard_instance():
    """Roughly 10 s of search (~180k expansions): per-agent goals, 6 agents, 50 nodes."""
    return generate(num_nodes=50, num_agents=6, density="moderate", seed=4, common_endpoints=False)


@pytest.mark.parametrize("budget", [{"time_limit": 0.05}, {"node_budget": 2000},
                                    {"memory_budget": 1 << 20}])
def test_budgets_raise_budget_exceeded(budget):
    with pytest.raises(BudgetExceeded, match="budget"):
        solve_astar(hard_instance(), **budget)


def test_cli_solves_optimally_and_reports_budget(tmp_path, capsys):
    easy = generate(num_nodes=8, num_agents=3, density="dense", seed=3, support_cost=0.3,
                    support="any", common_endpoints=False)
    path = tmp_path / "easy.json"
    path.write_text(json.dumps(easy.to_dict()))
    assert main(["solve", str(path), "--method", "astar", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["method"] == "astar" and record["optimal"] is True
    assert math.isclose(record["cost"], solve_jsg(easy).cost)

    hard = tmp_path / "hard.json"
    hard.write_text(json.dumps(hard_instance().to_dict()))
    assert main(["solve", str(hard), "--json", "--time-limit", "0.05"]) == 3
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert out == "" and len(lines) == 1 and lines[0].startswith("error: ") and "budget" in lines[0]

    assert main(["solve", str(hard), "--json", "--memory-limit", "1"]) == 3
    assert "budget" in capsys.readouterr().err


def test_seeded_instances_agree_with_jsg_at_table_sizes():
    """A few mid-size cases beyond hypothesis' range (3 agents, 10 nodes; every option)."""
    rnd = random.Random(7)
    for seed in range(6):
        inst = generate(num_nodes=10, num_agents=3, density=rnd.choice(["sparse", "moderate", "dense"]),
                        seed=seed, support=rnd.choice(["endpoints", "neighbors", "any"]),
                        support_cost=rnd.choice([0.0, 0.5]), common_endpoints=rnd.random() < 0.5,
                        cost_jitter=0.2)
        assert math.isclose(solve_astar(inst).cost, solve_jsg(inst).cost, rel_tol=1e-9, abs_tol=1e-9)


def test_separation_bound_is_a_lower_bound_and_its_shortcut_is_exact(monkeypatch):
    import gnncoord.solvers.astar as astar_module
    from gnncoord.families import generate_family
    from gnncoord.solvers.bounds import separation_bound

    fired = 0
    for seed in range(24):
        inst = generate_family(["random", "grid", "roadmap"][seed % 3], 12 + seed, 2 + seed % 2, seed,
                               support_cost=0.2 * (seed % 2), support_size=seed % 3)
        naive, meeting, _ = separation_bound(inst)
        exact = solve_astar(inst)
        assert min(naive, meeting) <= exact.cost * (1 + 1e-9)
        monkeypatch.setattr(astar_module, "SEPARATION_FROM_NODES", 0)
        quick = solve_astar(inst)
        monkeypatch.undo()
        assert quick.optimal and quick.cost == pytest.approx(exact.cost, rel=1e-9)
        fired += "agents separated: naive plan proved optimal" in quick.stats["phases"]
    assert fired  # some instances are separated


# ---------------------------------------------------------------------- decomposed supported steps
@SETTINGS
@given(instances(agents=st.integers(2, 4), max_nodes=6))
def test_decomposed_supported_steps_are_exact(inst):
    """One mover at a time reaches the optimum of the whole supported steps, and its plan replays."""
    decomposed, whole = solve_astar(inst, decompose=True), solve_astar(inst, decompose=False)
    assert math.isclose(decomposed.cost, whole.cost, rel_tol=1e-9, abs_tol=1e-9)
    if inst.num_agents <= 3 and inst.num_nodes <= 4:
        assert math.isclose(decomposed.cost, brute_force_optimum(inst), rel_tol=1e-9, abs_tol=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(agents=st.integers(2, 4), max_nodes=7))
def test_decomposed_heuristic_is_consistent_on_every_part_step(inst):
    """h(s) <= cost + h(s') on every successor, intermediate states included, of every state a
    breadth-first sweep reaches, with h of an intermediate state as the module docstring states it;
    the change of h the search is handed agrees with it."""
    model = SearchModel(inst, symmetry=True, prune=True, decompose=True)
    n, share = inst.num_agents, inst.support_cost / max(1, inst.num_agents - 1)

    def h(state):
        if len(state) == n:
            return model.h(state)
        return model.h(state[:n]) - share * (n - 1 - state[n + 2])

    succ = model.successor_function()
    seen = {model.start_state()}
    frontier = [model.start_state()]
    while frontier and len(seen) < 3000:
        state = frontier.pop(0)
        for cost, nxt, dh in succ(state):
            assert cost >= 0
            assert h(state) <= cost + h(nxt) + 1e-9
            assert math.isclose(h(state) + dh, h(nxt), rel_tol=1e-9, abs_tol=1e-9)
            if nxt not in seen:
                seen.add(nxt)
                frontier.append(nxt)


def crowded_supporter(movers: int, options: int) -> Instance:
    """A hub whose agent supports ``movers`` agents, each next to ``options`` risky edges it covers."""
    edges, risky, starts, goals = [], [], [0], [0]
    node = 1
    for _ in range(movers):
        start = node
        targets = list(range(node + 1, node + 1 + options))
        node += 1 + options
        edges += [(0, start, 1.0)] + [(start, t, 10.0) for t in targets] + [(0, t, 1.0) for t in targets]
        risky += [(start, t, 0.0, (0,)) for t in targets]
        starts.append(start)
        goals.append(targets[0])
    return make(node, edges, risky, support_cost=0.1, starts=starts, goals=goals)


def test_decomposition_solves_a_crowded_supporter_the_whole_steps_cannot_enumerate():
    """Eleven movers with three covered edges each: 4^11 supported steps from the start state, over the
    enumeration cap; one mover at a time, astar proves the one-step plan (c' = 0.1, every move covered)."""
    inst = crowded_supporter(movers=11, options=3)
    with pytest.raises(BudgetExceeded, match="supported steps"):
        solve_astar(inst, decompose=False, incumbent=False)
    result = solve_astar(inst, decompose=True)
    assert result.optimal and math.isclose(result.cost, 0.1, abs_tol=1e-9)
    assert len(result.plan) == 1
