"""The ``block`` map family: a random number of axis-aligned blocks (boxes in 3D) whose union
reaches a fill rate in a range."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.maps._boxes import LETTERS, axis_masks, outer
from pbjax.maps._checks import DEFAULT_SHAPE, check_range, check_shape, count_range
from pbjax.maps.family import register_family

__all__ = ["block_maps"]


def _block_one(key, shape: tuple, blocks: tuple, fill: tuple, kmin: int, kmax: int, candidates: int):
    nd = len(shape)
    n_cells = int(np.prod(shape))
    size = jnp.asarray(shape, jnp.int32)
    # all randomness in one draw (few PRNG calls keep the compile short)
    u = jax.random.uniform(key, (blocks[1] * 2 * candidates * nd + 2,))
    u_blocks = u[2:].reshape(blocks[1], 2, candidates, nd)
    nb = blocks[0] + jnp.floor(u[0] * (blocks[1] - blocks[0] + 1)).astype(jnp.int32)
    rate = fill[0] + u[1] * (fill[1] - fill[0])
    target = jnp.clip(jnp.round(rate * n_cells), kmin, kmax).astype(jnp.int32)
    spec = ",".join([LETTERS[:nd]] + [f"k{c}" for c in LETTERS[:nd]]) + "->k"

    def body(i, occ):
        u_side, u_pos = u_blocks[i, 0], u_blocks[i, 1]
        count = jnp.sum(occ, dtype=jnp.int32)
        left = jnp.maximum(nb - i, 1)
        area = jnp.maximum((target - count).astype(jnp.float32) / left, 1.0)
        # K candidate boxes of about `area` cells: random aspect, last side set to hit the area
        logr = (2.0 * u_side - 1.0) * np.log(2.0)
        logr = logr - jnp.mean(logr, axis=1, keepdims=True)
        sides = jnp.clip(jnp.round(area ** (1.0 / nd) * jnp.exp(logr)), 1, size).astype(jnp.int32)
        rest = jnp.prod(sides[:, :-1], axis=1).astype(jnp.float32)
        # even candidates round the last side down, odd ones up: near either end of the fill
        # range one of them stays inside it
        ratio = area / rest
        rounded = jnp.where(jnp.arange(candidates) % 2 == 0, jnp.floor(ratio), jnp.ceil(ratio))
        last = jnp.clip(rounded, 1, size[-1]).astype(jnp.int32)
        sides = sides.at[:, -1].set(last)
        pos = jnp.floor(u_pos * (size - sides + 1)).astype(jnp.int32)
        masks = axis_masks(pos, pos + sides - 1, shape)  # each [K, S_a]
        overlap = jnp.einsum(spec, occ.astype(jnp.float32), *[m.astype(jnp.float32) for m in masks])
        result = count + jnp.prod(sides, axis=1) - jnp.round(overlap).astype(jnp.int32)
        in_range = (result >= kmin) & (result <= kmax)
        # the last block must land in range; every block prefers the count nearest the plan
        err = jnp.abs(result - (count + jnp.round(area).astype(jnp.int32))).astype(jnp.float32)
        err = err + jnp.where((i == nb - 1) & ~in_range, 1e9, 0.0)
        best = jnp.argmin(err)
        box = outer([m[best] for m in masks])
        return jnp.where(i < nb, occ | box, occ)

    return lax.fori_loop(0, blocks[1], body, jnp.zeros(shape, jnp.bool_))


@functools.partial(jax.jit, static_argnames=("n", "shape", "blocks", "fill", "candidates"))
def block_maps(
    key: jax.Array,
    n: int,
    shape: tuple = DEFAULT_SHAPE,
    *,
    blocks: tuple = (1, 6),
    fill: tuple = (0.1, 0.3),
    candidates: int = 8,
) -> jax.Array:
    """Block maps: a random number of axis-aligned boxes reaching a fill rate in a range.

    Per map a block count (uniform integer in ``blocks``) and a target fill (uniform in
    ``fill``) are drawn; blocks are placed one after another, each sized to the remaining
    area over the remaining blocks with a random aspect ratio (1:2 .. 2:1 per axis), at the
    best of ``candidates`` random positions (the one whose union count is nearest the plan,
    so overlaps are compensated). The union's fill lands in ``fill`` almost always; the
    ``block`` family's acceptance test makes :func:`pbjax.maps.generate` redraw the rare miss.

    Args:
      key: PRNG key.
      n: batch size ``B``.
      shape: spatial shape ``S``.
      blocks: ``(low, high)`` number of blocks, integers >= 1.
      fill: ``(low, high)`` fill-rate range.
      candidates: random positions tried per block.

    Returns:
      ``bool[B, *S]``; True = blocked.
    """
    shape = check_shape(shape)
    blocks = check_range("blocks", blocks, lo=1, integer=True)
    n_cells = int(np.prod(shape))
    kmin, kmax = count_range("fill", fill, n_cells)
    fill = check_range("fill", fill, lo=0.0, hi=1.0)
    one = functools.partial(
        _block_one, shape=shape, blocks=blocks, fill=fill, kmin=kmin, kmax=kmax, candidates=int(candidates)
    )
    return jax.vmap(one)(jax.random.split(key, n))


def _fill_accept(occupancy: jax.Array, *, fill=(0.1, 0.3), **_) -> jax.Array:
    """``bool[B]``: the map's blocked count lies in the ``fill`` range."""
    n_cells = int(np.prod(occupancy.shape[1:]))
    kmin, kmax = count_range("fill", fill, n_cells)
    count = jnp.sum(occupancy.reshape(occupancy.shape[0], -1), axis=1, dtype=jnp.int32)
    return (count >= kmin) & (count <= kmax)


register_family("block", block_maps, accept=_fill_accept, doc="random axis-aligned blocks reaching a fill rate")
