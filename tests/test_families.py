"""Hard-regime instance families (gnncoord.families) and ``gnncoord generate --family``."""

import hashlib
import json
from collections import Counter

import networkx as nx
import numpy as np
import pytest

from gnncoord import Instance
from gnncoord.cli import main
from gnncoord.families import FAMILIES, default_num_hubs, generate_family, roadmap_base_costs
from gnncoord.generator import generate
from gnncoord.graphs import grid_graph, roadmap_graph, voronoi_graph


def digest(inst: Instance) -> str:
    return hashlib.sha256(json.dumps(inst.to_dict(), sort_keys=True).encode()).hexdigest()


def neighbours(inst: Instance) -> dict[int, set[int]]:
    nbrs = {i: set() for i in range(inst.num_nodes)}
    for u, v, _ in inst.edges:
        nbrs[u].add(v)
        nbrs[v].add(u)
    return nbrs


@pytest.mark.parametrize("family", FAMILIES)
def test_same_seed_same_instance_other_seed_differs(family):
    a, b = generate_family(family, 60, 8, 3), generate_family(family, 60, 8, 3)
    assert digest(a) == digest(b)
    assert digest(generate_family(family, 60, 8, 4)) != digest(a)
    # a Generator is consumed: two draws from one generator differ, and replay from the same seed
    rng = np.random.default_rng(3)
    first, second = generate_family(family, 60, 8, rng), generate_family(family, 60, 8, rng)
    assert digest(first) == digest(a) and digest(second) != digest(a)


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("num_nodes,num_agents", [(4, 1), (7, 3), (50, 16), (300, 64)])
def test_connected_exact_size_and_team(family, num_nodes, num_agents):
    inst = generate_family(family, num_nodes, num_agents, num_nodes + num_agents)
    assert inst.num_nodes == num_nodes and inst.num_agents == num_agents
    assert inst.name == f"{family}-n{num_nodes}-a{num_agents}" and inst.meta == {}
    g = inst.to_networkx()
    assert g.number_of_nodes() == num_nodes and nx.is_connected(g)
    assert all(s != t for s, t in zip(inst.starts, inst.goals))
    assert all(c > 0 for _, _, c in inst.edges)
    assert Instance.from_dict(inst.to_dict()) == inst


def test_roadmap_costs_are_scaled_euclidean_lengths():
    n, seed = 200, 11
    inst = generate_family("roadmap", n, 4, seed)
    points, edges = roadmap_graph(n, np.random.default_rng(seed), 4)  # the family's first draws
    assert [(u, v) for u, v, _ in inst.edges] == [tuple(e) for e in edges.tolist()]
    length = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    base = roadmap_base_costs(points, edges)
    assert abs(base.mean() - 1.0) < 1e-3
    np.testing.assert_allclose(base, length / length.mean(), atol=6e-5)
    risky = {(r.u, r.v) for r in inst.risky_edges}
    normal = [i for i, (u, v, _) in enumerate(inst.edges) if (u, v) not in risky]
    np.testing.assert_array_equal(inst.edge_cost[normal], base[normal])
    # every point is joined to its 4 nearest others (the k-NN graph plus connecting joins)
    nbrs = neighbours(inst)
    dist = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    for i in range(0, n, 17):
        assert set(np.argsort(dist[i])[1:5].tolist()) <= nbrs[i]


def test_roadmap_sparse_k_is_made_connected_by_shortest_joins():
    points, edges = roadmap_graph(400, np.random.default_rng(5), 1)
    g = nx.Graph(edges.tolist())
    assert g.number_of_nodes() == 400 and nx.is_connected(g)
    assert len(edges) >= 399


def test_grid_edges_join_adjacent_cells_only():
    n, seed = 150, 2
    inst = generate_family("grid", n, 6, seed)
    cells, edges = grid_graph(n, np.random.default_rng(seed), 0.2)
    assert [(u, v) for u, v, _ in inst.edges] == [tuple(e) for e in edges.tolist()]
    assert len({tuple(c) for c in cells.tolist()}) == n
    assert np.all(np.abs(cells[edges[:, 0]] - cells[edges[:, 1]]).sum(axis=1) == 1)
    # the induced subgraph: every pair of adjacent kept cells is an edge
    where = {tuple(c): i for i, c in enumerate(cells.tolist())}
    adjacent = {(min(i, where[(r + dr, c + dc)]), max(i, where[(r + dr, c + dc)]))
                for i, (r, c) in enumerate(cells.tolist()) for dr, dc in ((0, 1), (1, 0)) if (r + dr, c + dc) in where}
    assert adjacent == {(u, v) for u, v, _ in inst.edges}
    assert max(len(s) for s in neighbours(inst).values()) <= 4
    assert set(inst.edge_cost[~np.isin(np.arange(inst.num_edges), [
        i for i, (u, v, _) in enumerate(inst.edges) if (u, v) in {(r.u, r.v) for r in inst.risky_edges}])]) == {1.0}


