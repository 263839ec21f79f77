"""Exact Euclidean distance transform of occupancy grids, batched, 2D and 3D.

``distance_transform(occupancy)[b, *c]`` is the Euclidean distance from the centre of cell ``c``
to the centre of the nearest blocked cell, where everything outside the array counts as
blocked (DESIGN.md §2). Blocked cells are at 0, a free border cell is at 1 from the outside ring.

The transform is separable (Felzenszwalb & Huttenlocher 2012): the squared distance is
``min_y sum_a (x_a - y_a)^2`` over blocked ``y``, which is computed one axis at a time as
``f(x) = min_y (x - y)^2 + g(y)`` along every line. Here each pass is the plain min over a line,
taken over growing offsets ``|x - y|`` with the whole batch as one vector operation and stopped
as soon as no larger offset can lower any value (``O(n * r)`` for a largest distance ``r``).
Everything is integer arithmetic until the final square root, so the result is the correctly
rounded float32 of the exact distance. The outside ring is added as a padding of blocked cells;
the nearest outside cell of an inside cell always lies on that ring, so this is exact.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["distance_transform", "squared_distance_transform"]

# Larger than any squared distance on a supported grid (3 * 4096^2 ~ 5e7), small enough that
# adding a squared axis offset never overflows int32.
_FAR = 1 << 28


def _pass(g: jax.Array, axis: int) -> jax.Array:
    """``f[..., x, ...] = min_y (x - y)^2 + g[..., y, ...]`` along ``axis`` (int32 in and out).

    The min is taken over growing offsets ``k = |x - y|``; it stops once ``k^2`` exceeds every
    current value of ``f`` (no farther ``y`` can lower any of them), so a map whose free cells
    are all near an obstacle needs only a few iterations instead of the full line length.
    """
    n = g.shape[axis]
    pad = [(0, 0)] * g.ndim
    pad[axis] = (n, n)
    gp = jnp.pad(g, pad, constant_values=_FAR)

    def shifted(k):
        return lax.dynamic_slice_in_dim(gp, n + k, n, axis), lax.dynamic_slice_in_dim(gp, n - k, n, axis)

    def cond(state):
        k, f = state
        return (k < n) & (k * k <= jnp.max(f))

    def body(state):
        k, f = state
        a, b = shifted(k)
        return k + 1, jnp.minimum(f, jnp.minimum(jnp.minimum(a, b) + k * k, _FAR))

    _, f = lax.while_loop(cond, body, (jnp.int32(1), g))
    return f


def _first_pass(blocked: jax.Array, axis: int) -> jax.Array:
    """Squared distance to the nearest blocked cell on the same line along ``axis`` (int32).

    For a binary line this is the 1D distance transform: the gap to the last blocked cell at or
    before ``x`` and to the first one at or after it, from a running max / min of indices.
    """
    n = blocked.shape[axis]
    shape = [1] * blocked.ndim
    shape[axis] = n
    idx = jnp.arange(n, dtype=jnp.int32).reshape(shape)
    before = lax.cummax(jnp.where(blocked, idx, -_FAR), axis=axis)
    after = lax.cummin(jnp.where(blocked, idx, _FAR), axis=axis, reverse=True)
    d = jnp.minimum(jnp.minimum(idx - before, after - idx), 1 << 14)
    return d * d


@jax.jit
def squared_distance_transform(occupancy: jax.Array) -> jax.Array:
    """Exact squared Euclidean distance to the nearest blocked cell, ``int32[B, *S]``.

    Args:
      occupancy: ``bool[B, H, W]`` or ``bool[B, D, H, W]``; True = blocked. Outside is blocked.
    """
    occ = jnp.asarray(occupancy)
    nd = occ.ndim - 1
    padded = jnp.pad(occ, [(0, 0)] + [(1, 1)] * nd, constant_values=True)
    g = _first_pass(padded, 1)
    for axis in range(2, nd + 1):
        g = _pass(g, axis)
    return g[(slice(None),) + (slice(1, -1),) * nd]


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
    return jnp.sqrt(squared_distance_transform(occ).astype(jnp.float32))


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
