"""Helpers shared by the grid networks: input encoding and a shift-based small convolution."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["grid_inputs", "shift_conv"]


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


def _shift2(x: jax.Array, di: int, dj: int) -> jax.Array:
    """``out[b, i, j] = x[b, i + di, j + dj]``, zero outside (``x: [B, H, W]``)."""
    h, w = x.shape[1], x.shape[2]
    p = max(abs(di), abs(dj))
    xp = jnp.pad(x, ((0, 0), (p, p), (p, p)))
    return xp[:, p + di : p + di + h, p + dj : p + dj + w]


def shift_conv(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """Single-input-channel SAME convolution (cross-correlation, zero padding) by shifted adds.

    Equal to ``lax.conv_general_dilated`` with one input channel and SAME padding (tested), but
    much faster on the CPU for the tiny channel counts of the value-iteration recurrence.

    Args:
      x: ``float[B, H, W]``.
      kernel: ``float[F, F, C]`` with odd ``F``.

    Returns:
      ``float[B, H, W, C]``.
    """
    f = kernel.shape[0]
    half = f // 2
    out = None
    for i in range(f):
        for j in range(f):
            t = _shift2(x, i - half, j - half)[..., None] * kernel[i, j]
            out = t if out is None else out + t
    return out
