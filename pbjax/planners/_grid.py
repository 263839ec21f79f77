"""Exact grid geometry for the sampling planners of the OMPL side path.

A continuous point or segment is valid when every cell it touches is free (DESIGN.md §3:
the supercover of :func:`pbjax.moves.segment_cells`; outside the array counts as blocked).
:class:`ExactGrid` answers both questions without sampling: a point touches at most ``2**nd``
cells (O(1) lookup) and a segment is walked slab by slab, one contiguous run of cells per
slab, so nothing between samples can be missed.

The tests are conservative by ``MARGIN`` cells: a point that comes within ``MARGIN`` of a
blocked cell counts as touching it. Paths leave the planner as ``float32``, whose rounding
(about 4e-6 cells at coordinate 64) must never turn a legal segment into one that grazes a
corner under the reference checker's 1e-9 tolerance; 1e-3 cells covers maps up to ~10^4 cells
a side and costs nothing measurable in path quality.

:class:`ExactGrid` answers through the compiled walk of :mod:`pbjax.planners._segment` where it
was built (the same operations in double precision, so the same answers; ``compiled=False``
keeps the Python walk, which is the reference).

:func:`tree_trace` turns a tree or roadmap into a search trace (:mod:`pbjax.planners.trace`);
it lives here, with no JAX, because the OMPL workers build theirs.
"""

from __future__ import annotations

from functools import partial
from math import ceil, floor

import numpy as np

try:  # the compiled walk (setup.py builds it; optional like the other kernels). Imported by its
    # full name: in a worker, ``from pbjax.planners import _segment`` would run the lazy
    # package's __init__ (and import JAX) before looking for the submodule
    from pbjax.planners._segment import free2 as _free2_c, free3 as _free3_c
except ImportError:  # pragma: no cover - an install without a C compiler
    _free2_c = _free3_c = None

__all__ = ["MARGIN", "ExactGrid", "segment_cells_many", "visited_cells", "tree_trace"]

MARGIN = 1e-3


