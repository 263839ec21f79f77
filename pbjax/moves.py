"""The movement model (DESIGN.md §3) and a plain reference path checker.

:class:`MovementModel` is the one value that says how an agent may move on a grid:

- 2D: 8-connected (default) or 4-connected; 3D: 26-connected (default), 18- or 6-connected.
- Step cost = Euclidean length of the move (1, sqrt 2, sqrt 3), or 1 per move with
  ``unit_cost``.
- No corner cutting by default: a move is legal only if every cell of its sub-box (the
  axis-aligned box spanned by the two cells) is free. This is the MovingAI rule, so the
  scenario files are an exact oracle. ``corner_cutting=True`` only requires the target cell.

Everything here is plain numpy and written to be obviously right: it is the reference the
tests hold the JAX kernels to, and what ``pbjax.eval`` mirrors in JAX.
"""

from __future__ import annotations

import dataclasses
import itertools
from functools import lru_cache
from typing import Any, Mapping

import numpy as np

__all__ = [
    "MovementModel",
    "MOVINGAI",
    "as_movement",
    "DEFAULT_CONNECTIVITY",
    "check_connectivity",
    "moves",
    "move_costs",
    "sweep_offsets",
    "step_is_legal",
    "path_is_legal",
    "path_cost",
    "segment_cells",
    "continuous_path_is_legal",
]

DEFAULT_CONNECTIVITY = {2: 8, 3: 26}
_VALID = {2: (4, 8), 3: (6, 18, 26)}


@dataclasses.dataclass(frozen=True)
class MovementModel:
    """How an agent moves on a grid: a frozen, hashable value (usable as a static jit argument).

    Attributes:
      connectivity: 4 or 8 in 2D, 6, 18 or 26 in 3D; None (default) = the dimension's full
        neighbourhood (8 / 26), so one value serves 2D and 3D maps.
      corner_cutting: a diagonal move needs only its target free (PathBench, the GPPN paper);
        False (default, MovingAI) needs every cell of the move's sub-box free.
      unit_cost: every move costs 1 (the number of moves; the GPPN paper's model) instead of
        its Euclidean length.

    ``MovementModel()`` is the MovingAI model, under which the ``.scen`` optimal lengths are
    exact. Bad values raise ``ValueError``/``TypeError`` naming the field (``corner_cutting="no"``
    is refused, not taken as true).
    """

    connectivity: int | None = None
    corner_cutting: bool = False
    unit_cost: bool = False

    def __post_init__(self):
        c = self.connectivity
        if c is not None:
            if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or int(c) not in (4, 8, 6, 18, 26):
                raise ValueError(f"connectivity: must be 4 or 8 (2D), 6, 18 or 26 (3D) or None, got {c!r}")
            object.__setattr__(self, "connectivity", int(c))
        for f in ("corner_cutting", "unit_cost"):
            v = getattr(self, f)
            if not isinstance(v, (bool, np.bool_)):
                raise TypeError(f"{f}: must be True or False, got {v!r}")
            object.__setattr__(self, f, bool(v))

    def connectivity_for(self, nd: int) -> int:
        """The concrete connectivity on ``nd``-dimensional maps (error if it does not fit)."""
        return check_connectivity(nd, self.connectivity)

    def resolve(self, nd: int) -> "MovementModel":
        """This model with ``connectivity`` made concrete for ``nd`` dimensions."""
        return dataclasses.replace(self, connectivity=self.connectivity_for(nd))

    def moves(self, nd: int) -> np.ndarray:
        """``int32[K, nd]`` move offsets (see :func:`moves`)."""
        return moves(nd, self.connectivity)

    def costs(self, nd: int) -> np.ndarray:
        """``float64[K]`` cost of each move: 1 with ``unit_cost``, else its Euclidean length."""
        c = move_costs(nd, self.connectivity)
        return np.ones_like(c) if self.unit_cost else c

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, *, where: str = "movement") -> "MovementModel":
        """Parses :meth:`to_dict`'s output; an unknown key is an error naming ``where``."""
        if d is None:
            return cls()
        if not isinstance(d, Mapping):
            raise TypeError(f"{where}: expected a mapping with keys connectivity, corner_cutting, unit_cost, got {d!r}")
        known = {f.name for f in dataclasses.fields(cls)}
        extra = sorted(set(d) - known)
        if extra:
            raise ValueError(f"{where}: unknown key(s) {extra}; expected some of {sorted(known)}")
        return cls(**dict(d))

    def describe(self) -> str:
        """Short human-readable form, e.g. ``"8/26-connected, no corner cutting, Euclidean"``."""
        conn = "8/26" if self.connectivity is None else str(self.connectivity)
        cut = "corner cutting" if self.corner_cutting else "no corner cutting"
        cost = "unit cost" if self.unit_cost else "Euclidean"
        return f"{conn}-connected, {cut}, {cost}"

    def __str__(self) -> str:
        return self.describe()


