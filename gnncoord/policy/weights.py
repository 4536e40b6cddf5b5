"""A policy checkpoint's weights as numpy arrays, read without importing torch (plain tensors and containers only)."""

from __future__ import annotations

import collections
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np

from ..instance import decode_json

#: The ``format`` key of every checkpoint this version writes and reads.
CHECKPOINT_FORMAT = "gnncoord-gnn-ppo/2"
#: numpy dtypes of the storages a checkpoint may hold; any other storage (bfloat16, complex, ...) is not read here.
STORAGE_DTYPES = {"FloatStorage": np.float32, "DoubleStorage": np.float64, "HalfStorage": np.float16,
                  "LongStorage": np.int64, "IntStorage": np.int32, "ShortStorage": np.int16,
                  "CharStorage": np.int8, "ByteStorage": np.uint8, "BoolStorage": np.bool_}


class WeightsUnreadable(ValueError):
    """The file is not a checkpoint this reader can take; :func:`~.checkpoint.load_checkpoint` says why exactly."""


class _Storage:
    def __init__(self, dtype, key: str):
        self.dtype, self.key = dtype, key


def _rebuild_tensor(storage, offset, size, stride, requires_grad=False, hooks=None, metadata=None):
    flat = storage
    if not size:
        return flat[offset:offset + 1].reshape(()).copy()
    item = flat.itemsize
    view = np.lib.stride_tricks.as_strided(flat[offset:], shape=tuple(size), strides=tuple(s * item for s in stride))
    return np.ascontiguousarray(view)


class _Reader(pickle.Unpickler):
    """The unpickler of ``torch.load(weights_only=True)`` in miniature: tensors rebuilt as arrays, nothing else named."""

    def __init__(self, file, archive: zipfile.ZipFile, prefix: str):
        super().__init__(file)
        self.archive, self.prefix = archive, prefix
        self.loaded: dict[str, np.ndarray] = {}

    def find_class(self, module, name):
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return _rebuild_tensor
        if module == "collections" and name == "OrderedDict":
            return collections.OrderedDict
        if module == "torch" and name in STORAGE_DTYPES:
            return name
        raise WeightsUnreadable(f"the checkpoint names {module}.{name}")

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage" and pid[1] in STORAGE_DTYPES):
            raise WeightsUnreadable(f"unknown storage {pid!r}")
        key = str(pid[2])
        if key not in self.loaded:
            raw = self.archive.read(f"{self.prefix}data/{key}")
            self.loaded[key] = np.frombuffer(raw, dtype=STORAGE_DTYPES[pid[1]])
        return self.loaded[key]


def checkpoint_file(path: str | Path) -> Path:
    """The file a checkpoint path names: itself, or in a run folder its ``best.pt`` (else ``last.pt``)."""
    path = Path(path)
    if path.is_dir():
        return path / "best.pt" if (path / "best.pt").exists() else path / "last.pt"
    return path


def read_checkpoint(path: str | Path) -> dict:
    """The checkpoint dictionary of ``path`` (a file written by :func:`~.checkpoint.save_checkpoint`) with every
    tensor as a numpy array; :class:`WeightsUnreadable` for anything else (a legacy or foreign file, a big-endian
    one, a storage numpy lacks), in which case the torch loader is the one to ask."""
    try:
        archive = zipfile.ZipFile(path)
        names = archive.namelist()
        pickled = [n for n in names if n.endswith("/data.pkl")]
        if len(pickled) != 1:
            raise WeightsUnreadable("no single data.pkl")
        prefix = pickled[0][: -len("data.pkl")]
        if f"{prefix}byteorder" in names and archive.read(f"{prefix}byteorder").strip() != b"little":
            raise WeightsUnreadable("not little-endian")
        with archive.open(pickled[0]) as file:
            data = _Reader(file, archive, prefix).load()
    except WeightsUnreadable:
        raise
    except (OSError, zipfile.BadZipFile, pickle.UnpicklingError, EOFError, KeyError, ValueError, TypeError,
            AttributeError, IndexError) as exc:
        raise WeightsUnreadable(f"{type(exc).__name__}: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT or not isinstance(data.get("model"), dict):
        raise WeightsUnreadable("not a gnncoord GNN checkpoint of this format")
    return data


def policy_config_of(path: Path, data: dict):
    """The architecture of checkpoint file ``path`` whose contents are ``data``: the ``policy_config`` of
    ``args.json`` beside it, else the checkpoint's own copy; ValueError naming ``args.json`` when that file is
    unreadable or its ``policy_config`` is not an object."""
    config = data.get("policy_config")
    side = path.parent / "args.json"
    if side.exists():
        try:
            config = decode_json(side.read_text(encoding="utf-8"), str(side))["policy_config"]
        except (ValueError, KeyError, TypeError, OSError) as exc:
            raise ValueError(f"{side}: unreadable args.json ({type(exc).__name__}: {exc})") from None
        if not isinstance(config, dict):
            raise ValueError(f"{side}: policy_config must be a JSON object, got {type(config).__name__}")
    return config


def training_objective(path: Path, data: dict) -> str:
    """The training signal of a checkpoint (``cost`` or ``spec``), from ``args.json`` beside it or its own args.

    Checkpoints from before the ``objective`` option were trained on SPEC's reward: ``spec``.
    """
    side = path.parent / "args.json"
    args = data.get("args") if isinstance(data.get("args"), dict) else {}
    if side.exists():
        try:
            args = json.loads(side.read_text())
        except json.JSONDecodeError:
            pass
    return str(args.get("objective", "spec"))
