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
