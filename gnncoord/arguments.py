"""The argument layer every command shares: one-line parser errors, number types, JSON files, engine flags.

Bad input leaves a command through :class:`UsageError` (``error: ...``, exit 2); a solver out of
budget through :class:`BudgetError` (exit 3); Ctrl-C, and SIGTERM inside :func:`terminate_as_interrupt`,
through :func:`interrupted` (exit 130).
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import dataclasses
import functools
import inspect
import json
import signal
import sys
import threading
import types
import typing
from pathlib import Path

from .executor import ExecutorError, open_executor
from .files import unwritable_reason
from .instance import InstanceError, decode_json

EXIT_USAGE = 2
EXIT_BUDGET = 3


class UsageError(Exception):
    """Bad input of any kind: printed as ``error: <message>``, exit status 2."""


class BudgetError(Exception):
    """A solver ran out of budget: ``error: ... budget ...``, exit status 3."""


class Parser(argparse.ArgumentParser):
    """argparse that reports problems as a single ``error:`` line (no usage dump)."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message}")


def float_from(lowest: float, strict: bool):
    """An argparse type: a finite float above ``lowest`` (``strict``) or at least ``lowest``."""
    sign = ">" if strict else ">="

    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (x > lowest if strict else x >= lowest) or x == float("inf"):
            raise argparse.ArgumentTypeError(f"expected a finite number {sign} {lowest:g}, got {text!r}")
        return x
    return parse


positive_float = float_from(0.0, strict=True)
nonneg_float = float_from(0.0, strict=False)
at_least_one = float_from(1.0, strict=False)


def int_at_least(lowest: int, highest: int | None = None, why: str = ""):
    """An argparse type: an integer >= ``lowest`` (and <= ``highest``, the limit ``why`` names)."""
    def parse(text: str) -> int:
        try:
            x = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text[:40]!r}") from None
        if x < lowest:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lowest}, got {x}")
        if highest is not None and x > highest:
            raise argparse.ArgumentTypeError(f"{x} is above the limit of {highest:,} ({why}, docs/sizes.md)")
        return x
    return parse


def printable(text: str) -> str:
    """``text`` for one line of terminal output: control characters (newlines included) escaped, so an
    instance name cannot break or forge a line."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)


def interrupted(what: str = "") -> int:
    """Ctrl-C: one ``error:`` line and exit 130. Later interrupts are ignored from here on, so one that
    lands while the interpreter joins the process pool's threads at exit prints no second traceback."""

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    print(f"error: interrupted{f' ({what})' if what else ''}", file=sys.stderr)
    return 130


@contextlib.contextmanager
def terminate_as_interrupt():
    """SIGTERM handled as Ctrl-C while the block runs: a batch system's stop or ``kill PID`` then takes the
    command's Ctrl-C path (workers stopped, finished work kept, one ``error: interrupted`` line) instead
    of killing the process with no clean-up. Signal handlers belong to the main thread; elsewhere the
    block runs unchanged."""

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _raise_keyboard_interrupt(signum, frame):
    raise KeyboardInterrupt


def stops_on_interrupt(what: str = ""):
    """Decorator for a long command's ``main``: Ctrl-C or SIGTERM ends it through :func:`interrupted` (one
    ``error: interrupted (what)`` line, exit 130), ``what`` saying what was kept and how to go on."""

    def decorate(main):
        @functools.wraps(main)
        def stoppable(*args, **kwargs):
            try:
                with terminate_as_interrupt():
                    return main(*args, **kwargs)
            except KeyboardInterrupt:
                return interrupted(what)
        return stoppable
    return decorate


def require_writable(path, flag: str, folder: bool) -> None:
    """A usage error unless ``path`` can be written (see :func:`gnncoord.files.unwritable_reason`)."""

    reason = unwritable_reason(path, folder)
    if reason:
        raise UsageError(f"{flag} {path}: {reason}")


def open_engine(args):
    """The executor that ``--workers`` / ``--ray`` name (:mod:`gnncoord.executor`); bad ones are usage errors."""

    try:
        return executor_from_args(args)
    except ExecutorError as exc:
        raise UsageError(str(exc)) from None


def add_engine_arguments(parser, default_workers: int = 2, what: str = "tasks") -> None:
    """``--workers`` and ``--ray`` on an argparse parser (read back with :func:`executor_from_args`)."""
    parser.add_argument("--workers", type=int_at_least(1), default=None,
                        help=f"local processes for the {what} (default {default_workers}; 1 = in this process); "
                             "with --ray local, the local Ray instance's CPUs")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run the tasks on Ray: HOST:PORT (or auto) of a running cluster, or local to start one "
                             "here (docs/scale_out.md)")
    parser.set_defaults(_default_workers=default_workers)


def executor_from_args(args):
    """The engine of parsed :func:`add_engine_arguments` flags; :class:`ExecutorError` on bad ones."""

    return open_executor(args.workers, args.ray, getattr(args, "_default_workers", 2))


# ---------------------------------------------------------------------- dataclass options as flags
def field_docs(cls) -> dict[str, str]:
    """The docstring under each dataclass field (what tyro shows as help), read from the source."""

    docs = {}
    for klass in reversed([k for k in cls.__mro__ if dataclasses.is_dataclass(k)]):
        body = ast.parse(inspect.getsource(klass)).body[0].body
        for stmt, following in zip(body, body[1:]):
            if (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
                    and isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)):
                docs[stmt.target.id] = " ".join(str(following.value.value).split())
    return docs


def read_json_file(path, label: str, what: str = ""):
    """The JSON value in file ``path`` (duplicate keys refused); a missing, unreadable or invalid file is one
    :class:`UsageError` starting with ``label`` (e.g. ``--plan x.json``) and naming ``what`` it should hold."""
    what = f" {what}" if what else ""
    try:
        return decode_json(Path(path).read_text(encoding="utf-8"), label)
    except FileNotFoundError:
        raise UsageError(f"{label}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{label}: cannot read{what} ({getattr(exc, 'strerror', None) or exc})") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"{label}: invalid JSON ({exc.msg} at line {exc.lineno})") from None
    except InstanceError as exc:
        raise UsageError(str(exc)) from None


def json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r} ({exc.msg})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def boolean(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _flag_type(hint):
    """``(argparse type, nargs)`` of one field's type hint: lists take several values, ``X | None`` is X."""
    origin = typing.get_origin(hint)
    if origin is list:
        inner, nargs = typing.get_args(hint)[0], "+"
    elif origin is typing.Union or origin is types.UnionType:
        inner, nargs = [a for a in typing.get_args(hint) if a is not type(None)][0], None
    else:
        inner, nargs = hint, None
    inner = typing.get_origin(inner) or inner  # list[dict] -> dict
    return {bool: boolean, dict: json_object}.get(inner, inner), nargs


def add_dataclass_flags(parser, cls, defaults: bool = True) -> None:
    """One ``--field-name`` flag per field of dataclass ``cls``, typed from its hints, with the field's
    docstring as help. ``defaults=False`` leaves every default None, so a caller can tell which flags
    were given (``train.py`` lays them over a preset)."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    for field in dataclasses.fields(cls):
        kind, nargs = _flag_type(hints[field.name])
        default = None
        if defaults:
            default = field.default if field.default is not dataclasses.MISSING else field.default_factory()
        parser.add_argument(f"--{field.name.replace('_', '-')}", dest=field.name, nargs=nargs, type=kind,
                            default=default, help=docs.get(field.name))
