"""Cell shifts and argument checks shared by every grid kernel."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["shift", "neighbours", "check_occupancy", "check_cells", "gather_cells", "blocked_at"]


def shift(x: jax.Array, offset, fill, *, axis: int = 1) -> jax.Array:
    """``out[..., c, ...] = x[..., c + offset, ...]``, ``fill`` where ``c + offset`` leaves the map.

    Args:
      x: an array whose spatial axes are ``axis .. axis + len(offset) - 1`` (``axis=1`` for
        batch-first ``[B, *S, ...]``, ``axis=0`` for batch-minor ``[*S, B]``, ``axis=-2`` for
        ``[..., H, W]``).
      offset: ``int[nd]`` static cell offset, each component in -1..1.
      fill: value for cells whose source lies outside the map.
    """
    nd = len(offset)
    a = axis % x.ndim
    if a + nd > x.ndim:
        raise ValueError(f"shift: {nd} spatial axes from axis {axis} do not fit an array of shape {x.shape}")
    pad = [(0, 0)] * a + [(1, 1)] * nd + [(0, 0)] * (x.ndim - a - nd)
    xp = jnp.pad(x, pad, constant_values=fill)
    idx = (slice(None),) * a + tuple(slice(1 + int(o), 1 + int(o) + x.shape[a + k]) for k, o in enumerate(offset))
    return xp[idx]


def neighbours(x: jax.Array, offsets, fill=0.0, *, axis: int = 1) -> jax.Array:
    """``out[..., c, ..., m] = x[..., c + offsets[m], ...]`` stacked on a new last axis."""
    return jnp.stack([shift(x, o, fill, axis=axis) for o in offsets], -1)


def check_occupancy(occupancy, name: str = "occupancy") -> jax.Array:
    """``occupancy`` as a ``bool[B, H, W]`` / ``bool[B, D, H, W]`` array, or a clear error naming it."""
    occ = jnp.asarray(occupancy)
    if occ.ndim not in (3, 4):
        raise ValueError(f"{name}: expected bool[B, H, W] or bool[B, D, H, W], got shape {tuple(occ.shape)}")
    if occ.dtype != jnp.bool_:
        raise TypeError(f"{name}: expected dtype bool (True = blocked), got {occ.dtype}")
    return occ


def check_cells(cells, occ: jax.Array, name: str) -> jax.Array:
    """``cells`` as ``int32[B, nd]`` matching ``occ``'s batch and dimension, or an error naming it."""
    c = jnp.asarray(cells)
    b, nd = occ.shape[0], occ.ndim - 1
    if c.shape != (b, nd):
        raise ValueError(f"{name}: expected int32[B={b}, nd={nd}], got shape {tuple(c.shape)}")
    if not jnp.issubdtype(c.dtype, jnp.integer):
        raise TypeError(f"{name}: expected an integer dtype, got {c.dtype}")
    return c.astype(jnp.int32)


def gather_cells(values: jax.Array, cells: jax.Array) -> jax.Array:
    """``values[b, cells[b]]`` for each map: ``values: [B, *S]``, ``cells: int32[B, nd]`` -> ``[B]``."""
    b = values.shape[0]
    return values[(jnp.arange(b),) + tuple(cells.T)]


def blocked_at(occ: jax.Array, cells: jax.Array) -> jax.Array:
    """``occ: bool[*S]`` (one map) read at ``cells: int[..., nd]`` -> ``bool[...]``; outside the map is blocked."""
    shape = jnp.asarray(occ.shape, jnp.int32)
    outside = jnp.any((cells < 0) | (cells >= shape), axis=-1)
    idx = tuple(jnp.clip(cells[..., k], 0, occ.shape[k] - 1) for k in range(occ.ndim))
    return outside | occ[idx]
