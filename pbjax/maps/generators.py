"""Batched map generators (2D and 3D) with connected start/goal sampling.

Every family is a pure JAX function ``(key, n, shape, **options) -> bool[n, *shape]``
(True = blocked) registered in a small table; :func:`generate` turns one into a batch of
:class:`pbjax.Problems` in a single compiled call per (family, batch size, shape, options):

- ``uniform``: a uniformly random set of exactly ``round(rate * N)`` blocked cells, the rate
  uniform in ``fill`` per map.
- ``block``: a random number of axis-aligned blocks (boxes in 3D) whose union reaches a
  fill rate in ``fill``.
- ``house``: a recursive (guillotine) partition into rooms by one-cell walls with door gaps.

Start and goal are drawn by :func:`pbjax.maps.sampling.sample_start_goal`: free, distinct,
connected under the movement model and at least ``min_distance`` apart. A map without a valid
pair gets new starts and then a new map inside the kernel (``max_attempts`` draws in all);
:func:`generate` raises if some map still has none. ``allow_unsolvable=True`` drops the
connectivity requirement (for failure tests).

Example:
  >>> import jax, pbjax.maps as maps
  >>> p = maps.generate("house", jax.random.key(0), 100)             # 100 problems, 64x64
  >>> p3 = maps.generate("block", jax.random.key(1), 10, shape=(16, 16, 16))
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import string
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.maps.connectivity import connected, reachable
from pbjax.maps.pointcloud import to_point_cloud
from pbjax.maps.sampling import sample_start_goal
from pbjax.moves import check_connectivity
from pbjax.types import Problems, make_problems, validate_problems

__all__ = [
    "MapFamily",
    "generate",
    "generator_names",
    "register_family",
    "get_family",
    "map_batch",
    "uniform_maps",
    "block_maps",
    "house_maps",
    "modify",
    "to_point_cloud",
    "reachable",
    "connected",
    "sample_start_goal",
]

DEFAULT_SHAPE = (64, 64)


# ---------------------------------------------------------------------------- argument checks


def _check_shape(shape) -> tuple:
    try:
        s = tuple(int(x) for x in shape)
    except TypeError:
        raise ValueError(f"shape: expected a tuple of 2 or 3 positive ints, got {shape!r}") from None
    if len(s) not in (2, 3) or min(s) < 1:
        raise ValueError(f"shape: expected a tuple of 2 or 3 positive ints, got {shape!r}")
    return s


def _check_key(key) -> None:
    """Accepts one typed key (``jax.random.key``) or one legacy ``uint32[2]`` key."""
    dtype = getattr(key, "dtype", None)
    if dtype is not None and jnp.issubdtype(dtype, jax.dtypes.prng_key):
        if key.ndim == 0:
            return
    elif dtype is not None and key.shape == (2,) and np.dtype(dtype) == np.uint32:
        return
    raise TypeError(f"key: expected one PRNG key such as jax.random.key(0), got {type(key).__name__} {getattr(key, 'shape', '')}")


def _check_range(name: str, value, *, lo: float | None = None, hi: float | None = None, integer=False) -> tuple:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a (low, high) pair, got {value!r}") from None
    if integer and (int(a) != a or int(b) != b):
        raise ValueError(f"{name}: expected integers, got {value!r}")
    if a > b or (lo is not None and a < lo) or (hi is not None and b > hi):
        raise ValueError(f"{name}: expected low <= high within [{lo}, {hi}], got {value!r}")
    return (int(a), int(b)) if integer else (float(a), float(b))


def _count_range(name: str, fill, n_cells: int) -> tuple[int, int]:
    """Blocked-cell counts allowed by a fill-rate range on ``n_cells`` cells."""
    lo, hi = _check_range(name, fill, lo=0.0, hi=1.0)
    kmin, kmax = math.ceil(lo * n_cells - 1e-9), math.floor(hi * n_cells + 1e-9)
    if kmin > kmax:
        raise ValueError(f"{name}: the range {fill!r} holds no whole number of blocked cells on {n_cells} cells")
    return kmin, kmax


# ---------------------------------------------------------------------------- uniform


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
    shape = _check_shape(shape)
    n_cells = int(np.prod(shape))
    kmin, kmax = _count_range("fill", fill, n_cells)
    fill = _check_range("fill", fill, lo=0.0, hi=1.0)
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


# ---------------------------------------------------------------------------- block

_LETTERS = string.ascii_lowercase


def _axis_masks(lo: jax.Array, hi: jax.Array, shape: tuple) -> list:
    """1D masks ``lo[..., a] <= x <= hi[..., a]`` per axis, each ``bool[..., S_a]``."""
    return [(jnp.arange(s) >= lo[..., a, None]) & (jnp.arange(s) <= hi[..., a, None]) for a, s in enumerate(shape)]


def _outer(masks: list) -> jax.Array:
    """Outer AND of per-axis masks ``[S_0], [S_1], ...`` -> ``bool[*S]``."""
    out = masks[0]
    for m in masks[1:]:
        out = out[..., None] & m.reshape((1,) * (out.ndim) + m.shape)
    return out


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
    spec = ",".join([_LETTERS[:nd]] + [f"k{c}" for c in _LETTERS[:nd]]) + "->k"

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
        masks = _axis_masks(pos, pos + sides - 1, shape)  # each [K, S_a]
        overlap = jnp.einsum(spec, occ.astype(jnp.float32), *[m.astype(jnp.float32) for m in masks])
        result = count + jnp.prod(sides, axis=1) - jnp.round(overlap).astype(jnp.int32)
        in_range = (result >= kmin) & (result <= kmax)
        # the last block must land in range; every block prefers the count nearest the plan
        err = jnp.abs(result - (count + jnp.round(area).astype(jnp.int32))).astype(jnp.float32)
        err = err + jnp.where((i == nb - 1) & ~in_range, 1e9, 0.0)
        best = jnp.argmin(err)
        box = _outer([m[best] for m in masks])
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
    ``block`` family's acceptance test makes :func:`generate` redraw the rare miss.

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
    shape = _check_shape(shape)
    blocks = _check_range("blocks", blocks, lo=1, integer=True)
    n_cells = int(np.prod(shape))
    kmin, kmax = _count_range("fill", fill, n_cells)
    fill = _check_range("fill", fill, lo=0.0, hi=1.0)
    one = functools.partial(
        _block_one, shape=shape, blocks=blocks, fill=fill, kmin=kmin, kmax=kmax, candidates=int(candidates)
    )
    return jax.vmap(one)(jax.random.split(key, n))


def _fill_accept(occupancy: jax.Array, *, fill=(0.1, 0.3), **_) -> jax.Array:
    n_cells = int(np.prod(occupancy.shape[1:]))
    kmin, kmax = _count_range("fill", fill, n_cells)
    count = jnp.sum(occupancy.reshape(occupancy.shape[0], -1), axis=1, dtype=jnp.int32)
    return (count >= kmin) & (count <= kmax)


# ---------------------------------------------------------------------------- house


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
    w_masks = _axis_masks(walls["lo"], walls["hi"], shape)
    d_masks = _axis_masks(walls["dlo"], walls["dhi"], shape)
    terms = [jnp.concatenate([w, d], axis=0).astype(jnp.float32) for w, d in zip(w_masks, d_masks)]
    sign = jnp.concatenate([jnp.ones((n_walls,)), -jnp.ones((n_walls,))]).astype(jnp.float32)
    spec = "w," + ",".join(f"w{c}" for c in _LETTERS[:nd]) + "->" + _LETTERS[:nd]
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
    shape = _check_shape(shape)
    min_room = _check_range("min_room", min_room, lo=1)
    max_room = _check_range("max_room", max_room, lo=1)
    door = _check_range("door", door, lo=1)
    if not 0.0 <= float(split_prob) <= 1.0:
        raise ValueError(f"split_prob: expected a probability in [0, 1], got {split_prob!r}")
    sz = _house_sizes(shape, min_room, max_room, door)
    one = functools.partial(
        _house_one, shape=shape, min_room=sz["min_room"], max_room=sz["max_room"], door=sz["door"],
        split_prob=float(split_prob), rooms=sz["rooms"],
    )
    return jax.vmap(one)(jax.random.split(key, n))


# ---------------------------------------------------------------------------- registry


@dataclasses.dataclass(frozen=True, eq=False)
class MapFamily:
    """A registered map family.

    Attributes:
      name: registry name (also stored in ``Problems.families``).
      maps: ``(key, n, shape, **options) -> bool[n, *shape]``, traceable.
      accept: optional ``(occupancy, **options) -> bool[B]``; maps it rejects are redrawn.
      doc: one-line description.
    """

    name: str
    maps: Callable[..., jax.Array]
    accept: Optional[Callable[..., jax.Array]] = None
    doc: str = ""


_FAMILIES: dict[str, MapFamily] = {}


def register_family(name: str, maps: Callable[..., jax.Array], *, accept=None, doc: str = "", overwrite=False) -> MapFamily:
    """Registers a map family under ``name`` (one call per family, no central switch).

    Args:
      name: registry name.
      maps: ``(key, n, shape, **options) -> bool[n, *shape]`` (True = blocked), traceable.
      accept: optional per-map acceptance test ``(occupancy, **options) -> bool[B]``.
      doc: one-line description.
      overwrite: allow replacing an existing family.
    """
    if not overwrite and name in _FAMILIES:
        raise ValueError(f"family: {name!r} is already registered (pass overwrite=True to replace it)")
    fam = MapFamily(name=name, maps=maps, accept=accept, doc=doc)
    _FAMILIES[name] = fam
    return fam


def generator_names() -> list[str]:
    """Names of the registered map families, sorted."""
    return sorted(_FAMILIES)


def get_family(name: str) -> MapFamily:
    """The registered family ``name``; unknown names raise listing the valid ones."""
    try:
        return _FAMILIES[name]
    except (KeyError, TypeError):
        raise ValueError(f"family: unknown map family {name!r}; valid: {', '.join(generator_names())}") from None


register_family("uniform", uniform_maps, doc="uniform random fill, fill rate uniform in a range")
register_family("block", block_maps, accept=_fill_accept, doc="random axis-aligned blocks reaching a fill rate")
register_family("house", house_maps, doc="recursive room partition with doors")


def _check_options(fam: MapFamily, options: dict) -> None:
    """Unknown option names raise listing the family's options (when its signature tells)."""
    try:
        params = inspect.signature(fam.maps).parameters
    except (TypeError, ValueError):
        return
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    valid = [k for k in params if k not in ("key", "n", "shape")]
    for k in options:
        if k not in valid:
            raise ValueError(f"{k}: not an option of map family {fam.name!r}; valid: {', '.join(valid) or 'none'}")


