"""Files written whole or not at all: atomic writes with the umask's mode, and a write check before long work."""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


def _current_umask() -> int:
    """The process umask, read without changing it where Linux shows it (``os.umask`` can only swap it,
    which races with files other threads create meanwhile)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def unwritable_reason(path: str | os.PathLike, folder: bool) -> str | None:
    """Why ``path`` (a folder to fill when ``folder``, else a file) cannot be written, or None: checked
    before a long job starts, so that its end is not lost to a bad output path. Nothing is created:
    the nearest existing ancestor must be a folder that takes a new file (probed, which also catches
    read-only mounts that ``os.access`` misses when running as root)."""
    path = Path(path)
    if path.exists():
        if folder and not path.is_dir():
            return "exists and is not a folder"
        if not folder and path.is_dir():
            return "is a folder"
    target = path if folder and path.is_dir() else path.parent
    ancestor = target
    while not ancestor.exists():
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        return f"{ancestor} is a file, not a folder"
    try:
        with tempfile.TemporaryFile(dir=ancestor):
            pass
    except OSError as exc:
        return f"cannot write in {ancestor} ({exc.strerror or type(exc).__name__})"
    return None


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and rename, so readers never see half a file."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_report(path: str | os.PathLike, text: str, data) -> None:
    """A results table: ``text`` (markdown) at ``path`` and ``data`` as JSON beside it (``.json``), both atomically;
    data that JSON cannot hold raises before either is written."""
    payload = json.dumps(data, indent=2) + "\n"
    atomic_write_text(path, text)
    atomic_write_text(Path(path).with_suffix(".json"), payload)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and an atomic rename."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)


@contextmanager
def atomic_path(path: str | os.PathLike):
    """A temporary path beside ``path`` (same suffix, so writers that read the format from the name
    still can) that replaces ``path`` when the block ends without an error and is removed otherwise:
    for writers that take a file name, not bytes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        yield tmp
        # mkstemp creates the file 0600 and the rename keeps that mode: give it what open() would.
        os.chmod(tmp, 0o666 & ~_current_umask())
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
