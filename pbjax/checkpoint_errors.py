"""Readable errors for orbax checkpoint folders (training checkpoints and saved models).

Orbax reports a damaged checkpoint as library text: a bare ``JSONDecodeError`` that names no
file, a TensorStore status (``OUT_OF_RANGE``, ``DATA_LOSS``, ...) followed by a page of JSON
spec, and "Event loop is closed" tracebacks printed while its aborted reads are collected.
:func:`describe` turns such an exception into one line that names the damaged file inside the
folder, :class:`CheckpointError` carries it with the folder, and :func:`quiet_orbax` keeps the
event-loop noise of a failed read off the console.
"""

from __future__ import annotations

import contextlib
import gc
import json
import re
import sys
from pathlib import Path

__all__ = ["CheckpointError", "describe", "is_mismatch", "quiet_orbax"]

#: JSON files orbax writes into a checkpoint folder (checked by :func:`describe`).
_JSON_NAMES = ("_CHECKPOINT_METADATA", "metadata", "_METADATA", "_sharding", "config.json")
_STATUS = re.compile(r"\b(OUT_OF_RANGE|DATA_LOSS|NOT_FOUND|INVALID_ARGUMENT|FAILED_PRECONDITION|INTERNAL|UNKNOWN)\b")
_LOCAL = re.compile(r'local file "([^"]+)"')


class CheckpointError(ValueError):
    """A checkpoint or saved-model folder that cannot be read.

    Attributes:
      path: the folder (``str``); step: the checkpoint step, or None (a saved model).
      reason: what is wrong, in one line.
    """

    def __init__(self, path, reason: str, step: int | None = None):
        self.path, self.step, self.reason = str(path), step, reason
        where = self.path if step is None else f"{self.path}: checkpoint step {step}"
        super().__init__(f"{where}: {reason}")


def _rel(file, folder: Path) -> str:
    try:
        return str(Path(file).resolve().relative_to(folder.resolve()))
    except ValueError:
        return str(file)


def _bad_json(folder: Path) -> str | None:
    """The first JSON file of ``folder`` (recursively) that does not parse, described."""
    if not folder.is_dir():
        return None
    for f in sorted(folder.rglob("*")):
        if not (f.is_file() and (f.name in _JSON_NAMES or f.parent.name == "array_metadatas")):
            continue
        if f.stat().st_size > 64 << 20:
            continue
        try:
            json.loads(f.read_bytes().decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            detail = f"{e.msg}, line {e.lineno} column {e.colno}" if isinstance(e, json.JSONDecodeError) else str(e)
            return f"{_rel(f, folder)} is not valid JSON ({detail})"
    return None


def describe(exc: BaseException, folder) -> str:
    """One line saying what is wrong with checkpoint ``folder``, given the exception its
    reading raised: the damaged file relative to ``folder`` and the library's own reason,
    without TensorStore's spec dump."""
    folder = Path(folder)
    if isinstance(exc, json.JSONDecodeError):
        return _bad_json(folder) or f"a metadata file is not valid JSON ({exc.msg}, line {exc.lineno} column {exc.colno})"
    if isinstance(exc, FileNotFoundError):
        name = getattr(exc, "filename", None)
        return f"{_rel(name, folder) if name else 'a file'} is missing" + ("" if name else f" ({exc})")
    text = str(exc).split(" [tensorstore_spec", 1)[0].strip()
    status = _STATUS.search(text)
    files = _LOCAL.findall(text)
    if status or files:
        last = text.rsplit(": ", 1)[-1] if ": " in text else text
        inner = [f for f in files if not f.endswith("/")]
        where = _rel(inner[-1], folder) if inner else "an array file"
        code = f" ({status.group(1)})" if status else ""
        return f"{where} is truncated or corrupt: {last[:300]}{code}"
    bad = _bad_json(folder)
    if bad:
        return bad
    first = text.splitlines()[0] if text else ""
    return f"unreadable ({type(exc).__name__}: {first[:300]})"


def is_mismatch(exc: BaseException) -> bool:
    """Whether an orbax restore failed because the requested tree or shapes differ from the
    stored ones (a checkpoint of another model, not a damaged one)."""
    text = str(exc)
    return isinstance(exc, ValueError) and ("tree structures do not match" in text or "not compatible with the stored shape" in text)


def _orbax_noise(u) -> bool:
    exc = u.exc_value
    if isinstance(exc, RuntimeError) and "Event loop is closed" in str(exc):
        return True
    code = getattr(getattr(u, "object", None), "cr_code", None)  # an aborted orbax read coroutine
    return code is not None and "orbax" in str(code.co_filename)


@contextlib.contextmanager
def quiet_orbax():
    """Within the block (and the garbage collection that ends it), the "Event loop is closed"
    and aborted-read reports orbax prints after a failed read are dropped; other unraisable
    exceptions still reach ``sys.unraisablehook`` and ``sys.excepthook``."""
    previous, previous_except = sys.unraisablehook, sys.excepthook

    def hook(u):
        if not _orbax_noise(u):
            previous(u)

    def except_hook(kind, value, tb):  # TensorStore's callbacks report through PyErr_Print
        if not (isinstance(value, RuntimeError) and "Event loop is closed" in str(value)):
            previous_except(kind, value, tb)

    sys.unraisablehook, sys.excepthook = hook, except_hook
    try:
        yield
    finally:
        gc.collect()
        sys.unraisablehook, sys.excepthook = previous, previous_except
