"""Instance validation (SPEC section 4), JSON and networkx round trips, ADJ / SUP arrays."""

import copy
import json

import numpy as np
import pytest
from conftest import make

from gnncoord import Instance, InstanceError, load_instances, save_instances
from gnncoord.generator import generate
from gnncoord.instance import NO_EDGE

VALID = {
    "num_nodes": 4,
    "edges": [{"u": 0, "v": 1, "cost": 1.0}, {"u": 1, "v": 2, "cost": 2.0}, {"u": 2, "v": 3, "cost": 1.0}],
    "risky_edges": [{"u": 1, "v": 2, "reduced_cost": 0.5, "support_nodes": [1, 0]}],
    "support_cost": 0.0,
    "starts": [0, 0],
    "goals": [3, 3],
    "name": "optional free text",
}


def mutated(path, value):
    d = copy.deepcopy(VALID)
    target = d
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return d


# (mutation, words the message must contain: the field and the offending value)
MALFORMED = [
    (mutated(["edges", 0, "v"], 9), ["edges[0].v", "unknown node 9"]),
    (mutated(["edges", 1, "v"], 1), ["edges[1]", "self-loop"]),
    (mutated(["edges", 2], {"u": 1, "v": 0, "cost": 3.0}), ["edges[2]", "duplicate edge"]),
    (mutated(["edges", 0, "cost"], -1.0), ["edges[0].cost", "-1.0"]),
    (mutated(["edges", 0, "cost"], float("inf")), ["edges[0].cost", "finite"]),
    (mutated(["edges", 0, "cost"], 0), ["edges[0].cost", "> 0"]),
    (mutated(["risky_edges", 0, "reduced_cost"], 2.5), ["risky_edges[0].reduced_cost", "2.5", "exceeds"]),
    (mutated(["risky_edges", 0, "support_nodes"], []), ["risky_edges[0].support_nodes", "non-empty"]),
    (mutated(["risky_edges", 0, "support_nodes"], [1, 7]), ["risky_edges[0].support_nodes[1]", "7"]),
    (mutated(["risky_edges", 0, "v"], 3), ["risky_edges[0]", "not listed in edges"]),
    (mutated(["goals"], [3]), ["goals", "1 goals for 2 starts"]),
    (mutated(["starts"], [0, "a"]), ["starts[1]", "'a'"]),
    (mutated(["num_nodes"], 1), ["num_nodes", "1"]),
    (mutated(["num_nodes"], KeyError), ["num_nodes", "missing"]),
    (mutated(["support_cost"], -0.5), ["support_cost", "-0.5"]),
    (mutated(["edges"], {"u": 0}), ["edges", "must be a list"]),
    (mutated(["edges", 1], [1, 2, 2.0]), ["edges[1]", "object"]),
    (mutated(["edges", 1, "cost"], True), ["edges[1].cost", "True"]),
    ({**VALID, "edges": VALID["edges"][:1] + VALID["edges"][2:], "risky_edges": []},
     ["goals[0]", "unreachable", "starts[0]"]),
]


@pytest.mark.parametrize("bad,words", MALFORMED, ids=[w[0] + ":" + w[1] for _, w in MALFORMED])
def test_malformed_instance_names_field_and_value(bad, words):
    with pytest.raises(InstanceError) as exc:
        Instance.from_dict(bad)
    for w in words:
        assert w in str(exc.value)


def test_extra_keys_are_kept_but_ignored():
    inst = Instance.from_dict({**VALID, "optimal_cost": 3.5, "density": "sparse"})
    assert inst == Instance.from_dict(VALID)
    assert inst.meta == {"optimal_cost": 3.5, "density": "sparse"}
    assert inst.to_dict()["optimal_cost"] == 3.5


def test_edges_normalised_and_support_nodes_sorted():
    inst = Instance.from_dict(mutated(["edges", 1], {"u": 2, "v": 1, "cost": 2.0}))
    assert inst.edges[1] == (1, 2, 2.0)
    assert inst.risky_edges[0].support_nodes == (0, 1)


