"""Obstacle rays: how many free cells a straight walk from each cell meets in each of the 8
(2D) or 26 (3D) directions before a blocked cell or the map edge.

The per-step features of PathBench's sequence planners (the LSTM family) and the field of
view of WPN-view are made of them.
"""

from __future__ import annotations

import itertools
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from pbjax.grid.cells import shift

__all__ = ["ray_directions", "ray_distances", "clipped_ray_distances"]


def ray_directions(nd: int) -> np.ndarray:
    """``int32[R, nd]`` ray directions: 8 in 2D, 26 in 3D (all non-zero unit offsets, in
    lexicographic order)."""
    return np.asarray([d for d in itertools.product((-1, 0, 1), repeat=nd) if any(d)], np.int32)


def _sweep(occ, n: int) -> jax.Array:
    out = []
    for d in ray_directions(occ.ndim - 1):
        blocked_next = shift(occ, d, True)

        def body(_, r, d=d, blocked_next=blocked_next):
            return jnp.where(blocked_next, 0.0, 1.0 + shift(r, d, 0.0))

        r = jax.lax.fori_loop(0, n, body, jnp.zeros(occ.shape, jnp.float32))
        out.append(jnp.where(occ, 0.0, r))
    return jnp.stack(out, -1)


@jax.jit
def ray_distances(occupancy) -> jax.Array:
    """Free cells along each ray direction before the first blocked cell or the map edge.

    Args:
      occupancy: ``bool[B, *S]``; True = blocked.

    Returns:
      ``float32[B, *S, R]``, ``R`` = 8 (2D) / 26 (3D) in :func:`ray_directions` order; 0 when
      the neighbour in that direction is blocked; undefined meaning (0) at blocked cells.
    """
    return _sweep(occupancy, max(occupancy.shape[1:]))


@partial(jax.jit, static_argnames=("clip",))
def clipped_ray_distances(occupancy, clip: int) -> jax.Array:
    """``min(ray_distances(occupancy), clip)`` in ``clip`` sweeps instead of ``max(S)``.

    Args:
      occupancy: ``bool[B, *S]``; True = blocked.
      clip: static number of cells (>= 1) at which the distances stop counting.

    Returns:
      ``float32[B, *S, R]`` as :func:`ray_distances`, clipped at ``clip``: on a 512x512 map with
      ``clip=16`` it is 32 times less work.
    """
    return _sweep(occupancy, int(clip))
