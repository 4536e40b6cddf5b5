"""Node positions (SPEC section 4): optional, validated, written by the families that have them, ignored by solvers."""

import copy
import gzip
import json

import numpy as np
import pytest
from test_instance import VALID

from gnncoord.benchmarking import instance_fingerprint
from gnncoord.families import generate_family
from gnncoord.hard_datasets import hard_instances
from gnncoord.instance import Instance, InstanceError, load_instances, save_instances
from gnncoord.methods import solve

PLACED_FAMILIES = ("roadmap", "grid", "voronoi")


@pytest.mark.parametrize("family", PLACED_FAMILIES)
def test_families_with_maps_write_positions(family):
    inst = generate_family(family, 60, 4, seed=3)
    assert inst.positions is not None and inst.positions.shape == (60, 2)
    assert np.isfinite(inst.positions).all()
    assert len({tuple(p) for p in inst.positions.tolist()}) == 60, "two nodes drawn at one point"
    assert not inst.positions.flags.writeable


def test_grid_positions_are_cells_and_edges_join_neighbours():
    inst = generate_family("grid", 80, 2, seed=1)
    xy = inst.positions
    assert np.array_equal(xy, np.round(xy))
    steps = np.abs(xy[inst.edge_u] - xy[inst.edge_v]).sum(axis=1)
    assert np.all(steps == 1), "a grid edge joins two cells one step apart"


def test_random_graphs_have_none_and_files_without_positions_are_unchanged():
    inst = generate_family("random", 30, 3, seed=0)
    assert inst.positions is None and "positions" not in inst.to_dict()
    plain = Instance.from_dict(VALID)
    assert plain.positions is None and set(plain.to_dict()) == set(VALID)


@pytest.mark.parametrize("suffix", [".json", ".jsonl", ".jsonl.gz"])
def test_positions_round_trip(tmp_path, suffix):
    insts = [generate_family(f, 40, 3, seed=s) for s, f in enumerate(PLACED_FAMILIES)]
    insts = insts[:1] if suffix == ".json" else insts + [generate_family("random", 20, 2, seed=5)]
    path = tmp_path / f"x{suffix}"
    save_instances(path, insts)
    back = load_instances(path)
    assert back == insts
    for a, b in zip(insts, back):
        assert (a.positions is None) == (b.positions is None)
        if a.positions is not None:
            assert np.array_equal(a.positions, b.positions)
    if suffix.endswith(".gz"):
        assert "positions" in gzip.decompress(path.read_bytes()).decode().splitlines()[0]


def test_positions_take_no_part_in_the_problem():
    inst = generate_family("roadmap", 40, 4, seed=2)
    bare = Instance.from_dict({k: v for k, v in inst.to_dict().items() if k != "positions"})
    assert bare == inst and hash(bare) == hash(inst)
    assert instance_fingerprint(bare.to_dict()) == instance_fingerprint(inst.to_dict())
    for method in ("naive", "subteam"):
        with_pos = solve(inst, method, time_limit=1.0, work_limit=20) if method == "subteam" else solve(inst, method)
        without = solve(bare, method, time_limit=1.0, work_limit=20) if method == "subteam" else solve(bare, method)
        assert with_pos.plan == without.plan and with_pos.cost == without.cost


def test_with_meta_and_networkx_keep_positions():
    inst = generate_family("voronoi", 30, 2, seed=4)
    assert np.array_equal(inst.with_meta(label=1).positions, inst.positions)
    back = Instance.from_networkx(inst.to_networkx())
    assert np.array_equal(back.positions, inst.positions)


@pytest.mark.parametrize("value,words", [
    ("here", ["positions", "list"]),
    ([[0, 0]] * 3, ["positions", "3 pairs for 4 nodes"]),
    ([[0, 0], [1, 0], [2], [3, 0]], ["positions[2]", "pair"]),
    ([[0, 0], [1, 0], [2, "x"], [3, 0]], ["positions[2][1]", "finite number"]),
    ([[0, 0], [1, 0], [2, float("inf")], [3, 0]], ["positions[2][1]", "finite number"]),
    ([[0, 0], [1, True], [2, 0], [3, 0]], ["positions[1][1]", "finite number"]),
])
def test_malformed_positions_are_rejected_naming_the_field(value, words):
    d = copy.deepcopy(VALID)
    d["positions"] = value
    with pytest.raises(InstanceError) as err:
        Instance.from_dict(d)
    for w in words:
        assert w in str(err.value)


def test_shipped_hard_files_carry_the_generators_positions():
    path = "data/hard/hard_n50_a8_s40508.jsonl"
    shipped = load_instances(path)
    drawn = hard_instances(50, 8, shipped[0].meta["seed"])
    for a, b in zip(shipped, drawn):
        assert instance_fingerprint(a.to_dict()) == instance_fingerprint(b.to_dict())
        assert (a.positions is None) == (b.positions is None) == (a.meta["family"] == "random-paid")
        if a.positions is not None:
            assert np.array_equal(a.positions, b.positions)
    json.dumps(shipped[0].to_dict())  # still plain JSON
