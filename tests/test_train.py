"""train.py end to end: the smoke preset's events, checkpoints and args.json; --resume; bad checkpoints."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from gnncoord.policy.checkpoint import CheckpointError, load_checkpoint

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


def train(*args):
    return subprocess.run([sys.executable, str(REPO / "train.py"), *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, env={"GNNCOORD_NO_PROGRESS": "1", "PATH": "/usr/bin:/bin"})


def tags(run_dir: Path) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    found = set()
    for events in run_dir.glob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        found |= set(acc.Tags()["scalars"])
    return found


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("smoke") / "run"
    result = train("--preset", "smoke", "--run-dir", run_dir, "--total-timesteps", 1024)
    assert result.returncode == 0, result.stderr
    return run_dir


def test_smoke_writes_the_three_tag_groups_checkpoints_and_args(smoke_run):
    found = tags(smoke_run)
    for group in ("charts/", "losses/", "eval/"):
        assert any(t.startswith(group) for t in found), (group, found)
    assert {"charts/SPS", "losses/approx_kl", "losses/explained_variance", "eval/optimality/mean"} <= found
    assert (smoke_run / "last.pt").exists() and (smoke_run / "best.pt").exists()
    saved = json.loads((smoke_run / "args.json").read_text())
    assert saved["exp_name"] == "smoke" and saved["policy_config"]["hidden"] == 32
    policy, data = load_checkpoint(smoke_run / "last.pt")
    assert data["global_step"] == 1024 and data["iteration"] == 4  # 16 envs x 16 steps per iteration


def test_resume_continues_from_the_saved_step(smoke_run):
    result = train("--resume", "--run-dir", smoke_run, "--total-timesteps", 2048)
    assert result.returncode == 0, result.stderr
    _, data = load_checkpoint(smoke_run / "last.pt")
    assert data["iteration"] == 8 and data["global_step"] == 2048
    assert data["imitation_done"]  # the warm start was not repeated


def test_resume_and_preset_errors(tmp_path):
    bad_set = tmp_path / "bad.jsonl"
    bad_set.write_text('{"num_nodes": 3}\n')
    for args, words in [(["--resume", "--run-dir", tmp_path / "none"], "no checkpoint"),
                        (["--preset", "smoke", "--eval-sets", bad_set], "bad.jsonl line 1"),
                        (["--preset", "smoke", "--max-nodes", 10**9], "max_nodes"),
                        (["--preset", "nope"], "no preset"),
                        (["--preset", "smoke", "--conv", "mlp"], "--conv"),
                        (["--preset", "smoke", "--eval-sets", tmp_path / "x.jsonl"], "no such file")]:
        result = train(*args)
        assert result.returncode == 2
        assert result.stderr.startswith("error: ") and words in result.stderr and "Traceback" not in result.stderr


def test_checkpoint_of_another_architecture_fails_clearly(smoke_run, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    (other / "last.pt").write_bytes((smoke_run / "last.pt").read_bytes())
    saved = json.loads((smoke_run / "args.json").read_text())
    saved["policy_config"]["hidden"] = 48
    (other / "args.json").write_text(json.dumps(saved))
    with pytest.raises(CheckpointError, match="do not fit the architecture"):
        load_checkpoint(other / "last.pt")
    (other / "args.json").write_text("{")
    with pytest.raises(CheckpointError, match="args.json"):
        load_checkpoint(other / "last.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"format": "something/else"}, tmp_path / "alien.pt")
    with pytest.raises(CheckpointError, match="not a gnncoord GNN checkpoint"):
        load_checkpoint(tmp_path / "alien.pt")


@pytest.mark.parametrize("preset", sorted(p.stem for p in (REPO / "configs").glob("*.json")))
def test_every_preset_resolves_to_valid_options(preset, tmp_path):
    from gnncoord.train_cli import build_parser, resolve_args

    args = resolve_args(build_parser().parse_args(["--preset", preset, "--run-dir", str(tmp_path / "run")]))
    preset_values = json.loads((REPO / "configs" / f"{preset}.json").read_text())
    assert all(getattr(args, key) == value for key, value in preset_values.items())


def test_init_from_starts_a_run_from_another_runs_weights(smoke_run, tmp_path):
    run_dir = tmp_path / "continued"
    result = train("--preset", "smoke", "--run-dir", run_dir, "--init-from", smoke_run / "last.pt", "--hidden", 8,
                   "--total-timesteps", 256, "--imitation-steps", 0, "--learning-rate", 0.0)
    assert result.returncode == 0, result.stderr
    source, _ = load_checkpoint(smoke_run / "last.pt")
    continued, data = load_checkpoint(run_dir / "last.pt")
    assert data["args"]["hidden"] == source.config.hidden  # the source's architecture, not --hidden 8
    for (name, a), (_, b) in zip(source.state_dict().items(), continued.state_dict().items()):
        assert torch.equal(a, b), name  # learning rate 0: the weights are the source's
    missing = train("--preset", "smoke", "--run-dir", tmp_path / "x", "--init-from", tmp_path / "nope.pt")
    assert missing.returncode == 2
    assert missing.stderr.strip() == f"error: --init-from: no such checkpoint {tmp_path / 'nope.pt'}"