@pytest.mark.parametrize("family", FAMILIES)
def test_risky_edges_costs_and_support(family):
    inst = generate_family(family, 400, 8, 1)
    m = inst.num_edges
    assert len(inst.risky_edges) == round(0.3 * m)
    cost = {(u, v): c for u, v, c in inst.edges}
    if family in ("roadmap", "voronoi"):  # Euclidean base costs
        rng = np.random.default_rng(1)
        points, edges = roadmap_graph(400, rng, 4) if family == "roadmap" else voronoi_graph(400, rng)
        base = dict(zip(map(tuple, edges.tolist()), roadmap_base_costs(points, edges).tolist()))
    else:
        base = {key: 1.0 for key in cost}
    nbrs = neighbours(inst)
    sizes = Counter()
    for r in inst.risky_edges:
        b, c = base[(r.u, r.v)], cost[(r.u, r.v)]
        assert 2 * b - 1e-4 <= c <= 3 * b + 1e-4
        assert 0.3 * b - 1e-4 <= r.reduced_cost <= 0.6 * b + 1e-4 and r.reduced_cost <= c
        z = set(r.support_nodes)
        assert {r.u, r.v} <= z <= {r.u, r.v} | nbrs[r.u] | nbrs[r.v]
        assert len(z) == 2 + min(2, len((nbrs[r.u] | nbrs[r.v]) - {r.u, r.v}))
        sizes[len(z)] += 1
    assert sizes[4] > 0
    assert inst.support_cost == 0.0


def test_options_change_what_they_say():
    base = dict(risky_fraction=0.5, support_size=0, support_cost=0.25, hub_fraction=1.0, num_hubs=1)
    for family in FAMILIES:
        inst = generate_family(family, 80, 10, 0, **base)
        assert len(inst.risky_edges) == round(0.5 * inst.num_edges)
        assert all(len(r.support_nodes) == 2 for r in inst.risky_edges)
        assert inst.support_cost == 0.25 and len(set(inst.goals)) == 1
        assert generate_family(family, 80, 10, 0, risky_fraction=0.0).risky_edges == ()
    dense = generate_family("random", 60, 2, 0, density="dense")
    sparse = generate_family("random", 60, 2, 0, density="sparse")
    assert sparse.num_edges == 59 < dense.num_edges
    assert generate_family("roadmap", 60, 2, 0, k=8).num_edges > generate_family("roadmap", 60, 2, 0).num_edges
    jittered = generate_family("grid", 60, 2, 0, cost_jitter=0.5, risky_fraction=0.0)
    assert len(set(jittered.edge_cost.tolist())) > 1 and all(0.5 <= c <= 1.5 for c in jittered.edge_cost)


def test_random_family_draws_the_generators_graphs():
    for seed in range(3):
        for density in ("sparse", "moderate", "dense"):
            old = generate(None, seed, num_nodes=25, num_agents=2, density=density)
            new = generate_family("random", 25, 2, seed, density=density)
            assert [(u, v) for u, v, _ in old.edges] == [(u, v) for u, v, _ in new.edges]


def test_hub_goals_are_shared():
    assert [default_num_hubs(k) for k in (1, 2, 8, 9, 16, 64)] == [1, 1, 1, 2, 2, 4]
    for family in FAMILIES:
        for seed in range(5):
            inst = generate_family(family, 100, 16, seed)
            counts = Counter(inst.goals)
            shared = sum(c for c in counts.values() if c >= 2)
            assert shared >= 8  # 8 hub agents on at most 2 hubs
            assert len(counts) >= 3  # and the other 8 go elsewhere (100 nodes: nearly all distinct)


@pytest.mark.parametrize("call,words", [
    (lambda: generate_family("lattice", 10, 2, 0), "family must be one of"),
    (lambda: generate_family("roadmap", 3, 2, 0), "num_nodes"),
    (lambda: generate_family("grid", 10, 0, 0), "num_agents"),
    (lambda: generate_family("grid", 10.0, 2, 0), "num_nodes"),
    (lambda: generate_family("random", 10, 2, -1), "seed"),
    (lambda: generate_family("random", 10, 2, 0, risky_fraction=1.5), "risky_fraction"),
    (lambda: generate_family("random", 10, 2, 0, hub_fraction=-0.1), "hub_fraction"),
    (lambda: generate_family("random", 10, 2, 0, support_size=-1), "support_size"),
    (lambda: generate_family("random", 10, 2, 0, support_cost=float("nan")), "support_cost"),
    (lambda: generate_family("random", 10, 2, 0, num_hubs=11), "num_hubs"),
    (lambda: generate_family("random", 10, 2, 0, density="thick"), "density"),
    (lambda: generate_family("random", 10, 2, 0, cost_jitter=1.0), "cost_jitter"),
    (lambda: generate_family("grid", 10, 2, 0, obstacle_ratio=0.6), "obstacle_ratio"),
    (lambda: generate_family("roadmap", 10, 2, 0, k=0), "k must be"),
    (lambda: generate_family("roadmap", 10, 2, 0, density="dense"), "no option 'density'"),
    (lambda: generate_family("grid", 10, 2, 0, k=3), "no option 'k'"),
])
def test_bad_options_raise_value_error(call, words):
    with pytest.raises(ValueError, match=words):
        call()