def test_json_round_trip(tmp_path):
    insts = [generate(num_nodes=n, num_agents=k, density=d, seed=n + k, support="any", cost_jitter=0.3,
                      common_endpoints=False) for n, k, d in [(5, 1, "sparse"), (12, 3, "dense"), (30, 4, "moderate")]]
    save_instances(tmp_path / "many.jsonl", insts)
    assert load_instances(tmp_path / "many.jsonl") == insts
    save_instances(tmp_path / "one.json", insts[:1])
    assert load_instances(tmp_path / "one.json") == insts[:1]
    for inst in insts:
        assert Instance.from_dict(json.loads(json.dumps(inst.to_dict()))) == inst


def test_networkx_round_trip():
    inst = generate(num_nodes=15, num_agents=3, density="dense", seed=4, support="neighbors", support_cost=0.2)
    g = inst.to_networkx()
    assert g.number_of_edges() == inst.num_edges
    risky = [(u, v) for u, v, a in g.edges(data=True) if a["risky"]]
    assert len(risky) == len(inst.risky_edges)
    u, v = inst.risky_edges[0].u, inst.risky_edges[0].v
    assert g.edges[u, v]["reduced_cost"] == inst.risky_edges[0].reduced_cost
    assert g.edges[u, v]["support_nodes"] == list(inst.risky_edges[0].support_nodes)
    back = Instance.from_networkx(g)
    # networkx iterates edges node by node, so only the order of the edge list may differ
    assert sorted(back.edges) == sorted(inst.edges)
    assert sorted(back.risky_edges, key=lambda r: (r.u, r.v)) == sorted(inst.risky_edges, key=lambda r: (r.u, r.v))
    assert (back.starts, back.goals, back.support_cost, back.name) == (inst.starts, inst.goals, inst.support_cost,
                                                                      inst.name)


def test_adjacency_and_support_tensor(path4):
    adj = path4.adjacency_matrix()
    assert adj[1, 2] == adj[2, 1] == 2.0 and adj[0, 2] == NO_EDGE and adj[0, 0] == NO_EDGE
    sup = path4.support_tensor()
    assert sup[0, 1, 2] == sup[0, 2, 1] == 0.5  # node 0 supports {1, 2}
    assert sup[1, 1, 2] == 0.5
    assert sup[3, 1, 2] == 2.0  # node 3 cannot
    assert sup[3, 0, 1] == 1.0 and sup[2, 0, 3] == NO_EDGE
    assert np.array_equal(sup[2], adj)


def test_neighbours_sorted(path4):
    assert [nb.tolist() for nb in path4.neighbors] == [[1], [0, 2], [1, 3], [2]]


def test_load_errors_name_the_file_and_line(tmp_path):
    with pytest.raises(InstanceError, match="no such file"):
        load_instances(tmp_path / "missing.json")
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps(VALID) + "\n" + "{not json\n")
    with pytest.raises(InstanceError, match=r"bad.jsonl line 2: invalid JSON"):
        load_instances(bad)
    bad.write_text(json.dumps(VALID) + "\n" + json.dumps(mutated(["edges", 0, "v"], 9)) + "\n")
    with pytest.raises(InstanceError, match=r"line 2: edges\[0\].v"):
        load_instances(bad)
    empty = tmp_path / "empty.json"
    empty.write_text("\n")
    with pytest.raises(InstanceError, match="empty"):
        load_instances(empty)


def test_make_helper_builds_valid_instances():
    inst = make(3, [(0, 1, 1.0), (1, 2, 1.0)])
    assert inst.num_agents == 2 and inst.goals == (2, 2)


# ---------------------------------------------------------------------- size limits (docs/sizes.md)
def test_oversized_counts_name_field_and_limit(monkeypatch):
    import gnncoord.instance as instance_module

    with pytest.raises(InstanceError, match=r"num_nodes: 1,000,000,000 nodes, above the limit of 10,000,000"):
        Instance.from_dict({**VALID, "num_nodes": 10**9})
    with pytest.raises(InstanceError, match=r"starts: 10,001 agents, above the limit of 10,000"):
        Instance.from_dict({**VALID, "starts": [0] * 10_001, "goals": [3] * 10_001})
    monkeypatch.setattr(instance_module, "MAX_EDGES", 2)
    with pytest.raises(InstanceError, match=r"edges: 3 edges, above the limit of 2"):
        Instance.from_dict(VALID)
    monkeypatch.setattr(instance_module, "MAX_EDGES", 10)
    monkeypatch.setattr(instance_module, "MAX_SUPPORT_ENTRIES", 1)
    with pytest.raises(InstanceError, match=r"risky_edges\[0\].support_nodes: 2 support entries in all, above"):
        Instance.from_dict(VALID)


