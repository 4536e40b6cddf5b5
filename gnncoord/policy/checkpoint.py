"""Checkpoints of the GNN policy: the file format, saving (atomic) and loading (data only, never code)."""

from __future__ import annotations

import io
import json
import os
import pickle
import re
from dataclasses import asdict, is_dataclass
from pathlib import Path

import torch

from ..files import atomic_write_bytes, atomic_write_text
from .network import GNNPolicy, PolicyConfig
from .weights import CHECKPOINT_FORMAT, checkpoint_file, policy_config_of, training_objective

#: Checkpoints of the per-agent-copy architecture (before the shared encoding), which cannot be loaded.
OLD_FORMATS = ("gnncoord-gnn-ppo/1",)


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, corrupt, or of another architecture."""


def save_checkpoint(path: Path, policy: GNNPolicy, optimizer, args, state: dict) -> None:
    """Write ``path`` and ``args.json`` beside it, both atomically; ``args`` is the run's options (a dataclass
    such as :class:`gnncoord.training.ppo.Args`, or a dict)."""
    args = asdict(args) if is_dataclass(args) else dict(args)
    buf = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "model": policy.state_dict(),
                "optimizer": optimizer.state_dict() if optimizer is not None else None,
                "policy_config": policy.config_dict(), "args": args, **state}, buf)
    atomic_write_bytes(path, buf.getvalue())
    atomic_write_text(path.parent / "args.json",
                      json.dumps({**args, "policy_config": policy.config_dict()}, indent=2) + "\n")


def load_checkpoint(path: str | os.PathLike, device: str = "cpu") -> tuple[GNNPolicy, dict]:
    """Rebuild the policy from ``args.json`` beside ``path`` (or the checkpoint's own copy) and load it;
    ``policy.objective`` is the signal it was trained on (:func:`training_objective`).

    The file is read with ``torch.load(weights_only=True)``: tensors and plain containers only, so a
    shared checkpoint cannot run code when opened (a pickle that names any other callable is refused
    before anything in it is built)."""
    path = checkpoint_file(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        data = torch.load(path, map_location=device, weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(exc))
        if found:
            raise CheckpointError(f"{path}: refused: the file names {found.group(1)}, not only tensors and plain "
                                  "data, and loading it could run code") from None
        first = str(exc).strip().splitlines()
        raise CheckpointError(f"{path}: not a readable checkpoint ({first[-1].strip() if first else 'corrupt'})") from None
    except Exception as exc:  # torch raises many types for a corrupt file
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    found = data.get("format") if isinstance(data, dict) else None
    if found in OLD_FORMATS:
        raise CheckpointError(f"{path}: a checkpoint of the old per-agent-copy GNN ({found}); this version's "
                              f"policy encodes the graph once per state: retrain it with train.py")
    if found != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a gnncoord GNN checkpoint (format {found!r}, expected {CHECKPOINT_FORMAT!r})")
    for key, kind in (("model", dict), ("policy_config", dict)):
        if not isinstance(data.get(key), kind):
            raise CheckpointError(f"{path}: the checkpoint has no {key!r} {'weights' if key == 'model' else 'object'} "
                                  f"(found {type(data.get(key)).__name__})")
    try:
        config = policy_config_of(path, data)
    except ValueError as exc:
        raise CheckpointError(str(exc)) from None
    side = path.parent / "args.json"
    try:
        policy = GNNPolicy(PolicyConfig(**config))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{side if side.exists() else path}: bad policy_config ({exc})") from None
    try:
        policy.load_state_dict(data["model"])
    except (RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines() or [type(exc).__name__]
        raise CheckpointError(f"{path}: weights do not fit the architecture in its args.json "
                              f"({first[1].strip() if len(first) > 1 else first[0]})") from None
    policy.objective = training_objective(path, data)
    return policy.to(device), data
