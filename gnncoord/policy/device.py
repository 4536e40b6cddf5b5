"""Which torch device a command runs the policy on: cpu, cuda[:N] or auto, with a clear error when CUDA is missing."""

from __future__ import annotations

import torch


class DeviceError(ValueError):
    """A device name that is malformed or not present on this machine."""


def resolve_device(name: str) -> torch.device:
    """``auto`` -> CUDA when present, else CPU; ``cuda[:N]`` must exist; ``cpu`` always does."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name == "cuda" or (name.startswith("cuda:") and name[5:].isdigit()):
        if not torch.cuda.is_available():
            raise DeviceError(f"--device {name}: CUDA is not available on this machine (torch {torch.__version__}, "
                              f"{'a CPU-only build' if torch.version.cuda is None else 'no visible GPU'}); use cpu")
        index = int(name[5:]) if ":" in name else 0
        if index >= torch.cuda.device_count():
            raise DeviceError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) here")
        return torch.device(name)
    raise DeviceError(f"--device: expected auto, cpu or cuda[:N], got {name!r}")
