"""Exact Euclidean distance transform of occupancy grids, batched, 2D and 3D.

``distance_transform(occupancy)[b, *c]`` is the Euclidean distance from the centre of cell ``c``
to the centre of the nearest blocked cell, where everything outside the array counts as
blocked (DESIGN.md §2). Blocked cells are at 0, a free border cell is at 1 from the outside ring.

The transform is separable (Felzenszwalb & Huttenlocher 2012): the squared distance is
``min_y sum_a (x_a - y_a)^2`` over blocked ``y``, which is computed one axis at a time as
``f(x) = min_y (x - y)^2 + g(y)`` along every line.

- The first axis is the 1D distance transform of a binary line, ``O(n)``: the gap to the last
  blocked cell at or before ``x`` and to the first one at or after it (a running max / min of
  indices, the outside counting as blocked at ``-1`` and ``n``).
- Every further axis is the plain min over the line, taken over growing offsets ``|x - y|`` and
  stopped as soon as no larger offset can lower any value (``O(n * r)`` for a largest distance
  ``r``, which is at most half the shortest side since the outside is blocked).

The batch is laid out batch-minor (``[*S, C]``: every shift along a spatial axis is a contiguous
block copy and every min a wide vector operation over maps) and cut into cache-sized chunks
(``lax.map``), each with its own early stop. Everything is int32 arithmetic until the final
square root, so the result is the correctly rounded float32 of the exact distance.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

__all__ = ["distance_transform", "squared_distance_transform"]

# Larger than any squared distance on a supported grid (3 * 4097^2 ~ 5e7), small enough that
# adding a squared axis offset never overflows int32.
_FAR = 1 << 28
_UNROLL = 4  # offsets per while-loop iteration (fused into one pass over the chunk)
_CHUNK_CELLS = 1 << 16  # cells per chunk (int32: 256 KiB per array)


def _axis_index(shape, axis: int) -> jax.Array:
    """``int32`` index along ``axis``, broadcastable to ``shape``."""
    s = [1] * len(shape)
    s[axis] = shape[axis]
    return jnp.arange(shape[axis], dtype=jnp.int32).reshape(s)


def _first_pass(blocked: jax.Array, axis: int) -> jax.Array:
    """Squared distance to the nearest blocked cell on the same line along ``axis`` (int32),
    the outside counting as blocked.

    For a binary line this is the 1D distance transform: the gap to the last blocked cell at or
    before ``x`` (``-1`` if none) and to the first one at or after it (``n`` if none).
    """
    n = blocked.shape[axis]
    idx = _axis_index(blocked.shape, axis)
    before = lax.cummax(jnp.where(blocked, idx, -1), axis=axis)
    after = lax.cummin(jnp.where(blocked, idx, n), axis=axis, reverse=True)
    d = jnp.minimum(idx - before, after - idx)
    return d * d


def _pass(g: jax.Array, axis: int) -> jax.Array:
    """``f[..., x, ...] = min_y (x - y)^2 + g[..., y, ...]`` along ``axis``, the outside
    (``y = -1`` and ``y = n``) counting as blocked (``g = 0``); int32 in and out.

    The min is taken over growing offsets ``k = |x - y|``, ``_UNROLL`` of them per iteration; it
    stops once ``k^2`` exceeds every current value of ``f`` (no farther ``y`` can lower any of
    them), so a chunk whose free cells are all near an obstacle needs only a few iterations.
    """
    n = g.shape[axis]
    idx = _axis_index(g.shape, axis)
    edge = jnp.minimum(idx + 1, n - idx)
    f0 = jnp.minimum(g, edge * edge)
    span = n + _UNROLL
    pad = [(0, 0)] * g.ndim
    pad[axis] = (span, span)
    gp = jnp.pad(g, pad, constant_values=_FAR)

    def cond(state):
        k, f = state
        return (k < n) & (k * k <= jnp.max(f))

    def body(state):
        k, f = state
        for j in range(_UNROLL):
            kk = k + j
            a = lax.dynamic_slice_in_dim(gp, span + kk, n, axis)
            b = lax.dynamic_slice_in_dim(gp, span - kk, n, axis)
            f = jnp.minimum(f, jnp.minimum(a, b) + kk * kk)
        return k + _UNROLL, f

    _, f = lax.while_loop(cond, body, (jnp.int32(1), f0))
    return f


def _chunk_sq(blocked: jax.Array) -> jax.Array:
    """Squared EDT of one batch-minor chunk ``bool[*S, C]`` -> ``int32[*S, C]``."""
    nd = blocked.ndim - 1
    g = _first_pass(blocked, 0)
    for axis in range(1, nd):
        g = _pass(g, axis)
    return g


def _chunked(fn, occ: jax.Array) -> jax.Array:
    """Applies ``fn`` (``bool[*S, C] -> [*S, C]``) to cache-sized batch-minor chunks of ``occ``
    (``bool[B, *S]``) and returns ``[B, *S]``."""
    b, shape = occ.shape[0], occ.shape[1:]
    nd = len(shape)
    cells = int(np.prod(shape))
    c = max(1, _CHUNK_CELLS // cells)
    c = int(min(1 << int(math.floor(math.log2(c))), b))
    nchunk = -(-b // c)
    bp = nchunk * c
    if bp != b:  # padding maps are all blocked: 0 everywhere, no loop iterations
        occ = jnp.concatenate([occ, jnp.ones((bp - b,) + shape, bool)], 0)
    perm = (0,) + tuple(range(2, nd + 2)) + (1,)  # [n, C, *S] -> [n, *S, C]
    x = occ.reshape((nchunk, c) + shape).transpose(perm)
    y = lax.map(fn, x)
    inv = (0, nd + 1) + tuple(range(1, nd + 1))  # [n, *S, C] -> [n, C, *S]
    return y.transpose(inv).reshape((bp,) + shape)[:b]


@jax.jit
def squared_distance_transform(occupancy: jax.Array) -> jax.Array:
    """Exact squared Euclidean distance to the nearest blocked cell, ``int32[B, *S]``.

    Args:
      occupancy: ``bool[B, H, W]`` or ``bool[B, D, H, W]``; True = blocked. Outside is blocked.
    """
    return _chunked(_chunk_sq, jnp.asarray(occupancy))


def _check(occupancy) -> jax.Array:
    occ = jnp.asarray(occupancy)
    if occ.ndim not in (3, 4):
        raise ValueError(f"occupancy: expected bool[B, H, W] or bool[B, D, H, W], got shape {tuple(occ.shape)}")
    if occ.dtype != jnp.bool_:
        raise TypeError(f"occupancy: expected dtype bool (True = blocked), got {occ.dtype}")
    if max(occ.shape[1:]) > 4096:
        raise ValueError(f"occupancy: sides above 4096 cells are not supported, got shape {tuple(occ.shape)}")
    return occ


@jax.jit
def _edt(occ: jax.Array) -> jax.Array:
    return _chunked(lambda x: jnp.sqrt(_chunk_sq(x).astype(jnp.float32)), occ)


def distance_transform(occupancy) -> jax.Array:
    """Exact Euclidean distance from every cell centre to the nearest blocked cell centre.

    Args:
      occupancy: ``bool[B, H, W]`` or ``bool[B, D, H, W]``; True = blocked. Everything outside
        the array counts as blocked, so free border cells are at distance 1.

    Returns:
      ``float32[B, *S]``: 0 on blocked cells, >= 1 on free cells.

    Example::

        >>> occ = jnp.zeros((1, 3, 5), bool)
        >>> distance_transform(occ)[0, 1]
        Array([1., 2., 2., 2., 1.], dtype=float32)
    """
    return _edt(_check(occupancy))