MOVINGAI = MovementModel()
"""The default movement model (MovingAI: full neighbourhood, no corner cutting, Euclidean costs)."""


def as_movement(movement: "MovementModel | Mapping | None" = None, *, where: str = "movement", **loose) -> MovementModel:
    """A :class:`MovementModel` from a model, a dict of its fields, or None (MovingAI).

    ``loose`` takes the fields as keywords (``connectivity=4``), for command lines and
    ``planners.make``; giving both a model and a loose field is an error naming ``where``.
    """
    loose = {k: v for k, v in loose.items() if v is not None}
    if movement is None:
        return MovementModel.from_dict(loose, where=where) if loose else MOVINGAI
    if loose:
        raise TypeError(f"{where}: give either a MovementModel or its fields {sorted(loose)}, not both")
    if isinstance(movement, MovementModel):
        return movement
    return MovementModel.from_dict(movement, where=where)


def check_connectivity(nd: int, connectivity: int | None) -> int:
    """Returns the connectivity to use for ``nd`` dimensions, raising a clear error if invalid."""
    if nd not in _VALID:
        raise ValueError(f"ndim: only 2D and 3D maps are supported, got {nd} dimensions")
    if connectivity is None:
        return DEFAULT_CONNECTIVITY[nd]
    if connectivity not in _VALID[nd]:
        raise ValueError(f"connectivity: must be one of {_VALID[nd]} in {nd}D, got {connectivity!r}")
    return int(connectivity)


@lru_cache(maxsize=None)
def _moves(nd: int, connectivity: int) -> np.ndarray:
    max_nonzero = {4: 1, 8: 2, 6: 1, 18: 2, 26: 3}[connectivity]
    out = [d for d in itertools.product((-1, 0, 1), repeat=nd) if 0 < sum(map(abs, d)) <= max_nonzero]
    arr = np.asarray(out, dtype=np.int32)
    arr.setflags(write=False)
    return arr


def moves(nd: int, connectivity: int | None = None) -> np.ndarray:
    """The move offsets, ``int32[K, nd]``, in a fixed lexicographic order (used for tie-breaks)."""
    return _moves(nd, check_connectivity(nd, connectivity))


def move_costs(nd: int, connectivity: int | None = None) -> np.ndarray:
    """``float64[K]`` Euclidean length of each move of :func:`moves`."""
    return np.sqrt(np.sum(moves(nd, connectivity).astype(np.float64) ** 2, axis=1))


def sweep_offsets(offset) -> np.ndarray:
    """Offsets of every cell of a move's sub-box except the origin, ``int32[M, nd]``.

    For a 2D diagonal (1, 1): (0, 1), (1, 0), (1, 1). For a straight move: just the target.
    """
    offset = np.asarray(offset, dtype=np.int32)
    ranges = [(0, int(o)) if o != 0 else (0,) for o in offset]
    cells = [c for c in itertools.product(*ranges) if any(c)]
    return np.asarray(cells, dtype=np.int32).reshape(-1, offset.size)


def _blocked(occ: np.ndarray, cell) -> bool:
    cell = tuple(int(c) for c in cell)
    if any(c < 0 or c >= n for c, n in zip(cell, occ.shape)):
        return True  # outside the array counts as blocked
    return bool(occ[cell])


def step_is_legal(occ: np.ndarray, a, b, *, movement: MovementModel = MOVINGAI) -> bool:
    """Whether the single move from cell ``a`` to cell ``b`` is legal on ``occ`` (``bool[*S]``)."""
    occ = np.asarray(occ)
    nd = occ.ndim
    conn = movement.connectivity_for(nd)
    a = np.asarray(a, dtype=np.int64)
    d = np.asarray(b, dtype=np.int64) - a
    if np.any(np.abs(d) > 1) or not np.any(d):
        return False
    if int(np.abs(d).sum()) > {4: 1, 8: 2, 6: 1, 18: 2, 26: 3}[conn]:
        return False
    if _blocked(occ, a) or _blocked(occ, a + d):
        return False
    if movement.corner_cutting:
        return True
    return all(not _blocked(occ, a + s) for s in sweep_offsets(d))


