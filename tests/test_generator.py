"""Generator: determinism, density statistics, connectivity and option handling."""

import hashlib
import json

import networkx as nx
import numpy as np
import pytest

from gnncoord.generator import GeneratorConfig, generate, target_num_edges


def digest(inst):
    return hashlib.sha256(json.dumps(inst.to_dict(), sort_keys=True).encode()).hexdigest()


def test_same_seed_same_instance_and_different_seeds_differ():
    a = [digest(generate(num_nodes=12, num_agents=3, density="moderate", seed=s, cost_jitter=0.2)) for s in range(5)]
    b = [digest(generate(num_nodes=12, num_agents=3, density="moderate", seed=s, cost_jitter=0.2)) for s in range(5)]
    assert a == b and len(set(a)) == 5


def test_known_instance_is_pinned():
    # Eval sets in data/ are regenerated from seeds: any change in the generator or in numpy's
    # random streams must be noticed here first.
    inst = generate(num_nodes=6, num_agents=2, density="moderate", seed=123, cost_jitter=0.3, support="any")
    assert inst.edges[:3] == ((0, 4, 0.8283), (0, 2, 2.2898), (0, 3, 1.1795))
    assert digest(inst) == "3f3c2160e912a8da9134a246203fdf558b14ba7c73b6de1a7e60df08a69b9c16"


@pytest.mark.parametrize("density,low,high", [("sparse", 1.7, 2.0), ("moderate", 3.5, 4.5), ("dense", 6.0, 7.5)])
def test_average_degree_matches_density(density, low, high):
    degrees = [2 * generate(num_nodes=30, num_agents=2, density=density, seed=s).num_edges / 30 for s in range(10)]
    assert low <= np.mean(degrees) <= high


@pytest.mark.parametrize("n", [2, 3, 5, 9, 40])
@pytest.mark.parametrize("density", ["sparse", "moderate", "dense"])
def test_connected_simple_and_sized(n, density):
    inst = generate(num_nodes=n, num_agents=2, density=density, seed=n)
    g = inst.to_networkx()
    assert nx.is_connected(g) and g.number_of_edges() == target_num_edges(n, density)
    assert inst.num_edges <= n * (n - 1) // 2


def test_sparse_is_a_tree_and_start_goal_far_apart():
    for s in range(5):
        inst = generate(num_nodes=20, num_agents=2, density="sparse", seed=s)
        g = inst.to_networkx()
        assert nx.is_tree(g)
        assert nx.shortest_path_length(g, inst.starts[0], inst.goals[0]) == nx.diameter(g)


def test_risky_ratio_costs_and_support_policies():
    inst = generate(num_nodes=20, num_agents=2, density="dense", seed=1, risky_ratio=0.5)
    assert len(inst.risky_edges) == round(0.5 * inst.num_edges)
    for r in inst.risky_edges:
        assert inst.edge_cost[inst.edge_between(r.u, r.v)] == 2.0 and r.reduced_cost == 0.5
        assert r.support_nodes == (r.u, r.v)
    normal = ~inst.edge_risky
    assert np.all(inst.edge_cost[normal] == 1.0)

    nb = generate(num_nodes=20, num_agents=2, density="dense", seed=1, support="neighbors", support_size=2)
    for r in nb.risky_edges:
        allowed = {r.u, r.v, *nb.neighbors[r.u].tolist(), *nb.neighbors[r.v].tolist()}
        assert {r.u, r.v} <= set(r.support_nodes) <= allowed and len(r.support_nodes) <= 4
    anyp = generate(num_nodes=20, num_agents=2, density="dense", seed=1, support="any", support_size=3)
    assert all(len(r.support_nodes) == 3 for r in anyp.risky_edges)


def test_jitter_keeps_reduced_below_nominal_and_per_agent_goals():
    inst = generate(num_nodes=25, num_agents=4, density="moderate", seed=2, cost_jitter=0.9,
                    common_endpoints=False, support_cost=0.3)
    assert len(set(inst.edge_cost.tolist())) > 5
    assert all(r.reduced_cost <= inst.edge_cost[inst.edge_between(r.u, r.v)] for r in inst.risky_edges)
    assert inst.support_cost == 0.3 and len(set(inst.goals)) > 1


def test_bad_options_are_rejected():
    for bad in [dict(num_nodes=1), dict(density="huge"), dict(risky_ratio=1.5), dict(support="all"),
                dict(reduced_cost=3.0), dict(num_agents=0)]:
        with pytest.raises(ValueError):
            generate(GeneratorConfig(), seed=0, **bad)
