"""naive / jsg / cjsg: exactness against an independent brute force, validity of every plan."""

import pytest
from bruteforce import brute_force_optimum
from conftest import make
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gnncoord.dynamics import replay
from gnncoord.generator import generate
from gnncoord.methods import BudgetExceeded, SolverInputError, solve
from gnncoord.solvers.jsg import jsg_size
from gnncoord.solvers.tables import nominal_shortest_paths


@st.composite
def tiny_instances(draw, agents=st.integers(1, 3)):
    """Random instances small enough for brute force, covering every generator option."""
    num_agents = draw(agents)
    num_nodes = draw(st.integers(2, 5 if num_agents == 3 else 6))
    return generate(
        num_nodes=num_nodes, num_agents=num_agents,
        density=draw(st.sampled_from(["sparse", "moderate", "dense"])),
        risky_ratio=draw(st.sampled_from([0.3, 0.6, 1.0])),
        support=draw(st.sampled_from(["endpoints", "neighbors", "any"])),
        support_size=draw(st.integers(1, 3)),
        cost_jitter=draw(st.sampled_from([0.0, 0.5, 0.9])),
        reduced_cost=draw(st.sampled_from([0.0, 0.5, 1.5])),
        support_cost=draw(st.sampled_from([0.0, 0.2, 1.0])),
        common_endpoints=draw(st.booleans()),
        seed=draw(st.integers(0, 2**31)),
    )


SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(tiny_instances())
def test_jsg_equals_brute_force_and_naive_is_never_below(inst):
    best = brute_force_optimum(inst)
    jsg = solve(inst, "jsg")
    naive = solve(inst, "naive")
    assert jsg.optimal and jsg.cost == pytest.approx(best, abs=1e-9)
    assert replay(inst, jsg.plan).cost == pytest.approx(jsg.cost) and replay(inst, jsg.plan).reached
    assert naive.cost >= jsg.cost - 1e-9
    # naive proves optimality only when its cost meets the baseline bound, and then it is optimal
    assert naive.optimal == (naive.cost <= naive.lower_bound + 1e-9)
    if naive.optimal:
        assert naive.cost == pytest.approx(best, abs=1e-9)
    for result in (jsg, naive):
        assert result.lower_bound <= best + 1e-9


@SETTINGS
@given(tiny_instances(agents=st.just(2)))
def test_cjsg_is_exact_for_two_agents(inst):
    jsg, cjsg = solve(inst, "jsg"), solve(inst, "cjsg")
    assert cjsg.cost == pytest.approx(jsg.cost, abs=1e-9)
    assert replay(inst, cjsg.plan).reached and cjsg.optimal


