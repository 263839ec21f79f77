"""Move legality under a :class:`pbjax.moves.MovementModel` (DESIGN.md §3), in the forms the
kernels need: one mask per move, packed bits, or a check of given steps.

A move ``c -> c + m`` is legal when both end cells are free and, without corner cutting,
every cell of the move's sub-box is free; outside the map counts as blocked. Legality is
symmetric (``c -> c + m`` is legal exactly when ``c + m -> c`` is), so a move's incoming
legality at ``c`` is the outgoing legality of ``-m`` there.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from pbjax.grid.cells import check_occupancy, shift
from pbjax.moves import MOVINGAI, MovementModel, sweep_offsets

__all__ = ["move_masks", "pack_bits", "outgoing_move_bits", "incoming_move_bits", "legal_moves", "step_ok", "MAX_NONZERO"]

# the most non-zero components a move may have, per connectivity
MAX_NONZERO = {4: 1, 8: 2, 6: 1, 18: 2, 26: 3}


def move_masks(free: jax.Array, offsets, corner_cutting: bool, *, axis: int = 0) -> list:
    """``[bool[...]]``, one per offset: whether the move ``c -> c + offset`` is legal at each cell.

    Args:
      free: True = free; the spatial axes are ``axis ..`` (see :func:`pbjax.grid.cells.shift`),
        other axes are carried along.
      offsets: ``int[K, nd]`` static move offsets.
      corner_cutting: when False every cell of the move's sub-box must be free.
    """
    out = []
    for m in np.asarray(offsets):
        cells = [m] if corner_cutting else list(sweep_offsets(m))
        ok = free
        for c in cells:
            ok = ok & shift(free, c, False, axis=axis)
        out.append(ok)
    return out


def pack_bits(masks: list, dtype=None) -> jax.Array:
    """Bit ``k`` set where ``masks[k]`` is True: ``uint8`` for up to 8 masks, else ``uint32``."""
    if dtype is None:
        dtype = jnp.uint8 if len(masks) <= 8 else jnp.uint32
    if len(masks) > 8 * jnp.dtype(dtype).itemsize:
        raise ValueError(f"pack_bits: {len(masks)} masks do not fit {jnp.dtype(dtype).name}")
    bits = jnp.zeros(masks[0].shape, dtype)
    for k, m in enumerate(masks):
        bits = bits | (m.astype(dtype) << k)
    return bits


def outgoing_move_bits(free: jax.Array, mv: np.ndarray, corner_cutting: bool, *, axis: int = 0, dtype=None) -> jax.Array:
    """Bit ``k`` of cell ``c`` is set when the move ``c -> c + mv[k]`` is legal (0 on blocked cells)."""
    return pack_bits(move_masks(free, mv, corner_cutting, axis=axis), dtype)


def incoming_move_bits(free: jax.Array, mv: np.ndarray, corner_cutting: bool, *, axis: int = 0, dtype=None) -> jax.Array:
    """Bit ``k`` of cell ``c`` is set when the move ``c - mv[k] -> c`` is legal."""
    return pack_bits(move_masks(free, -np.asarray(mv), corner_cutting, axis=axis), dtype)


def legal_moves(occupancy, *, movement: MovementModel = MOVINGAI) -> jax.Array:
    """Legality of every move at every cell of a batch of maps.

    Args:
      occupancy: ``bool[B, *S]``; True = blocked.
      movement: the movement model.

    Returns:
      ``bool[B, *S, K]``, False at blocked cells; move ``k`` is ``movement.moves(nd)[k]``.
    """
    occ = check_occupancy(occupancy)
    nd = occ.ndim - 1
    return jnp.stack(move_masks(~occ, movement.moves(nd), movement.corner_cutting, axis=1), axis=-1)


def step_ok(d: jax.Array, blocked_box: jax.Array, movement: MovementModel) -> jax.Array:
    """Whether given steps are legal, from the blocked flags of their sub-box corners.

    Args:
      d: ``int[..., nd]`` steps (``b - a``); a zero step is a legal no-op.
      blocked_box: ``bool[..., 2**nd]`` blocked flags of the cells ``a + mask * d`` for every
        0/1 ``mask`` in ``itertools.product((0, 1), repeat=nd)`` order (first = ``a``, last =
        ``b``); outside the map must read as blocked.
      movement: the movement model, with a concrete connectivity (:meth:`MovementModel.resolve`).
    """
    moving = jnp.any(d != 0, axis=-1)
    unit = jnp.all(jnp.abs(d) <= 1, axis=-1) & (jnp.sum(jnp.abs(d), axis=-1) <= MAX_NONZERO[movement.connectivity])
    swept = (blocked_box[..., 0] | blocked_box[..., -1]) if movement.corner_cutting else jnp.any(blocked_box, axis=-1)
    return ~moving | (unit & ~swept)
