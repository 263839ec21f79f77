"""Reachability under the movement model, computed in JAX on bit-packed grids.

The reachable set of a seed is grown by dilation until it stops changing (one
``lax.while_loop`` for the whole batch). Grids are bit-packed along the last axis into
``uint32`` words, so one dilation step of a 64x64 map touches 128 words.

Movement-model equivalences used (DESIGN.md §3):

- No corner cutting (the default): a diagonal move is legal only if every cell of its
  sub-box is free, so it can be replaced by axis-aligned moves through that box. The
  reachable set is therefore the axis-connected (4 in 2D, 6 in 3D) set, for every
  connectivity (8/4 in 2D; 26/18/6 in 3D).
- ``corner_cutting=True``: only the target must be free, so reachability is plain
  labelling with the move set (full box for 8/26, box minus corners for 18).
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.moves import MovementModel, as_movement

__all__ = ["pack_bits", "unpack_bits", "reachable", "connected"]

_WORD = 32


def pack_bits(mask: jax.Array) -> jax.Array:
    """Packs the last axis of a boolean array into ``uint32`` words.

    Args:
      mask: ``bool[..., W]``.

    Returns:
      ``uint32[..., ceil(W / 32)]``; bit ``j`` of word ``k`` is element ``32 k + j``; the
      padding bits past ``W`` are 0.
    """
    w = mask.shape[-1]
    nw = -(-w // _WORD)
    m = jnp.pad(mask, [(0, 0)] * (mask.ndim - 1) + [(0, nw * _WORD - w)])
    m = m.reshape(m.shape[:-1] + (nw, _WORD)).astype(jnp.uint32)
    return jnp.sum(m << jnp.arange(_WORD, dtype=jnp.uint32), axis=-1, dtype=jnp.uint32)


def unpack_bits(words: jax.Array, width: int) -> jax.Array:
    """Inverse of :func:`pack_bits`: ``uint32[..., NW]`` -> ``bool[..., width]``."""
    bits = (words[..., None] >> jnp.arange(_WORD, dtype=jnp.uint32)) & jnp.uint32(1)
    return bits.reshape(words.shape[:-1] + (-1,))[..., :width].astype(jnp.bool_)


def _shift_axis(w: jax.Array, axis: int, d: int) -> jax.Array:
    """``out[x] = w[x - d]`` along an unpacked ``axis`` (zeros shifted in), d in {-1, 1}."""
    n = w.shape[axis]
    zero = jnp.zeros_like(lax.slice_in_dim(w, 0, 1, axis=axis))
    if d > 0:
        return jnp.concatenate([zero, lax.slice_in_dim(w, 0, n - 1, axis=axis)], axis)
    return jnp.concatenate([lax.slice_in_dim(w, 1, n, axis=axis), zero], axis)


def _shift_bits(w: jax.Array, d: int) -> jax.Array:
    """``out[c] = bit[c - d]`` along the packed last axis, carrying across words."""
    zero = jnp.zeros_like(w[..., :1])
    if d > 0:
        prev = jnp.concatenate([zero, w[..., :-1]], -1)
        return (w << 1) | (prev >> (_WORD - 1))
    nxt = jnp.concatenate([w[..., 1:], zero], -1)
    return (w >> 1) | (nxt << (_WORD - 1))


def _shift(w: jax.Array, offset) -> jax.Array:
    """Shifts a packed ``uint32[B, *S[:-1], NW]`` grid by a cell offset (entries -1/0/1)."""
    nd = len(offset)
    for ax, d in enumerate(offset):
        if d == 0:
            continue
        w = _shift_bits(w, d) if ax == nd - 1 else _shift_axis(w, ax + 1, d)
    return w


def _dilate_fn(nd: int, movement: MovementModel):
    """One reachability step ``R -> (R dilated by the move set) & free`` on packed grids."""
    connectivity = movement.connectivity_for(nd)
    if not movement.corner_cutting or connectivity in (4, 6):

        def step(r, free):  # axis-connected: equivalent for every no-corner-cutting model
            out = r
            for ax in range(nd):
                for d in (-1, 1):
                    off = [0] * nd
                    off[ax] = d
                    out = out | _shift(r, off)
            return out & free

        return step
    if connectivity in (8, 26):

        def step(r, free):  # full 3^nd box, separable
            for ax in range(nd):
                off_p, off_m = [0] * nd, [0] * nd
                off_p[ax], off_m[ax] = 1, -1
                r = r | _shift(r, off_p) | _shift(r, off_m)
            return r & free

        return step
    offsets = [o for o in itertools.product((-1, 0, 1), repeat=nd) if 0 < sum(map(abs, o)) <= 2]

    def step(r, free):  # 18-connected with corner cutting
        out = r
        for o in offsets:
            out = out | _shift(r, o)
        return out & free

    return step


def reachable(
    occupancy: jax.Array,
    seeds: jax.Array,
    *,
    movement: MovementModel | None = None,
    max_steps: int | None = None,
) -> jax.Array:
    """Cells reachable from any seed cell under the movement model, for a whole batch.

    Args:
      occupancy: ``bool[B, *S]``; True = blocked. Outside the array is blocked.
      seeds: ``bool[B, *S]`` start set; blocked seeds are dropped.
      movement: the movement model (None = MovingAI); its ``unit_cost`` plays no part.
      max_steps: cap on dilation steps (default: the number of cells, which always suffices).

    Returns:
      ``bool[B, *S]`` reachable cells (seeds included).
    """
    if occupancy.ndim not in (3, 4):
        raise ValueError(f"occupancy: expected bool[B, H, W] or bool[B, D, H, W], got shape {occupancy.shape}")
    if seeds.shape != occupancy.shape:
        raise ValueError(f"seeds: expected shape {occupancy.shape} like occupancy, got {seeds.shape}")
    nd = occupancy.ndim - 1
    step = _dilate_fn(nd, as_movement(movement))
    width = occupancy.shape[-1]
    cap = int(np.prod(occupancy.shape[1:])) if max_steps is None else int(max_steps)
    free = pack_bits(~occupancy)
    r0 = pack_bits(seeds) & free

    def cond(c):
        _, changed, i = c
        return changed & (i < cap)

    def body(c):
        r, _, i = c
        r_new = step(r, free)
        return r_new, jnp.any(r_new != r), i + 1

    r, _, _ = lax.while_loop(cond, body, (r0, jnp.array(True), jnp.array(0, jnp.int32)))
    return unpack_bits(r, width)


def connected(
    occupancy: jax.Array,
    a: jax.Array,
    b: jax.Array,
    *,
    movement: MovementModel | None = None,
) -> jax.Array:
    """Whether cell ``b`` is reachable from cell ``a`` (both free), per problem.

    Args:
      occupancy: ``bool[B, *S]``; True = blocked.
      a, b: ``int[B, nd]`` cells (out-of-range cells count as blocked).
      movement: the movement model (None = MovingAI).

    Returns:
      ``bool[B]``.
    """
    shape = occupancy.shape[1:]
    nd = len(shape)
    bidx = jnp.arange(occupancy.shape[0])

    def one_hot(c):
        inside = jnp.all((c >= 0) & (c < jnp.asarray(shape)), axis=1)
        cc = jnp.clip(c, 0, jnp.asarray(shape) - 1)
        m = jnp.zeros(occupancy.shape, jnp.bool_)
        return m.at[(bidx,) + tuple(cc[:, i] for i in range(nd))].set(inside), inside, cc

    seeds, _, _ = one_hot(jnp.asarray(a, jnp.int32))
    _, inside_b, cb = one_hot(jnp.asarray(b, jnp.int32))
    r = reachable(occupancy, seeds, movement=movement)
    return inside_b & r[(bidx,) + tuple(cb[:, i] for i in range(nd))]