class ExactGrid:
    """Free/blocked queries on one occupancy grid, in continuous cell coordinates.

    Cell ``i`` covers ``[i - 0.5, i + 0.5]`` on each axis (so cell centres are integers).

    Args:
      occupancy: ``bool[*S]`` with ``S = (H, W)`` or ``(D, H, W)``; True = blocked.
      margin: tolerance in cells (see module docstring).
      compiled: answer segment and point queries with :mod:`pbjax.planners._segment` when it
        is installed (False: the Python walk; both give the same answers).
    """

    def __init__(self, occupancy: np.ndarray, margin: float = MARGIN, *, compiled: bool = True):
        occ = np.ascontiguousarray(np.asarray(occupancy, dtype=bool))
        if occ.ndim not in (2, 3):
            raise ValueError(f"occupancy: expected bool[H, W] or bool[D, H, W], got shape {occ.shape}")
        self.occupancy = occ
        self.shape = tuple(int(s) for s in occ.shape)
        self.ndim = occ.ndim
        self.margin = float(margin)
        # One C-ordered byte copy per choice of "run" axis (the last one): a segment is walked
        # with its longest axis last, so the inner test is a single bytes.find over a run.
        self._views = {}
        for last in range(occ.ndim):
            perm = tuple(k for k in range(occ.ndim) if k != last) + (last,)
            self._views[last] = (perm, tuple(occ.shape[k] for k in perm), np.ascontiguousarray(occ.transpose(perm)).view(np.uint8).tobytes())
        self.compiled = bool(compiled) and _free2_c is not None
        if self.compiled:  # instance attributes in front of the Python methods below
            blks = tuple(self._views[k][2] for k in range(occ.ndim))
            if occ.ndim == 2:
                self.segment_free2 = partial(_free2_c, *blks, *self.shape, self.margin)
            else:
                self.segment_free3 = partial(_free3_c, *blks, *self.shape, self.margin)

    # ------------------------------------------------------------------ points
    def point_free(self, p) -> bool:
        """Whether the point ``p`` (``[nd]``) touches only free cells."""
        return self.segment_free(p, p)

    def state_valid(self, state) -> bool:
        """OMPL state validity callback: the O(1) cell lookup for the point ``state[0..nd-1]``."""
        if self.compiled:
            if self.ndim == 2:
                x0 = state[0]
                x1 = state[1]
                return self.segment_free2(x0, x1, x0, x1)
            x0 = state[0]
            x1 = state[1]
            x2 = state[2]
            return self.segment_free3(x0, x1, x2, x0, x1, x2)
        if self.ndim == 2:
            x0 = state[0]
            x1 = state[1]
            return self._free2(x0, x1, x0, x1, self._views[1])
        x0 = state[0]
        x1 = state[1]
        x2 = state[2]
        return self._free3((x0, x1, x2), (x0, x1, x2), self._views[2])

    # ---------------------------------------------------------------- segments
    def segment_free(self, a, b) -> bool:
        """Whether the closed segment ``a -> b`` (``[nd]`` each) touches only free cells."""
        if self.ndim == 2:
            return self.segment_free2(float(a[0]), float(a[1]), float(b[0]), float(b[1]))
        return self.segment_free3(float(a[0]), float(a[1]), float(a[2]), float(b[0]), float(b[1]), float(b[2]))

    def segment_free2(self, a0: float, a1: float, b0: float, b1: float) -> bool:
        """2D :meth:`segment_free` on scalars (the motion-validator hot path)."""
        if abs(b1 - a1) >= abs(b0 - a0):
            return self._free2(a0, a1, b0, b1, self._views[1])
        return self._free2(a1, a0, b1, b0, self._views[0])

    def segment_free3(self, a0, a1, a2, b0, b1, b2) -> bool:
        """3D :meth:`segment_free` on scalars; the longest axis is walked as contiguous runs."""
        a = (a0, a1, a2)
        b = (b0, b1, b2)
        last = max(range(3), key=lambda k: abs(b[k] - a[k]))
        view = self._views[last]
        perm = view[0]
        return self._free3(tuple(a[k] for k in perm), tuple(b[k] for k in perm), view)

    def _free2(self, a0, a1, b0, b1, view) -> bool:
        _, (n0, n1), blk = view
        m = self.margin
        d0 = b0 - a0
        d1 = b1 - a1
        lo, hi = (a0, b0) if a0 <= b0 else (b0, a0)
        r_first = ceil(lo - 0.5 - m)
        r_last = floor(hi + 0.5 + m)
        if r_first < 0 or r_last >= n0:
            return False
        for r in range(r_first, r_last + 1):
            if d0 != 0.0:
                ta = (r - 0.5 - m - a0) / d0
                tb = (r + 0.5 + m - a0) / d0
                if ta > tb:
                    ta, tb = tb, ta
                t0 = ta if ta > 0.0 else 0.0
                t1 = tb if tb < 1.0 else 1.0
                if t0 > t1:
                    continue
                c0 = a1 + t0 * d1
                c1 = a1 + t1 * d1
            else:
                c0, c1 = a1, b1
            if c0 > c1:
                c0, c1 = c1, c0
            c_first = ceil(c0 - 0.5 - m)
            c_last = floor(c1 + 0.5 + m)
            if c_first < 0 or c_last >= n1:
                return False
            base = r * n1
            if blk.find(1, base + c_first, base + c_last + 1) != -1:
                return False
        return True

    def _free3(self, a, b, view) -> bool:
        _, (n0, n1, n2), blk = view
        m = self.margin
        a0, a1, a2 = a
        b0, b1, b2 = b
        d0 = b0 - a0
        d1 = b1 - a1
        d2 = b2 - a2
        lo, hi = (a0, b0) if a0 <= b0 else (b0, a0)
        z_first = ceil(lo - 0.5 - m)
        z_last = floor(hi + 0.5 + m)
        if z_first < 0 or z_last >= n0:
            return False
        for z in range(z_first, z_last + 1):
            if d0 != 0.0:
                ta = (z - 0.5 - m - a0) / d0
                tb = (z + 0.5 + m - a0) / d0
                if ta > tb:
                    ta, tb = tb, ta
                s0 = ta if ta > 0.0 else 0.0
                s1 = tb if tb < 1.0 else 1.0
                if s0 > s1:
                    continue
            else:
                s0, s1 = 0.0, 1.0
            y0 = a1 + s0 * d1
            y1 = a1 + s1 * d1
            if y0 > y1:
                y0, y1 = y1, y0
            r_first = ceil(y0 - 0.5 - m)
            r_last = floor(y1 + 0.5 + m)
            if r_first < 0 or r_last >= n1:
                return False
            for r in range(r_first, r_last + 1):
                if d1 != 0.0:
                    ta = (r - 0.5 - m - a1) / d1
                    tb = (r + 0.5 + m - a1) / d1
                    if ta > tb:
                        ta, tb = tb, ta
                    t0 = ta if ta > s0 else s0
                    t1 = tb if tb < s1 else s1
                    if t0 > t1:
                        continue
                else:
                    t0, t1 = s0, s1
                c0 = a2 + t0 * d2
                c1 = a2 + t1 * d2
                if c0 > c1:
                    c0, c1 = c1, c0
                c_first = ceil(c0 - 0.5 - m)
                c_last = floor(c1 + 0.5 + m)
                if c_first < 0 or c_last >= n2:
                    return False
                base = (z * n1 + r) * n2
                if blk.find(1, base + c_first, base + c_last + 1) != -1:
                    return False
        return True

    def path_free(self, points: np.ndarray) -> bool:
        """Whether every point and segment of ``points`` (``[L, nd]``) is free; False if empty."""
        if len(points) == 0:
            return False
        if not self.point_free(points[0]):
            return False
        return all(self.segment_free(p, q) for p, q in zip(points[:-1], points[1:]))