def _hashable(v):
    if isinstance(v, (list, tuple)):
        return tuple(_hashable(x) for x in v)
    return v


def map_batch(family: str, key: jax.Array, n: int, *, shape: tuple = DEFAULT_SHAPE, **options) -> jax.Array:
    """Maps only (no start/goal): ``bool[n, *shape]`` from the registered ``family``."""
    fam = get_family(family)
    _check_options(fam, options)
    return fam.maps(key, int(n), _check_shape(shape), **{k: _hashable(v) for k, v in options.items()})


@functools.lru_cache(maxsize=128)
def _kernel(fam: MapFamily, n: int, shape: tuple, conn: int, corner_cutting: bool, allow_unsolvable: bool,
            options: tuple):
    """The compiled generator: one ``lax.while_loop`` of attempts over the whole batch.

    Attempt ``i`` redraws the start/goal pair of every map still without one; the map itself
    is redrawn at attempts ``0, redraw_every, 2 redraw_every, ...`` (a start in a tiny pocket
    is usually fixed by a new start, a map without any valid pair needs a new map) and
    whenever the family's acceptance test rejected it. The family's map function is traced
    once, under a batch-level ``lax.cond`` that skips it when no map needs redrawing.
    ``min_distance``, ``max_attempts`` and ``redraw_every`` are traced: changing them does not
    recompile.
    """
    opts = dict(options)
    nd = len(shape)

    def accept(occ):
        if fam.accept is None:
            return jnp.ones((n,), jnp.bool_)
        return fam.accept(occ, **opts)

    def kernel(key, min_distance, max_attempts, redraw_every):
        def cond(c):
            i, *_, ok, _ = c
            return (i < max_attempts) & ~jnp.all(ok)

        def body(c):
            i, occ, start, goal, ok, acc = c
            k_map, k_pair = jax.random.split(jax.random.fold_in(key, i))
            new_map = ~ok & (~acc | (i % redraw_every == 0))

            def redraw(args):
                occ, acc = args
                occ2 = fam.maps(k_map, n, shape, **opts)
                sel = new_map.reshape((n,) + (1,) * nd)
                return jnp.where(sel, occ2, occ), jnp.where(new_map, accept(occ2), acc)

            occ, acc = lax.cond(jnp.any(new_map), redraw, lambda a: a, (occ, acc))
            todo = ~ok & acc
            s2, g2, ok2 = sample_start_goal(
                k_pair, occ, connectivity=conn, corner_cutting=corner_cutting, min_distance=min_distance,
                allow_unsolvable=allow_unsolvable, active=todo,
            )
            take = (todo & ok2)[:, None]
            return i + 1, occ, jnp.where(take, s2, start), jnp.where(take, g2, goal), ok | (todo & ok2), acc

        zeros = jnp.zeros((n, nd), jnp.int32)
        init = (jnp.array(0, jnp.int32), jnp.zeros((n,) + shape, jnp.bool_), zeros, zeros,
                jnp.zeros((n,), jnp.bool_), jnp.zeros((n,), jnp.bool_))
        _, occ, start, goal, ok, _ = lax.while_loop(cond, body, init)
        return occ, start, goal, ok

    return jax.jit(kernel)


