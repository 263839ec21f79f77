"""Axis-aligned box masks, shared by the ``block`` and ``house`` families."""

from __future__ import annotations

import string

import jax
import jax.numpy as jnp

LETTERS = string.ascii_lowercase  # einsum axis names


def axis_masks(lo: jax.Array, hi: jax.Array, shape: tuple) -> list:
    """1D masks ``lo[..., a] <= x <= hi[..., a]`` per axis, each ``bool[..., S_a]``."""
    return [(jnp.arange(s) >= lo[..., a, None]) & (jnp.arange(s) <= hi[..., a, None]) for a, s in enumerate(shape)]


def outer(masks: list) -> jax.Array:
    """Outer AND of per-axis masks ``[S_0], [S_1], ...`` -> ``bool[*S]``."""
    out = masks[0]
    for m in masks[1:]:
        out = out[..., None] & m.reshape((1,) * (out.ndim) + m.shape)
    return out
