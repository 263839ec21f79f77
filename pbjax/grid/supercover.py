"""Batched supercover collision checks of continuous points and segments, in JAX.

The rule is the one eval judges continuous paths by (:mod:`pbjax.eval.metrics`, DESIGN.md
§3): a segment ``a -> b`` is free when every cell whose closed box ``[c - 0.5, c + 0.5]``
it touches is free, a point lying within :data:`EPS` of a cell boundary touching the cells
on both sides; cells outside the array are blocked. :func:`pbjax.moves.segment_cells` (with
``eps=EPS``) is the plain numpy reference of the same set.

Metrics sample every boundary crossing and the middle of every interval between crossings
(which needs a sort). The cells a segment touches are also exactly:

- the cells within ``0.5 + EPS`` (per axis) of each end point, and
- at each crossing of a boundary ``x_k = h + 0.5`` (``0 <= t <= 1``), the cells ``h`` and
  ``h + 1`` on axis ``k`` times the cells within ``0.5 + EPS`` of the crossing point on the
  other axes

(an interval between consecutive crossings lies in one cell, which the crossings at its ends
already include), so the check here needs no sort. Each crossing costs ``2**(nd-1)`` lookups
in a table of the cell pairs ``(h, h+1)`` along its axis (:func:`segment_tables`).

All points are ``float32[nd]`` in cell coordinates (cell centres are integers, the same axis
order as the maps).
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["EPS", "SegmentTables", "segment_tables", "point_blocked", "segment_blocked", "crossing_cap", "segment_visit_cells"]

EPS = 1e-5
"""On-a-cell-boundary tolerance (cells), the value of ``pbjax.eval.metrics``."""


class SegmentTables(NamedTuple):
    """Lookup tables of one map for :func:`point_blocked` / :func:`segment_blocked`.

    Attributes:
      occ: ``bool[*(S + 2)]`` the map padded by one blocked cell on every side (cell ``c`` is
        at ``c + 1``).
      cross: per axis ``k``, ``bool[2**(nd-1), *(S + 2)]``: entry ``m`` at cell ``c`` is True
        when a blocked cell lies in the box ``c + {0, 1} e_k + sum_j {0, m_j} e_j`` (``j`` the
        other axes, ``m_j`` the bits of ``m``): the cells a crossing of the boundary between
        ``c`` and ``c + e_k`` touches, lying on boundaries of the other axes where ``m_j``.
    """

    occ: jax.Array
    cross: tuple


def _dilate(x: jax.Array, axis: int) -> jax.Array:
    """``x[c] | x[c + e_axis]`` (the last slice along ``axis`` stays as it is; it is padding)."""
    nxt = jnp.concatenate([lax.slice_in_dim(x, 1, x.shape[axis], axis=axis), lax.slice_in_dim(x, -1, None, axis=axis)], axis=axis)
    return x | nxt


def segment_tables(occupancy: jax.Array) -> SegmentTables:
    """The tables of :class:`SegmentTables` for ``occupancy: bool[*S]`` (True = blocked)."""
    occ = jnp.pad(jnp.asarray(occupancy, bool), 1, constant_values=True)
    nd = occ.ndim
    cross = []
    for k in range(nd):
        pair = _dilate(occ, k)
        others = [j for j in range(nd) if j != k]
        tabs = []
        for m in range(2 ** (nd - 1)):
            t = pair
            for bit, j in enumerate(others):
                if (m >> bit) & 1:
                    t = _dilate(t, j)
            tabs.append(t)
        cross.append(jnp.stack(tabs))
    return SegmentTables(occ, tuple(cross))


def _near(x: jax.Array):
    """Lowest and highest cell index within ``0.5 + EPS`` of the coordinate ``x`` (metrics' rule)."""
    r = x + 0.5
    f = jnp.round(r)
    on = jnp.abs(r - f) <= EPS
    lo = jnp.where(on, f - 1, jnp.floor(r)).astype(jnp.int32)
    hi = jnp.where(on, f, jnp.floor(r)).astype(jnp.int32)
    return lo, hi


def _lookup(table: jax.Array, idx) -> jax.Array:
    """``table`` at cell indices ``idx`` (a tuple of int arrays), shifted by the padding and
    clamped so that anything outside the map lands on the blocked padding."""
    return table[tuple(jnp.clip(i + 1, 0, n - 1) for i, n in zip(idx, table.shape))]


def point_blocked(t: SegmentTables, p: jax.Array, *, row=None) -> jax.Array:
    """Whether the point ``p: float32[nd]`` touches a blocked cell (or lies outside the map).

    ``row``: with tables of several maps (a leading map axis, :func:`segment_tables` under
    ``vmap``), the map to use."""
    nd = p.shape[-1]
    near = [_near(p[k]) for k in range(nd)]
    occ = t.occ
    pre = () if row is None else (row,)
    shape = occ.shape[len(pre):]
    out = jnp.bool_(False)
    for corner in itertools.product((0, 1), repeat=nd):
        idx = tuple(near[k][c] for k, c in enumerate(corner))
        out = out | occ[pre + tuple(jnp.clip(i + 1, 0, n - 1) for i, n in zip(idx, shape))]
    return out


def crossing_cap(length: float) -> int:
    """Crossing slots per axis that cover every segment up to ``length`` cells long."""
    return int(max(0.0, float(length))) + 2


def _crossings(a, b, k: int, cap: int):
    """The crossings of the boundaries ``x_k = h + 0.5`` by the segment ``a -> b``, walked from
    its end with the lower coordinate ``k``: ``(ok, h, p)`` with ``ok: bool[cap]``, ``h:
    int32[cap]`` (the cells ``h``, ``h + 1`` meet there) and ``p: float32[cap, nd]`` the
    crossing points (coordinate ``k`` not filled in)."""
    swap = b[k] < a[k]
    lo = jnp.where(swap, b, a)
    hi = jnp.where(swap, a, b)
    dk = hi[k] - lo[k]
    slope = (hi - lo) / jnp.where(dk > 0, dk, 1.0)
    x = jnp.ceil(lo[k] - 0.5 - EPS) + 0.5 + jnp.arange(cap, dtype=jnp.float32)
    ok = (dk > 0) & (x >= lo[k]) & (x <= hi[k])
    p = lo[None, :] + (x - lo[k])[:, None] * slope[None, :]
    return ok, (x - 0.5).astype(jnp.int32), p


def segment_blocked(t: SegmentTables, a: jax.Array, b: jax.Array, *, cap: int, ends: bool = True, row=None) -> jax.Array:
    """Whether the segment ``a -> b`` (``float32[nd]`` each) touches a blocked cell.

    Args:
      t: the map's :func:`segment_tables`.
      a, b: end points in cell coordinates.
      cap: crossing slots per axis, at least ``crossing_cap(|b - a|)`` (a longer segment is
        checked only over its first ``cap`` crossings per axis).
      ends: also check the cells at the end points themselves; pass False when both are
        known to be free points (their crossings cover the rest of the segment).
      row: the map, with tables of several maps (as for :func:`point_blocked`).
    """
    nd = a.shape[-1]
    pre = () if row is None else (row,)
    bad = jnp.bool_(False)
    for k in range(nd):
        ok, h, p = _crossings(a, b, k, cap)
        idx = [None] * nd
        idx[k] = h
        m = jnp.zeros(h.shape, jnp.int32)
        for bit, j in enumerate(jj for jj in range(nd) if jj != k):
            r = p[:, j] + 0.5
            f = jnp.round(r)
            on = jnp.abs(r - f) <= EPS
            idx[j] = jnp.where(on, f - 1, jnp.floor(r)).astype(jnp.int32)
            m = m | (on.astype(jnp.int32) << bit)
        tab = t.cross[k]
        hit = tab[pre + (m,) + tuple(jnp.clip(i + 1, 0, n - 1) for i, n in zip(idx, tab.shape[len(pre) + 1 :]))]
        bad = bad | jnp.any(hit & ok)
    if ends:
        bad = bad | point_blocked(t, a, row=row) | point_blocked(t, b, row=row)
    return bad


def segment_visit_cells(a: jax.Array, b: jax.Array, *, cap: int) -> tuple:
    """The cells the search-space metric counts for the segment ``a -> b`` (as
    :func:`pbjax.planners._grid.visited_cells`): the end points' cells and both cells beside
    every boundary crossing, the other coordinates rounded.

    Returns:
      ``(cells, ok)``: ``int32[2 + 2 * nd * cap, nd]`` cell indices and ``bool[...]`` which of
      them are real (cells outside the map are left to the caller).
    """
    nd = a.shape[-1]
    cells = [jnp.floor(a + 0.5).astype(jnp.int32)[None], jnp.floor(b + 0.5).astype(jnp.int32)[None]]
    oks = [jnp.ones((2,), bool)]
    for k in range(nd):
        ok, h, p = _crossings(a, b, k, cap)
        p = jnp.floor(p + 0.5).astype(jnp.int32)
        for side in (0, 1):
            cells.append(p.at[:, k].set(h + side))
            oks.append(ok)
    return jnp.concatenate(cells), jnp.concatenate(oks)
