"""Animated plans (``gnncoord render --animate``): what a frame shows comes from the replay; one frame per step."""

import json
import re

import numpy as np
import pytest
from PIL import Image
from test_cli import assert_one_error_line, call
from test_instance import VALID

import gnncoord.animate as animate_module
from gnncoord.animate import (
    NOT_CROSSED,
    SUPPORTED,
    UNSUPPORTED,
    AnimationError,
    Panel,
    animate,
    animation_format,
    timeline,
)
from gnncoord.dynamics import replay
from gnncoord.families import generate_family
from gnncoord.instance import Instance, load_instances, save_instances
from gnncoord.methods import solve
from gnncoord.render import RenderSizeError

# VALID: 0 - 1 = 2 - 3, the risky edge 1-2 supported from 0 or 1. Agent 0 crosses it while agent 1
# supports from node 0; later agent 1 crosses it alone.
HAND_PLAN = [[1, 4], [2, 4], [3, 1], [3, 2], [3, 3]]
HARD_500 = "data/hard/hard_n500_a64_s45064.jsonl"


@pytest.fixture(scope="module")
def small():
    return Instance.from_dict(VALID)


@pytest.fixture(scope="module")
def placed():
    inst = generate_family("roadmap", 40, 4, seed=7)
    return inst, solve(inst, "naive").plan, solve(inst, "subteam", time_limit=2.0, work_limit=10).plan


def test_timeline_follows_the_dynamics_by_hand(small):
    tl = timeline(small, HAND_PLAN)
    risky_edge = int(small.edge_between([1], [2])[0])
    assert tl.steps == 5 and tl.risky_ids.tolist() == [risky_edge]
    assert tl.positions[:, 0].tolist() == [0, 1, 2, 3, 3, 3]
    assert tl.risky_state[:, 0].tolist() == [NOT_CROSSED, NOT_CROSSED, SUPPORTED, SUPPORTED, UNSUPPORTED,
                                             UNSUPPORTED]
    assert tl.crossings[1].tolist() == [[0, risky_edge, 1]] and tl.crossings[3].tolist() == [[1, risky_edge, 0]]
    assert tl.links[1].tolist() == [[1, risky_edge]]
    assert all(len(tl.links[t]) == 0 for t in (0, 2, 3, 4)), "a support with nothing crossing links nothing"
    assert tl.cost[-1] == pytest.approx(replay(small, HAND_PLAN).cost) and tl.reached


def test_timeline_matches_replay_on_a_large_plan():
    inst = load_instances(HARD_500)[0]
    plan = inst.meta["best_plan"]
    tl, rep = timeline(inst, plan), replay(inst, plan)
    assert tl.cost[-1] == pytest.approx(rep.cost) and np.all(np.diff(tl.cost) >= 0)
    assert sum(int(c[:, 2].sum()) for c in tl.crossings) == rep.cc
    assert sum(int((1 - c[:, 2]).sum()) for c in tl.crossings) == rep.rc
    assert rep.cc > 0, "the labelled plan is coordinated: some crossing is supported"


def gif_frames(path):
    with Image.open(path) as im:
        return im.n_frames


def svg_frames(text):
    counts = {int(m) for m in re.findall(r'data-frames="(\d+)"', text)}
    return counts.pop(), text.count('class="step"')


