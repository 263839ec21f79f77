"""Obstacle point clouds from grid maps (the fixed-size obstacle input of MPNet)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

__all__ = ["to_point_cloud"]


@functools.partial(jax.jit, static_argnames=("n_points", "jitter"))
def to_point_cloud(key: jax.Array, occupancy: jax.Array, n_points: int, *, jitter: bool = True) -> jax.Array:
    """Samples a fixed number of obstacle points per map, uniformly over the blocked volume.

    Each point picks a blocked cell uniformly (with replacement) and, with ``jitter``, a
    uniform position inside that cell's box ``[c - 0.5, c + 0.5]`` per axis; without it, the
    cell centre. Works for any grid map, generated or loaded.

    Args:
      key: PRNG key.
      occupancy: ``bool[B, *S]``; True = blocked.
      n_points: points per map.
      jitter: sample inside the cell rather than at its centre.

    Returns:
      ``float32[B, n_points, nd]`` in cell coordinates (axis order of ``occupancy``). Maps
      without any blocked cell get NaN points.
    """
    if occupancy.ndim not in (3, 4):
        raise ValueError(f"occupancy: expected bool[B, H, W] or bool[B, D, H, W], got shape {occupancy.shape}")
    if int(n_points) < 1:
        raise ValueError(f"n_points: expected a positive number of points, got {n_points!r}")
    b = occupancy.shape[0]
    shape = occupancy.shape[1:]
    nd = len(shape)
    flat = occupancy.reshape(b, -1).astype(jnp.int32)
    k_cell, k_jit = jax.random.split(key)

    def one(k, row):
        cum = jnp.cumsum(row)
        total = cum[-1]
        r = jnp.floor(jax.random.uniform(k, (n_points,)) * total).astype(jnp.int32)
        idx = jnp.searchsorted(cum, r, side="right")  # first cell with cum > r: the r-th blocked one
        cells = jnp.stack(jnp.unravel_index(jnp.minimum(idx, row.size - 1), shape), axis=-1).astype(jnp.float32)
        return jnp.where(total > 0, cells, jnp.nan)

    pts = jax.vmap(one)(jax.random.split(k_cell, b), flat)
    if jitter:
        pts = pts + jax.random.uniform(k_jit, (b, n_points, nd), minval=-0.5, maxval=0.5)
    return pts