@pytest.mark.parametrize("costs", [[1e308, 1e308, 1.0], [2e299, 2e299, 2e299]])
def test_costs_whose_sums_overflow_are_refused(costs):
    d = copy.deepcopy(VALID)
    for e, c in zip(d["edges"], costs):
        e["cost"] = c
    d["risky_edges"] = []
    with pytest.raises(InstanceError, match="costs too large"):
        Instance.from_dict(d)


def test_duplicates_found_in_file_order():
    d = copy.deepcopy(VALID)
    d["edges"] += [{"u": 3, "v": 2, "cost": 1.0}, {"u": 1, "v": 0, "cost": 1.0}]
    with pytest.raises(InstanceError, match=r"edges\[3\]: duplicate edge \{3, 2\} \(already edges\[2\]\)"):
        Instance.from_dict(d)
    d = copy.deepcopy(VALID)
    d["risky_edges"] += [{"u": 2, "v": 1, "reduced_cost": 0.5, "support_nodes": [3]}]
    with pytest.raises(InstanceError, match=r"risky_edges\[1\]: duplicate risky edge \{2, 1\}"):
        Instance.from_dict(d)


def test_deep_huge_and_oversized_files(tmp_path, monkeypatch):
    import gnncoord.instance as instance_module

    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(InstanceError, match=r"deep.json: JSON nested too deeply"):
        load_instances(deep)
    lines = tmp_path / "deep.jsonl"
    lines.write_text(json.dumps(VALID) + "\n" + '{"a": ' * 50_000 + "1" + "}" * 50_000 + "\n")
    with pytest.raises(InstanceError, match=r"deep.jsonl line 2: JSON nested too deeply"):
        load_instances(lines)
    huge = tmp_path / "huge.json"
    huge.write_text(json.dumps(VALID).replace('"num_nodes": 4', '"num_nodes": ' + "9" * 5000))
    with pytest.raises(InstanceError, match=r"huge.json: invalid JSON"):
        load_instances(huge)
    good = tmp_path / "good.json"
    good.write_text(json.dumps(VALID))
    monkeypatch.setattr(instance_module, "MAX_FILE_BYTES", 100)
    with pytest.raises(InstanceError, match=r"good.json: file of [0-9,]+ bytes, above the limit of 100 bytes"):
        load_instances(good)


def test_dense_views_refuse_big_graphs():
    from gnncoord.instance import MAX_DENSE_NODES

    n = MAX_DENSE_NODES + 1
    inst = make(n, [(i, i + 1, 1.0) for i in range(n - 1)], [(0, 1, 0.5, (2,))])
    with pytest.raises(ValueError, match="dense n x n view"):
        inst.adjacency_matrix()
    with pytest.raises(ValueError, match="dense n x n view"):
        inst.support_tensor()


def test_sparse_views_agree_with_the_edge_lists(path4):
    inst = generate(num_nodes=25, num_agents=2, density="dense", seed=3, support="any")
    for e, (u, v, _) in enumerate(inst.edges):
        assert inst.edge_between(u, v) == inst.edge_between(v, u) == e
    assert inst.edge_between(0, 0) == -1
    for r in inst.risky_edges:
        e = inst.edge_between(r.u, r.v)
        assert inst.edge_risky[e] and inst.edge_reduced_cost[e] == r.reduced_cost
        ptr = inst.support_indptr
        assert inst.support_index[1, ptr[e]:ptr[e + 1]].tolist() == list(r.support_nodes)
    assert inst.edge_risky.sum() == len(inst.risky_edges)
    assert inst.degrees.tolist() == [len(nb) for nb in inst.neighbors]