def test_every_format_has_one_frame_per_step_plus_one(tmp_path, placed):
    inst, naive, _ = placed
    panel = [Panel("naive", timeline(inst, naive))]
    assert animate(inst, panel, tmp_path / "a.gif") == len(naive) + 1
    assert gif_frames(tmp_path / "a.gif") == len(naive) + 1
    assert animate(inst, panel, tmp_path / "a.svg") == len(naive) + 1
    svg = (tmp_path / "a.svg").read_text()
    assert svg.startswith("<svg") and svg_frames(svg) == (len(naive) + 1, len(naive) + 1)
    assert animate(inst, panel, tmp_path / "a.html") == len(naive) + 1
    page = (tmp_path / "a.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and "<svg" in page and "pauseAnimations" in page
    pytest.importorskip("imageio_ffmpeg")
    import imageio

    assert animate(inst, panel, tmp_path / "a.mp4") == len(naive) + 1
    with imageio.get_reader(tmp_path / "a.mp4") as reader:
        assert reader.count_frames() == len(naive) + 1


def test_side_by_side_holds_the_shorter_plan(tmp_path, placed):
    inst, naive, searched = placed
    panels = [Panel("naive", timeline(inst, naive)), Panel("subteam", timeline(inst, searched))]
    frames = max(len(naive), len(searched)) + 1
    assert animate(inst, panels, tmp_path / "s.gif") == frames == gif_frames(tmp_path / "s.gif")
    with Image.open(tmp_path / "s.gif") as im:
        assert im.size[0] >= 2 * 600, "two panels side by side"
    animate(inst, panels, tmp_path / "s.svg")
    assert svg_frames((tmp_path / "s.svg").read_text()) == (frames, 2 * frames)


def test_svg_agents_move_only_along_edges(tmp_path, placed):
    inst, naive, _ = placed
    tl = timeline(inst, naive)
    for t in range(tl.steps):
        moved = tl.positions[t] != tl.positions[t + 1]
        edges = inst.edge_between(tl.positions[t, moved], tl.positions[t + 1, moved])
        assert (edges >= 0).all()


def test_refusals(tmp_path, placed, monkeypatch):
    inst, naive, _ = placed
    panel = Panel("naive", timeline(inst, naive))
    with pytest.raises(AnimationError, match="unknown animation format"):
        animation_format(tmp_path / "x.avi")
    with pytest.raises(AnimationError, match="at least one plan"):
        animate(inst, [], tmp_path / "x.gif")
    monkeypatch.setattr(animate_module, "MAX_ANIMATION_STEPS", len(naive) - 1)
    with pytest.raises(AnimationError, match="steps, above"):
        animate(inst, [panel], tmp_path / "x.gif")
    monkeypatch.setattr(animate_module, "MAX_ANIMATION_AGENTS", inst.num_agents - 1)
    with pytest.raises(AnimationError, match="told apart"):
        animate(inst, [panel], tmp_path / "x.gif")
    big = generate_family("random", 600, 2, seed=0)  # no positions: a layout this size is refused
    with pytest.raises(RenderSizeError, match="without positions"):
        animate(big, [Panel("naive", timeline(big, solve(big, "naive").plan))], tmp_path / "x.svg")
    assert not list(tmp_path.iterdir())


def test_a_failed_write_leaves_nothing(tmp_path, placed, monkeypatch):
    inst, naive, _ = placed
    calls = []

    def broken(self, frame):
        calls.append(frame)
        if frame == 3:
            raise KeyboardInterrupt
        return original(self, frame)

    original = animate_module.RasterScene.frame
    monkeypatch.setattr(animate_module.RasterScene, "frame", broken)
    with pytest.raises(KeyboardInterrupt):
        animate(inst, [Panel("naive", timeline(inst, naive))], tmp_path / "x.gif")
    assert calls[-1] == 3 and not list(tmp_path.iterdir()), "no output and no temporary file left"


# ---------------------------------------------------------------------- the command
def test_render_animates_a_500_node_64_agent_instance(tmp_path, capsys):
    plan = tmp_path / "best.json"
    plan.write_text(json.dumps(load_instances(HARD_500)[0].meta["best_plan"][:60]))
    out = tmp_path / "h.gif"
    code, stdout, err = call(capsys, "render", HARD_500, "--index", 0, "--solve", "naive", "--plan", plan, "--partial",
                             "--animate", "--fps", 4, "--out", out)
    assert code == 0, err
    naive_steps = len(solve(load_instances(HARD_500)[0], "naive").plan)
    assert gif_frames(out) == max(naive_steps, 60) + 1 and f"({max(naive_steps, 60) + 1} frames)" in stdout


def test_render_bad_input_exits_2_with_one_error_line(tmp_path, capsys):
    path = tmp_path / "i.json"
    save_instances(path, [Instance.from_dict(VALID)])
    good = tmp_path / "good.json"
    good.write_text(json.dumps(HAND_PLAN))
    other = tmp_path / "other.json"  # a plan for a 3-agent team
    other.write_text(json.dumps([[1, 1, 1]]))
    elsewhere = tmp_path / "elsewhere.json"  # valid here, but for another instance: it ends off the goals
    elsewhere.write_text(json.dumps([[1, 1]]))
    cases = [
        (["--animate", "--out", tmp_path / "x.gif"], ["--animate needs a plan"]),
        (["--plan", other, "--animate", "--out", tmp_path / "x.gif"], ["--plan", "2 entries"]),
        (["--plan", elsewhere, "--animate", "--out", tmp_path / "x.gif"], ["off its goal", "--partial"]),
        (["--plan", good, "--animate", "--out", tmp_path / "x.avi"], ["--out", "unknown animation format", ".gif"]),
        (["--plan", good, "--plan", good, "--out", tmp_path / "x.png"], ["--animate"]),
        (["--plan", good, "--out", tmp_path / "x.gif"], [".png"]),
        (["--plan", good, "--fps", 3, "--out", tmp_path / "x.png"], ["--fps"]),
        (["--plan", good, "--plan", good, "--labels", "one", "--animate", "--out", tmp_path / "x.gif"],
         ["--labels", "1 labels for 2 plans"]),
        (["--plan", good, "--animate", "--fps", 0, "--out", tmp_path / "x.gif"], ["--fps"]),
        (["--plan", good, "--index", 1, "--animate", "--out", tmp_path / "x.gif"], ["--index 1", "holds 1"]),
    ]
    for args, words in cases:
        code, _, err = call(capsys, "render", path, *args)
        assert_one_error_line(code, err, 2, *words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["elsewhere.json", "good.json", "i.json", "other.json"]
    code, _, err = call(capsys, "render", path, "--plan", elsewhere, "--partial", "--animate", "--out",
                        tmp_path / "p.svg")
    assert code == 0, err


def test_render_refuses_unreadable_animations_before_solving(tmp_path, capsys, monkeypatch):
    path = tmp_path / "i.json"
    save_instances(path, [Instance.from_dict(VALID)])
    five = [a for _ in range(5) for a in ("--solve", "naive")]
    code, _, err = call(capsys, "render", path, *five, "--animate", "--out", tmp_path / "x.gif")
    assert_one_error_line(code, err, 2, "5 plans side by side", "at most 4")
    monkeypatch.setattr(animate_module, "MAX_ANIMATION_AGENTS", 1)
    code, _, err = call(capsys, "render", path, "--solve", "naive", "--animate", "--out", tmp_path / "x.gif")
    assert_one_error_line(code, err, 2, str(path), "cannot animate 2 agents", "told apart")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["i.json"]


def test_render_animation_labels_and_svg(tmp_path, capsys):
    path = tmp_path / "i.json"
    save_instances(path, [Instance.from_dict(VALID)])
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"plan": HAND_PLAN}))  # a solve --json output shape
    out = tmp_path / "x.svg"
    code, _, err = call(capsys, "render", path, "--plan", good, "--solve", "astar", "--labels", "by hand,optimal",
                        "--animate", "--out", out)
    assert code == 0, err
    svg = out.read_text()
    optimal = solve(Instance.from_dict(VALID), "astar").plan
    assert "by hand" in svg and "optimal" in svg
    assert svg_frames(svg) == (max(len(HAND_PLAN), len(optimal)) + 1, 2 * (max(len(HAND_PLAN), len(optimal)) + 1))