def segment_cells_many(a: np.ndarray, b: np.ndarray, shape) -> np.ndarray:
    """Flat indices of the cells crossed by many segments at once (for the search-space metric).

    Vectorised over a ragged list of boundary crossings. This is the supercover except for
    cells a segment only touches at a corner or along an edge (measure zero; irrelevant for a
    visited-cells count). Cells outside ``shape`` are dropped.

    Args:
      a, b: ``float[E, nd]`` segment endpoints in cell coordinates.
      shape: spatial shape ``S``.

    Returns:
      ``int64[M]`` flat (C-order) indices into ``S``, possibly with repeats.
    """
    nd = len(shape)
    a = np.asarray(a, np.float64).reshape(-1, nd)
    b = np.asarray(b, np.float64).reshape(-1, nd)
    e = a.shape[0]
    if e == 0:
        return np.zeros((0,), np.int64)
    d = b - a
    # Each piece of a segment between consecutive boundary crossings lies in one cell, which
    # is the start cell or one of the two cells on either side of the crossing that begins it:
    # so the endpoint cells plus both sides of every crossing are the crossed cells, no sort.
    parts = [np.floor(a + 0.5), np.floor(b + 0.5)]
    for k in range(nd):
        lo = np.minimum(a[:, k], b[:, k])
        hi = np.maximum(a[:, k], b[:, k])
        first = np.ceil(lo - 0.5)  # boundaries are h + 0.5 for integer h in [first, last]
        count = np.maximum(0, np.floor(hi - 0.5) - first + 1).astype(np.int64)
        count[d[:, k] == 0] = 0
        total = int(count.sum())
        if total == 0:
            continue
        eid = np.repeat(np.arange(e), count)
        h = first[eid] + (np.arange(total) - np.repeat(np.cumsum(count) - count, count))
        t = np.clip((h + 0.5 - a[eid, k]) / d[eid, k], 0.0, 1.0)
        side = np.floor(a[eid] + t[:, None] * d[eid] + 0.5)
        side[:, k] = h
        parts.append(side.copy())
        side[:, k] = h + 1
        parts.append(side)
    cells = np.concatenate(parts).astype(np.int64)
    inside = np.all((cells >= 0) & (cells < np.asarray(shape, np.int64)), axis=1)
    return np.ravel_multi_index(tuple(cells[inside].T), tuple(shape))