def generate(
    family: str,
    key: jax.Array,
    n: int,
    *,
    shape: tuple = DEFAULT_SHAPE,
    connectivity: int | None = None,
    corner_cutting: bool = False,
    min_distance: float = 0.0,
    allow_unsolvable: bool = False,
    max_attempts: int = 12,
    redraw_every: int = 3,
    **family_options: Any,
) -> Problems:
    """Generates ``n`` problems of a map family in one compiled call.

    Args:
      family: a name from :func:`generator_names`.
      key: PRNG key.
      n: batch size ``B``.
      shape: spatial shape, ``(H, W)`` or ``(D, H, W)``.
      connectivity, corner_cutting: movement model the start/goal pair must be connected under.
      min_distance: minimum start-goal Euclidean distance in cells.
      allow_unsolvable: draw start and goal among all free cells, connected or not (for
        failure tests).
      max_attempts: start/goal draws allowed inside the kernel per map.
      redraw_every: a map still without a valid pair is itself redrawn every this many
        attempts (default 3: two more starts on the same map, then a new map).
      **family_options: the family's options (e.g. ``fill=(0.1, 0.3)``, ``blocks=(1, 6)``).

    Returns:
      :class:`pbjax.Problems` with ``families=(family,)``.

    Raises:
      ValueError: unknown family or bad argument; or some map still had no valid start/goal
        pair after ``max_attempts`` draws.
    """
    fam = get_family(family)
    _check_key(key)
    n = int(n)
    if n < 1:
        raise ValueError(f"n: expected a positive batch size, got {n}")
    shape = _check_shape(shape)
    conn = check_connectivity(len(shape), connectivity)
    if not (min_distance >= 0):
        raise ValueError(f"min_distance: expected >= 0, got {min_distance!r}")
    if int(max_attempts) < 1:
        raise ValueError(f"max_attempts: expected >= 1, got {max_attempts!r}")
    if int(redraw_every) < 1:
        raise ValueError(f"redraw_every: expected >= 1, got {redraw_every!r}")
    _check_options(fam, family_options)
    options = tuple(sorted((k, _hashable(v)) for k, v in family_options.items()))
    kernel = _kernel(fam, n, shape, conn, bool(corner_cutting), bool(allow_unsolvable), options)
    occ, start, goal, ok = kernel(key, jnp.float32(min_distance), jnp.int32(max_attempts), jnp.int32(redraw_every))
    ok = np.asarray(ok)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        raise ValueError(
            f"generate({family!r}): {bad.size} of {n} maps (first: {bad[:5].tolist()}) had no valid start/goal pair "
            f"after {max_attempts} attempts (shape {shape}, min_distance {min_distance}, options {dict(options)}); "
            "lower the fill rate or min_distance, raise max_attempts, or pass allow_unsolvable=True"
        )
    return make_problems(occ, start, goal, family_id=jnp.zeros((n,), jnp.int32), families=(family,))