def path_is_legal(
    occ,
    path,
    path_len: int | None = None,
    *,
    start=None,
    goal=None,
    movement: MovementModel = MOVINGAI,
) -> bool:
    """Reference check of a grid path: integer cells, every step a legal move.

    Args:
      occ: ``bool[*S]`` occupancy of one map (True = blocked).
      path: ``[L, nd]`` waypoints; only the first ``path_len`` are used (default all).
      start, goal: when given, the path must begin at ``start`` and end at ``goal``.
      movement: the movement model (DESIGN.md §3).

    Returns:
      True when the path is non-empty, made of integer cells, starts on a free cell and every
      step is legal (and it starts/ends at ``start``/``goal`` when given).
    """
    occ = np.asarray(occ, dtype=bool)
    p = np.asarray(path, dtype=np.float64)
    if path_len is not None:
        p = p[: int(path_len)]
    if p.shape[0] == 0:
        return False
    if not np.all(p == np.round(p)):
        return False
    p = p.astype(np.int64)
    if start is not None and not np.array_equal(p[0], np.asarray(start)):
        return False
    if goal is not None and not np.array_equal(p[-1], np.asarray(goal)):
        return False
    if _blocked(occ, p[0]):
        return False
    for a, b in zip(p[:-1], p[1:]):
        if np.array_equal(a, b):
            continue  # a repeated waypoint is a zero-length no-op
        if not step_is_legal(occ, a, b, movement=movement):
            return False
    return True


def path_cost(path, path_len: int | None = None) -> float:
    """Euclidean length of a path's first ``path_len`` waypoints, summed in float64."""
    p = np.asarray(path, dtype=np.float64)
    if path_len is not None:
        p = p[: int(path_len)]
    if p.shape[0] < 2:
        return 0.0
    return float(np.sqrt(np.sum(np.diff(p, axis=0) ** 2, axis=1)).sum())


def segment_cells(a, b, *, eps: float = 1e-9) -> np.ndarray:
    """Supercover of the segment ``a -> b``: every cell whose closed box the segment touches.

    Cell ``i`` covers ``[i - 0.5, i + 0.5]`` on each axis, so a segment through a cell corner
    touches all cells meeting there (a grid diagonal touches both orthogonal neighbours, which
    makes continuous legality agree with the no-corner-cutting rule).

    Args:
      a, b: ``[nd]`` points in cell coordinates.
      eps: tolerance for lying on a cell boundary.

    Returns:
      ``int64[M, nd]`` distinct cells, in order along the segment.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    d = b - a
    ts = [0.0, 1.0]
    for k in range(a.size):
        if abs(d[k]) > 0:
            lo, hi = sorted((a[k], b[k]))
            first = np.ceil(lo - 0.5 - eps) + 0.5
            for x in np.arange(first, hi + eps, 1.0):
                t = (x - a[k]) / d[k]
                if -eps <= t <= 1 + eps:
                    ts.append(float(np.clip(t, 0.0, 1.0)))
    ts = np.unique(np.asarray(ts))
    # sample every breakpoint and the middle of every interval between them
    samples = np.concatenate([ts, (ts[:-1] + ts[1:]) / 2])
    samples.sort()
    cells = []
    seen = set()
    for t in samples:
        p = a + t * d
        axes = []
        for x in p:
            f = np.floor(x + 0.5)
            if abs((x + 0.5) - f) <= eps:  # on the boundary between f - 1 and f
                axes.append((int(f) - 1, int(f)))
            elif abs((x + 0.5) - (f + 1)) <= eps:
                axes.append((int(f), int(f) + 1))
            else:
                axes.append((int(f),))
        for c in itertools.product(*axes):
            if c not in seen:
                seen.add(c)
                cells.append(c)
    return np.asarray(cells, dtype=np.int64).reshape(-1, a.size)


def continuous_path_is_legal(occ, path, path_len: int | None = None, *, start=None, goal=None, goal_tol: float = 0.5) -> bool:
    """Reference check of a continuous path: every segment's supercover touches only free cells.

    Args:
      occ: ``bool[*S]`` occupancy (True = blocked); outside the array is blocked.
      path: ``[L, nd]`` points in cell coordinates; the first ``path_len`` are used.
      start: when given, the first point must equal it (within 1e-6).
      goal: when given, the last point must be within ``goal_tol`` cells of it.
    """
    occ = np.asarray(occ, dtype=bool)
    p = np.asarray(path, dtype=np.float64)
    if path_len is not None:
        p = p[: int(path_len)]
    if p.shape[0] == 0:
        return False
    if start is not None and np.linalg.norm(p[0] - np.asarray(start, np.float64)) > 1e-6:
        return False
    if goal is not None and np.linalg.norm(p[-1] - np.asarray(goal, np.float64)) > goal_tol + 1e-9:
        return False
    segs = [(p[0], p[0])] + list(zip(p[:-1], p[1:]))
    for a, b in segs:
        for c in segment_cells(a, b):
            if _blocked(occ, c):
                return False
    return True