# ---------------------------------------------------------------------- CLI
def run_cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_error_line(code, err, *words):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]


def test_cli_family_writes_valid_instances(tmp_path, capsys):
    out = tmp_path / "road.json"
    code, _, err = run_cli(capsys, "generate", "--family", "roadmap", "--nodes", 40, "--agents", 6, "--seed", 9,
                           "--support-cost", 0.5, "--out", out)
    assert code == 0, err
    d = json.loads(out.read_text())
    inst = Instance.from_dict(d)
    assert inst.num_nodes == 40 and inst.num_agents == 6 and inst.support_cost == 0.5
    assert (d["seed"], d["index"], d["family"]) == (9, 0, "roadmap")
    assert inst == generate_family("roadmap", 40, 6, 9, support_cost=0.5)

    code, text, _ = run_cli(capsys, "generate", "--family", "random", "--nodes", 30, "--agents", 4, "--seed", 1,
                            "--count", 3, "--risky-ratio", 0.5, "--support", "endpoints")
    lines = [json.loads(line) for line in text.splitlines()]
    assert code == 0 and len(lines) == 3 and [d["index"] for d in lines] == [0, 1, 2]
    assert all(d["density"] == "moderate" and d["family"] == "random" for d in lines)
    for d in lines:
        inst = Instance.from_dict(d)
        assert len(inst.risky_edges) == round(0.5 * inst.num_edges)
        assert all(len(r.support_nodes) == 2 for r in inst.risky_edges)

    code, text, _ = run_cli(capsys, "generate", "--family", "grid", "--nodes", 30, "--agents", 4, "--seed", 1,
                            "--jitter", 0.2, "--per-agent-goals")
    assert code == 0 and Instance.from_dict(json.loads(text)).num_nodes == 30


@pytest.mark.parametrize("args,words", [
    (["--family", "lattice"], ["--family", "invalid choice"]),
    (["--family", "roadmap", "--density", "dense"], ["--density", "random only"]),
    (["--family", "roadmap", "--jitter", "0.1"], ["--jitter"]),
    (["--family", "grid", "--support", "any"], ["--support any"]),
    (["--family", "grid", "--risky-ratio", "2"], ["risky_fraction"]),
    (["--family", "grid", "--nodes", "3"], ["num_nodes"]),
    ([], ["--density"]),
])
def test_cli_family_errors(capsys, args, words):
    defaults = [x for flag, value in [("--nodes", "10"), ("--agents", "2"), ("--seed", "0")] if flag not in args
                for x in (flag, value)]
    code, out, err = run_cli(capsys, "generate", *defaults, *args)
    assert_one_error_line(code, err, *words)
    assert out == ""


def test_cli_without_family_is_unchanged(capsys):
    code, text, _ = run_cli(capsys, "generate", "--nodes", 9, "--agents", 3, "--density", "moderate", "--seed", 7)
    assert code == 0
    d = json.loads(text)
    expected = generate(None, np.random.default_rng(7), num_nodes=9, num_agents=3, density="moderate")
    assert Instance.from_dict(d) == expected
    assert (d["seed"], d["index"], d["density"]) == (7, 0, "moderate") and "family" not in d
    code, text, _ = run_cli(capsys, "generate", "--nodes", 9, "--agents", 3, "--density", "dense", "--seed", 7,
                            "--support", "neighbors", "--support-size", 1, "--jitter", 0.3, "--risky-ratio", 0.5,
                            "--per-agent-goals")
    expected = generate(None, np.random.default_rng(7), num_nodes=9, num_agents=3, density="dense",
                        support="neighbors", support_size=1, cost_jitter=0.3, risky_ratio=0.5,
                        common_endpoints=False)
    assert code == 0 and Instance.from_dict(json.loads(text)) == expected


def test_voronoi_edges_are_the_sites_whose_cells_share_a_ridge_and_the_graph_is_planar():
    import networkx as nx
    from scipy.spatial import Voronoi

    for seed, n in ((0, 30), (1, 200), (2, 7)):
        points, edges = voronoi_graph(n, np.random.default_rng(seed))
        ridges = {tuple(sorted(map(int, p))) for p in Voronoi(points).ridge_points}
        assert {tuple(e) for e in edges.tolist()} == ridges
        graph = nx.Graph(edges.tolist())
        assert nx.is_connected(graph) and graph.number_of_nodes() == n
        assert nx.check_planarity(graph)[0] and len(edges) <= 3 * n - 6


def test_voronoi_graphs_of_degenerate_points_are_still_connected(monkeypatch):
    class OnALine:  # every point on y = x: Qhull cannot triangulate them
        def random(self, shape):
            t = np.linspace(0.0, 1.0, shape[0])[::-1]
            return np.stack([t, t], axis=1)

    points, edges = voronoi_graph(6, OnALine())
    assert len(edges) == 5 and sorted(np.bincount(edges.ravel(), minlength=6).tolist()) == [1, 1, 2, 2, 2, 2]
    twin = generate_family("voronoi", 4, 2, seed=0)
    assert twin.num_nodes == 4 and twin.name == "voronoi-n4-a2"
