"""The ``house`` map family: rooms from a recursive (guillotine) partition by one-cell walls with
door gaps; every room is reachable from every other."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.maps._boxes import LETTERS, axis_masks
from pbjax.maps._checks import DEFAULT_SHAPE, check_range, check_shape
from pbjax.maps.family import register_family

__all__ = ["house_maps"]


def _house_sizes(shape: tuple, min_room: tuple, max_room: tuple, door: tuple) -> dict:
    """Scales the 64x64 room/door size ranges to ``shape`` and bounds the number of rooms."""
    scale = min(shape) / 64.0
    m_lo = max(2, int(round(min_room[0] * scale)))
    m_hi = max(m_lo, int(round(min_room[1] * scale)))
    d_lo = max(1, int(round(door[0] * scale)))
    d_hi = max(d_lo, int(round(door[1] * scale)))
    # leaves are >= m_lo wide on every axis with one-cell walls between (guillotine bound)
    rooms = int(np.prod([max(1, (s + 1) // (m_lo + 1)) for s in shape]))
    return dict(
        scale=scale, min_room=(m_lo, m_hi), max_room=(max_room[0] * scale, max_room[1] * scale), door=(d_lo, d_hi),
        rooms=rooms,
    )


def _house_one(key, shape: tuple, min_room: tuple, max_room: tuple, door: tuple, split_prob: float, rooms: int):
    """One house map: split rooms (guillotine) with walls on even and doors on odd coordinates.

    Walls lie on even coordinates of their axis and door cells on odd coordinates of every
    other axis, so no later wall can cover a door cell or the cells on either side of it: each
    split keeps the two halves connected, hence every room is reachable.
    """
    nd = len(shape)
    size = jnp.asarray(shape, jnp.int32)
    n_walls = max(rooms - 1, 1)
    # all randomness in one draw (few PRNG calls keep the compile short): row t feeds step t
    # (room, split?, coordinate, door width, axis tie-break [nd], door position [nd]); the
    # last row the room-size draws
    u = jax.random.uniform(key, (rooms, 4 + 2 * nd))
    m = min_room[0] + jnp.floor(u[-1, 0] * (min_room[1] - min_room[0] + 1)).astype(jnp.int32)
    big = jnp.round(max_room[0] + u[-1, 1] * (max_room[1] - max_room[0])).astype(jnp.int32)
    big = jnp.maximum(big, 2 * m + 1)  # any room longer than this can be split
    lo0 = jnp.zeros((rooms, nd), jnp.int32)
    hi0 = jnp.zeros((rooms, nd), jnp.int32).at[0].set(size - 1)
    valid0 = jnp.zeros((rooms,), jnp.bool_).at[0].set(True)
    walls0 = dict(
        lo=jnp.zeros((n_walls, nd), jnp.int32), hi=jnp.full((n_walls, nd), -1, jnp.int32),
        dlo=jnp.zeros((n_walls, nd), jnp.int32), dhi=jnp.full((n_walls, nd), -1, jnp.int32),
    )

    def body(t, state):
        lo, hi, valid, count, walls = state
        ut = u[t]
        ext = hi - lo + 1
        c_min, c_max = lo + m, hi - m
        first_even = c_min + (c_min & 1)
        n_even = jnp.where(c_max >= first_even, (c_max - first_even) // 2 + 1, 0)
        feasible = (n_even > 0) & valid[:, None]  # [R, nd]
        must = jnp.any(feasible & (ext > big), axis=1)
        optional = jnp.any(feasible, axis=1)
        any_must = jnp.any(must)
        pool = jnp.where(any_must, must, optional)
        rank = jnp.cumsum(pool.astype(jnp.int32))  # room = the j-th room of the pool
        j = jnp.floor(ut[0] * rank[-1]).astype(jnp.int32)
        room = jnp.argmax(pool & (rank > j))
        do = (any_must | (jnp.any(optional) & (ut[1] < split_prob))) & (count < rooms)
        # split the room's longest feasible axis (ties at random) at a random even coordinate
        axis = jnp.argmax(jnp.where(feasible[room], ext[room] + ut[4: 4 + nd], -1.0))
        c = first_even[room, axis] + 2 * jnp.floor(ut[2] * n_even[room, axis]).astype(jnp.int32)
        rlo, rhi = lo[room], hi[room]
        # door: starts at a random odd coordinate on every other axis
        first_odd = rlo + 1 - (rlo & 1)
        n_odd = jnp.maximum((rhi - first_odd) // 2 + 1, 1)
        d0 = first_odd + 2 * jnp.floor(ut[4 + nd:] * n_odd).astype(jnp.int32)
        width = door[0] + jnp.floor(ut[3] * (door[1] - door[0] + 1)).astype(jnp.int32)
        on_axis = jnp.arange(nd) == axis
        w_lo, w_hi = jnp.where(on_axis, c, rlo), jnp.where(on_axis, c, rhi)
        d_lo, d_hi = jnp.where(on_axis, c, d0), jnp.where(on_axis, c, jnp.minimum(d0 + width - 1, rhi))
        slot = jnp.minimum(count, rooms - 1)
        wslot = jnp.minimum(count - 1, n_walls - 1)

        def upd(a, i, v):
            return a.at[i].set(jnp.where(do, v, a[i]))

        hi = upd(hi, room, jnp.where(on_axis, c - 1, rhi))
        lo = upd(lo, slot, jnp.where(on_axis, c + 1, rlo))
        hi = upd(hi, slot, rhi)
        valid = upd(valid, slot, True)
        walls = dict(
            lo=upd(walls["lo"], wslot, w_lo), hi=upd(walls["hi"], wslot, w_hi),
            dlo=upd(walls["dlo"], wslot, d_lo), dhi=upd(walls["dhi"], wslot, d_hi),
        )
        return lo, hi, valid, count + do.astype(jnp.int32), walls

    _, _, _, _, walls = lax.fori_loop(0, rooms - 1, body, (lo0, hi0, valid0, jnp.array(1, jnp.int32), walls0))
    # walls are disjoint and doors lie inside their wall: occupancy = sum(walls) - sum(doors)
    w_masks = axis_masks(walls["lo"], walls["hi"], shape)
    d_masks = axis_masks(walls["dlo"], walls["dhi"], shape)
    terms = [jnp.concatenate([w, d], axis=0).astype(jnp.float32) for w, d in zip(w_masks, d_masks)]
    sign = jnp.concatenate([jnp.ones((n_walls,)), -jnp.ones((n_walls,))]).astype(jnp.float32)
    spec = "w," + ",".join(f"w{c}" for c in LETTERS[:nd]) + "->" + LETTERS[:nd]
    return jnp.einsum(spec, sign, *terms) > 0.5


@functools.partial(jax.jit, static_argnames=("n", "shape", "min_room", "max_room", "door", "split_prob"))
def house_maps(
    key: jax.Array,
    n: int,
    shape: tuple = DEFAULT_SHAPE,
    *,
    min_room: tuple = (8, 15),
    max_room: tuple = (35, 45),
    door: tuple = (2, 4),
    split_prob: float = 0.3,
) -> jax.Array:
    """House maps: rooms from a recursive partition by one-cell walls with door gaps.

    Per map a minimum room size ``m`` and a maximum ``M`` are drawn from the ranges (given for
    64x64 and scaled by ``min(shape) / 64``; ``m >= 2``). Rooms longer than ``M`` on some axis
    are always split; otherwise a random splittable room is split with probability
    ``split_prob`` per step. A split puts a wall across the room's longest splittable axis,
    leaving both halves at least ``m`` wide, with a door of ``door`` cells (scaled, >= 1; a
    square hole in 3D). A fixed number of split steps (the most rooms that fit) runs in a
    ``lax.fori_loop``; every room is reachable from every other.

    Args:
      key: PRNG key.
      n: batch size ``B``.
      shape: spatial shape ``S``.
      min_room, max_room: ``(low, high)`` room-size ranges at 64x64.
      door: ``(low, high)`` door width at 64x64.
      split_prob: chance per step of an optional split of a room already below ``M``.

    Returns:
      ``bool[B, *S]``; True = blocked.
    """
    shape = check_shape(shape)
    min_room = check_range("min_room", min_room, lo=1)
    max_room = check_range("max_room", max_room, lo=1)
    door = check_range("door", door, lo=1)
    if not 0.0 <= float(split_prob) <= 1.0:
        raise ValueError(f"split_prob: expected a probability in [0, 1], got {split_prob!r}")
    sz = _house_sizes(shape, min_room, max_room, door)
    one = functools.partial(
        _house_one, shape=shape, min_room=sz["min_room"], max_room=sz["max_room"], door=sz["door"],
        split_prob=float(split_prob), rooms=sz["rooms"],
    )
    return jax.vmap(one)(jax.random.split(key, n))


register_family("house", house_maps, doc="recursive room partition with doors")
