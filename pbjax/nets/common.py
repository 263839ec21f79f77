"""Helpers shared by the grid networks."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["grid_inputs"]


def grid_inputs(occupancy: jax.Array, goal: jax.Array) -> jax.Array:
    """Encodes maps and goals as network input channels.

    Args:
      occupancy: ``bool[B, H, W]``; True = blocked.
      goal: ``int[B, 2]`` goal cells.

    Returns:
      ``float32[B, H, W, 2]``: channel 0 = free (1) / blocked (0), channel 1 = goal one-hot.
    """
    b = occupancy.shape[0]
    g = jnp.zeros(occupancy.shape, jnp.float32).at[jnp.arange(b), goal[:, 0], goal[:, 1]].set(1.0)
    return jnp.stack([(~occupancy).astype(jnp.float32), g], -1)
