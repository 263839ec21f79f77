"""Argument types and option groups shared by the ``pbjax`` subcommands (imports no command)."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

__all__ = [
    "UsageError",
    "parse_shape",
    "parse_option",
    "parse_value",
    "planner_options",
    "check_int",
    "check_number",
    "check_out_dir",
    "png_path",
    "add_movement_args",
    "movement_from_args",
]


class UsageError(SystemExit):
    """A bad command-line argument: exit status 2 (as argparse's), the message naming the argument.

    ``str(error)`` is the message; :func:`pbjax.cli.main` prints it to stderr before exiting.
    """

    def __init__(self, message: str):
        super().__init__(message)
        self.code = 2
        self.message = message

    def __str__(self) -> str:
        return self.message


def check_int(value, name: str, *, lo: int) -> int:
    """``value`` as an int that is at least ``lo``, else a :class:`UsageError` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise UsageError(f"{name}: must be an integer >= {lo}, got {value!r}")
    return value


def check_number(value, name: str, *, lo: float = 0.0) -> float:
    """``value`` as a finite number that is at least ``lo``, else a :class:`UsageError`."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= lo):
        raise UsageError(f"{name}: must be a finite number >= {lo}, got {value!r}")
    return float(value)


def check_out_dir(path, name: str = "--out") -> Path:
    """Checks that folder ``path`` exists or can be created and written, before any work.

    Raises:
      UsageError naming ``name``: ``path`` is a file, lies under a file, or under a folder that
      cannot be written.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{name}: {str(p)!r} is a file, not a folder")
    anc = p
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise UsageError(f"{name}: {str(p)!r} lies under {str(anc)!r}, which is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise UsageError(f"{name}: cannot write {str(p)!r}: {str(anc)!r} is not writable")
    return p


def png_path(out, default: Path, name: str = "--out") -> Path:
    """Where a picture goes: ``out`` (``.png`` appended when it has no suffix; inside it, as
    ``<default's name>``, when it is an existing folder), or ``default`` when ``out`` is None.
    The folder it goes into is checked as :func:`check_out_dir` does."""
    if out is None:
        target = Path(default)
    else:
        target = Path(out)
        if target.is_dir():
            target = target / Path(default).name
        elif not target.suffix:
            target = target.with_name(target.name + ".png")
    check_out_dir(target.parent, name)
    if target.is_dir():
        raise UsageError(f"{name}: {str(target)!r} is a folder")
    return target


def parse_value(text: str):
    """An option value from the command line: ``true``/``false`` -> bool, ``none``/``null`` ->
    None, then int, float, a JSON list/object/quoted string, and anything else the string itself."""
    import json

    t = text.strip()
    low = t.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    if t[:1] in ("[", "{", '"'):
        try:
            return json.loads(t)
        except json.JSONDecodeError as e:
            raise argparse.ArgumentTypeError(f"--option: value {t!r} is not valid JSON ({e.msg})") from None
    return text


def parse_option(text: str) -> tuple:
    """``--option`` values: ``PLANNER.KEY=VALUE`` -> ``(planner, key, value)`` (see :func:`parse_value`)."""
    head, eq, value = text.partition("=")
    planner, dot, key = head.strip().partition(".")
    if not eq or not dot or not planner or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"--option: expected PLANNER.KEY=VALUE (e.g. astar.connectivity=4), got {text!r}")
    return planner, key, parse_value(value)


def planner_options(planner_names, options) -> dict:
    """``{planner: {key: value}}`` from parsed ``--option`` values (a later value of a key wins).

    Raises:
      UsageError: an option for a planner that is not among ``planner_names``.
    """
    out = {name: {} for name in planner_names}
    for planner, key, value in options or ():
        if planner not in out:
            raise UsageError(f"--option {planner}.{key}: planner {planner!r} is not in --planners ({','.join(planner_names)})")
        out[planner][key] = value
    return {k: v for k, v in out.items() if v}


def parse_shape(text: str) -> tuple:
    """``--shape`` values: ``64x64``, ``28x28x28`` (or comma-separated)."""
    try:
        dims = tuple(int(x) for x in text.lower().replace(",", "x").split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shape: expected e.g. 64x64 or 28x28x28, got {text!r}") from None
    if len(dims) not in (2, 3) or min(dims) < 2:
        raise argparse.ArgumentTypeError(f"--shape: expected 2 or 3 sizes >= 2, got {text!r}")
    return dims


def add_movement_args(parser: argparse.ArgumentParser, *, what: str) -> None:
    """Adds ``--connectivity``, ``--corner-cutting`` and ``--unit-cost`` (a movement model).

    ``what`` ends each help line, e.g. "(default: each planner's own model)".
    """
    parser.add_argument("--connectivity", type=int, choices=(4, 8, 6, 18, 26), default=None,
                        help=f"4 or 8 in 2D, 6, 18 or 26 in 3D {what}")
    parser.add_argument("--corner-cutting", action="store_true", default=None,
                        help=f"a diagonal move needs only its target cell free {what}")
    parser.add_argument("--unit-cost", action="store_true", default=None,
                        help=f"every move costs 1 instead of its Euclidean length {what}")


def movement_from_args(args):
    """The :class:`pbjax.moves.MovementModel` the options of :func:`add_movement_args` give, or
    None when none of them was given."""
    from pbjax.moves import as_movement

    loose = {k: getattr(args, k, None) for k in ("connectivity", "corner_cutting", "unit_cost")}
    if all(v is None for v in loose.values()):
        return None
    return as_movement(None, where="--connectivity/--corner-cutting/--unit-cost", **loose)