# ---------------------------------------------------------------------------- modification hook


def modify(
    problems: Problems,
    fn: Callable,
    *,
    key: jax.Array | None = None,
    check_connected: bool = True,
    connectivity: int | None = None,
    corner_cutting: bool = False,
) -> Problems:
    """Applies a per-problem function to a batch and re-validates the result.

    ``fn(occupancy, start, goal) -> (occupancy, start, goal)`` (or ``fn(key, occupancy, start,
    goal)`` when ``key`` is given, with one subkey per problem) sees one problem
    (``bool[*S]``, ``int32[nd]``, ``int32[nd]``) and is ``vmap``-ed over the batch: move the
    agent or goal, open doors, add obstacles, ...

    Args:
      problems: the batch.
      fn: the per-problem modification (traceable, shape-preserving).
      key: optional PRNG key for a random modification.
      check_connected: also require every start/goal pair to stay connected.
      connectivity, corner_cutting: movement model of that check.

    Returns:
      A new :class:`Problems` (``optimal`` reset to NaN where anything changed).

    Raises:
      ValueError: a start/goal on a blocked or outside cell, a changed shape or dtype, or
        (with ``check_connected``) a disconnected pair, naming the problem indices.
    """
    b = problems.batch_size
    if key is None:
        occ, start, goal = jax.vmap(fn)(problems.occupancy, problems.start, problems.goal)
    else:
        occ, start, goal = jax.vmap(fn)(jax.random.split(key, b), problems.occupancy, problems.start, problems.goal)
    occ, start, goal = jnp.asarray(occ), jnp.asarray(start), jnp.asarray(goal)
    if occ.shape != problems.occupancy.shape or occ.dtype != jnp.bool_:
        raise ValueError(f"fn: must return occupancy bool{list(problems.occupancy.shape[1:])}, got {occ.dtype}{list(occ.shape[1:])}")
    changed = (
        jnp.any((occ != problems.occupancy).reshape(b, -1), axis=1)
        | jnp.any(start != problems.start, axis=1)
        | jnp.any(goal != problems.goal, axis=1)
    )
    optimal = jnp.where(changed, jnp.nan, problems.optimal)
    out = problems.replace_arrays(occupancy=occ, start=start.astype(jnp.int32), goal=goal.astype(jnp.int32), optimal=optimal)
    validate_problems(out, check_free=True)
    if check_connected:
        ok = np.asarray(connected(out.occupancy, out.start, out.goal, connectivity=connectivity, corner_cutting=corner_cutting))
        if not ok.all():
            bad = np.flatnonzero(~ok)
            raise ValueError(
                f"modify: start and goal are no longer connected in {bad.size} problems (first: {bad[:5].tolist()}); "
                "pass check_connected=False to allow unsolvable problems"
            )
    return out