@pytest.mark.parametrize("seed", range(8))
def test_cjsg_equals_jsg_on_larger_graphs(seed):
    inst = generate(num_nodes=14, num_agents=2, density=["sparse", "moderate", "dense"][seed % 3], seed=seed,
                    support=["endpoints", "neighbors", "any"][seed % 3], support_cost=0.1 * (seed % 2),
                    cost_jitter=0.4, common_endpoints=seed % 2 == 0, risky_ratio=0.5)
    assert solve(inst, "cjsg").cost == pytest.approx(solve(inst, "jsg").cost, abs=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_naive_is_the_sum_of_independent_shortest_paths(seed):
    inst = generate(num_nodes=20, num_agents=3, density="moderate", seed=seed, cost_jitter=0.5,
                    common_endpoints=False)
    dist, _ = nominal_shortest_paths(inst)
    expected = sum(dist[s, g] for s, g in zip(inst.starts, inst.goals))
    result = solve(inst, "naive")
    assert result.cost == pytest.approx(expected)
    assert all(a != inst.num_nodes for step in result.plan for a in step)  # nobody supports


def test_paper_example_support_halves_the_risky_crossing(path4):
    # agent A walks to 1, B supports from 1 while A crosses, then B crosses alone (unsupported: 2.0)
    # or A supports B back from 2 (reduced needs support from {0, 1}: impossible), so 1+1+0.5+1+2+1 = 6.5
    assert solve(path4, "jsg").cost == pytest.approx(6.5)
    assert solve(path4, "naive").cost == pytest.approx(8.0)


def test_start_equal_goal_gives_an_empty_plan():
    inst = make(3, [(0, 1, 1.0), (1, 2, 1.0)], starts=(1, 1), goals=(1, 1))
    for method in ("jsg", "cjsg", "naive"):
        result = solve(inst, method)
        assert result.plan == [] and result.cost == 0.0 and result.steps == 0


def test_jsg_refuses_before_building_when_over_budget():
    inst = generate(num_nodes=25, num_agents=4, density="dense", seed=0)
    states, transitions = jsg_size(inst)
    assert states == 25**4 and transitions > 10**8
    with pytest.raises(BudgetExceeded, match="budget"):
        solve(inst, "jsg")


def test_jsg_time_limit_raises_budget():
    inst = generate(num_nodes=25, num_agents=3, density="dense", seed=0)
    with pytest.raises(BudgetExceeded, match="time budget"):
        solve(inst, "jsg", time_limit=0.01)


def test_jsg_size_counts_real_joint_actions():
    inst = generate(num_nodes=7, num_agents=2, density="moderate", seed=3)
    _, transitions = jsg_size(inst)
    per_node = inst.degrees + 2
    # one agent's options at v times the other's at w, summed over every joint state (v, w)
    assert transitions == int((per_node[:, None] * per_node[None, :]).sum())


def test_cjsg_rejects_other_team_sizes():
    inst = generate(num_nodes=6, num_agents=3, density="moderate", seed=0)
    with pytest.raises(SolverInputError, match="exactly 2 agents"):
        solve(inst, "cjsg")
    with pytest.raises(SolverInputError, match="unknown method"):
        solve(inst, "dijkstra")


@pytest.mark.parametrize("seed", range(6))
def test_the_cost_graph_holds_every_edge_both_ways_with_its_cost_and_explicit_zeros(seed):
    """``cost_graph`` builds the matrix from the adjacency arrays: it must be the graph's weighted adjacency
    (each edge both ways, nothing else), keep a zero cost as a stored entry, and have sorted rows."""
    import numpy as np

    from gnncoord.solvers.tables import cost_graph

    inst = generate(num_nodes=8 + 7 * seed, num_agents=2, density=["sparse", "moderate", "dense"][seed % 3],
                    seed=seed)
    costs = np.arange(inst.num_edges, dtype=float)  # edge 0 costs 0
    graph = cost_graph(inst, costs)
    expected = np.zeros((inst.num_nodes, inst.num_nodes))
    expected[inst.edge_u, inst.edge_v] = expected[inst.edge_v, inst.edge_u] = costs
    assert np.array_equal(graph.toarray(), expected)
    assert graph.nnz == 2 * inst.num_edges and graph.has_sorted_indices
    assert graph[int(inst.edge_u[0]), int(inst.edge_v[0])] == 0 and graph.data.min() == 0


def test_a_sub_teams_tables_from_the_teams_equal_its_own():
    """``CostTables.of_agents`` copies rows instead of running Dijkstra: the result must be the sub-team's own."""
    import dataclasses

    import numpy as np

    from gnncoord.solvers.tables import CostTables

    inst = generate(num_nodes=30, num_agents=6, density="moderate", seed=4)
    agents = (4, 1, 3)
    sub = dataclasses.replace(inst, starts=tuple(inst.starts[a] for a in agents),
                              goals=tuple(inst.goals[a] for a in agents), name="", meta={})
    derived, own = CostTables(inst).of_agents(sub, agents), CostTables(sub)
    rng = np.random.default_rng(0)
    positions = rng.integers(0, inst.num_nodes, size=(20, len(agents)))
    assert np.allclose(derived.lower_bound(positions), own.lower_bound(positions))
    assert np.allclose(derived.naive_to_go(positions), own.naive_to_go(positions))
    assert all(derived.path_home(k, v) == own.path_home(k, v) for k in range(len(agents)) for v in range(0, 30, 7))
    with pytest.raises(ValueError, match="sub-team"):
        CostTables(inst).of_agents(sub, (4, 1))


def test_goal_trees_are_computed_once_and_shared_by_tables_features_compass_and_model():
    """One Dijkstra per distinct goal serves the naive completion, the policy's defaults, the decentralised
    compass and the CP-SAT model; the shared arrays cannot be written; a build cut by its deadline keeps nothing."""
    import time

    import numpy as np

    from gnncoord.policy.features import static_graph
    from gnncoord.solvers.clock import Deadline
    from gnncoord.solvers.tables import CostTables, goal_trees
    from gnncoord.solvers.views import Compass

    inst = generate(num_nodes=40, num_agents=6, density="moderate", seed=2)
    expired = Deadline(0.0, "test", end=time.perf_counter() - 1)
    with pytest.raises(BudgetExceeded):
        goal_trees(inst, expired)
    assert "_goal_trees" not in inst.__dict__
    trees = goal_trees(inst)
    distinct = sorted(set(inst.goals))
    dist, pred = nominal_shortest_paths(inst, sources=distinct)
    assert trees.goals.tolist() == distinct and np.array_equal(trees.dist, dist) and np.array_equal(trees.pred, pred)
    assert [distinct[r] for r in trees.row_of_agent] == list(inst.goals)
    with pytest.raises(ValueError, match="read-only"):
        trees.pred[0, 0] = 0
    assert static_graph(inst).next_hop is trees.pred
    assert np.array_equal(CostTables(inst).naive, trees.dist[trees.row_of_agent])
    assert np.array_equal(Compass.of(inst).next_hop, trees.pred)
