"""Argument types and option groups shared by the ``pbjax`` subcommands (imports no command)."""

from __future__ import annotations

import argparse

__all__ = ["parse_shape", "add_movement_args", "movement_from_args"]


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
