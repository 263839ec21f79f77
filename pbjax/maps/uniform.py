"""The ``uniform`` map family: exactly ``round(rate * N)`` blocked cells chosen uniformly."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.maps._checks import DEFAULT_SHAPE, check_range, check_shape, count_range
from pbjax.maps.family import register_family

__all__ = ["uniform_maps"]


def _kth_threshold(keys: jax.Array, count: jax.Array) -> jax.Array:
    """Per row, the largest ``t`` with ``#(keys < t) <= count`` (bitwise bisection, 32 passes).

    Args:
      keys: ``uint32[B, N]``; count: ``int32[B]``.
    """

    def body(i, t):
        bit = jnp.left_shift(jnp.uint32(1), (31 - i).astype(jnp.uint32))
        cand = t | bit
        below = jnp.sum(keys < cand[:, None], axis=1, dtype=jnp.int32)
        return jnp.where(below <= count, cand, t)

    return lax.fori_loop(0, 32, body, jnp.zeros(keys.shape[:1], jnp.uint32))


@functools.partial(jax.jit, static_argnames=("n", "shape", "fill"))
def uniform_maps(key: jax.Array, n: int, shape: tuple = DEFAULT_SHAPE, *, fill: tuple = (0.1, 0.3)) -> jax.Array:
    """Uniform random fill: each map blocks exactly ``round(rate * N)`` cells chosen uniformly.

    Args:
      key: PRNG key.
      n: batch size ``B``.
      shape: spatial shape ``S`` (2D or 3D).
      fill: ``(low, high)`` range of the per-map fill rate (uniform in it).

    Returns:
      ``bool[B, *S]``; True = blocked.
    """
    shape = check_shape(shape)
    n_cells = int(np.prod(shape))
    kmin, kmax = count_range("fill", fill, n_cells)
    fill = check_range("fill", fill, lo=0.0, hi=1.0)
    bits = jax.random.bits(key, (n, n_cells + 1), jnp.uint32)  # one PRNG call: cells + rate
    rate = fill[0] + (bits[:, -1] >> 8).astype(jnp.float32) * (2.0**-24) * (fill[1] - fill[0])
    count = jnp.clip(jnp.round(rate * n_cells), kmin, kmax).astype(jnp.int32)
    bits = bits[:, :-1]
    idx_bits = max(1, (n_cells - 1).bit_length())
    if idx_bits <= 16:  # unique keys: random high bits, cell index low bits
        keys = (bits << jnp.uint32(idx_bits)) | jnp.arange(n_cells, dtype=jnp.uint32)
    else:  # ties have probability ~N^2 / 2^33 per map and cost at most a cell
        keys = bits
    thr = _kth_threshold(keys, count)
    return (keys < thr[:, None]).reshape((n,) + shape)


register_family("uniform", uniform_maps, doc="uniform random fill, fill rate uniform in a range")