def visited_cells(vertices: np.ndarray, a: np.ndarray, b: np.ndarray, shape) -> np.ndarray:
    """The cells touched by the vertices and by the segments ``a -> b`` (the search-space metric).

    The same set as marking ``floor(vertices + 0.5)`` (cells inside ``shape``) and
    :func:`segment_cells_many` ``(a, b, shape)``, computed in one pass: cell coordinates are
    clamped into a grid padded by one cell on every side, so cells outside ``shape`` land on
    the padding and are cut off at the end, with no per-cell bounds masks or index lists.

    Args:
      vertices: ``float[V, nd]`` points in cell coordinates.
      a, b: ``float[E, nd]`` segment endpoints.
      shape: spatial shape ``S``.

    Returns:
      ``bool[*S]``.
    """
    shape = tuple(int(s) for s in shape)
    nd = len(shape)
    pad = tuple(s + 2 for s in shape)
    strides = [1] * nd
    for k in range(nd - 2, -1, -1):
        strides[k] = strides[k + 1] * pad[k + 1]
    out = np.zeros(int(np.prod(pad)), dtype=bool)

    def flat_of(cells: np.ndarray, axes) -> np.ndarray:
        # cells: float[N, len(axes)] cell indices; clamped into [-1, n] then shifted by the pad
        f = None
        for col, k in enumerate(axes):
            c = np.clip(cells[:, col], -1.0, shape[k]).astype(np.int64) + 1
            f = c * strides[k] if f is None else f + c * strides[k]
        return f

    v = np.asarray(vertices, np.float64).reshape(-1, nd)
    if len(v):
        out[flat_of(np.floor(v + 0.5), range(nd))] = True
    a = np.asarray(a, np.float64).reshape(-1, nd)
    b = np.asarray(b, np.float64).reshape(-1, nd)
    e = a.shape[0]
    if e:
        out[flat_of(np.floor(a + 0.5), range(nd))] = True
        out[flat_of(np.floor(b + 0.5), range(nd))] = True
        d = b - a
        for k in range(nd):
            # Boundaries h + 0.5 crossed on axis k; both cells beside each crossing (see
            # segment_cells_many).
            ak = a[:, k]
            dk = d[:, k]
            lo = np.minimum(ak, b[:, k])
            hi = np.maximum(ak, b[:, k])
            first = np.ceil(lo - 0.5)
            count = np.floor(hi - 0.5) - first + 1
            count[(count < 0) | (dk == 0)] = 0
            count = count.astype(np.int64)
            total = int(count.sum())
            if total == 0:
                continue
            eid = np.repeat(np.arange(e), count)
            h = np.arange(total) + np.repeat(first - (np.cumsum(count) - count), count)
            t = np.clip((h + 0.5 - ak[eid]) / dk[eid], 0.0, 1.0)
            base = 0
            for j in range(nd):
                if j != k:
                    c = np.floor(a[:, j][eid] + t * d[:, j][eid] + 0.5)
                    base = base + (np.clip(c, -1.0, shape[j]).astype(np.int64) + 1) * strides[j]
            hk = np.clip(h, -1.0, shape[k]).astype(np.int64) + 1
            out[base + hk * strides[k]] = True
            hk1 = np.clip(h + 1, -1.0, shape[k]).astype(np.int64) + 1
            out[base + hk1 * strides[k]] = True
    inner = tuple(slice(1, s + 1) for s in shape)
    return out.reshape(pad)[inner].copy()


def tree_trace(roots, edge_a, edge_b, vertices):
    """A tree or roadmap as a search trace: ``(points float32[T, nd], parent int32[T])``
    (``trace_points`` / ``trace_parent`` of one problem).

    The roots come first (parent -1); then, for each edge in order, its new end with the index
    of its other end's first entry as its parent: the new end is ``b`` of ``(a, b)``, or ``a``
    when only ``b`` is already in the trace (``a`` is added first, parent -1, when neither
    is); then the vertices no edge touches (parent -1). A point is repeated when several edges
    reach it (a roadmap), so every edge is drawn once. The OMPL adapter passes a tree's edges
    in the order the planner added them where it records the tree (RRT, RRT-Connect, PRM) and
    by their newer planner-data vertex otherwise; ``sprm`` passes all its vertices as roots,
    then its edges by their newer vertex.
    """
    nd = np.asarray(vertices).shape[-1] if np.asarray(vertices).size else len(roots[0])
    points: list = []
    parent: list = []
    first: dict = {}

    def add(p, par: int) -> int:
        first.setdefault(p, len(points))
        points.append(p)
        parent.append(par)
        return first[p]

    for r in roots:
        add(tuple(np.asarray(r, np.float64).tolist()), -1)
    for a, b in zip(np.asarray(edge_a, np.float64).tolist(), np.asarray(edge_b, np.float64).tolist()):
        a, b = tuple(a), tuple(b)
        if a not in first and b in first:  # grown from b (a goal tree checks its motions towards the tree)
            a, b = b, a
        ia = first.get(a)
        add(b, add(a, -1) if ia is None else ia)
    for v in np.asarray(vertices, np.float64).reshape(-1, nd).tolist():
        if tuple(v) not in first:
            add(tuple(v), -1)
    return np.asarray(points, np.float32).reshape(-1, nd), np.asarray(parent, np.int32)
