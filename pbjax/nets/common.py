"""Helpers shared by the grid networks."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pbjax.grid.cells import neighbours

__all__ = ["grid_inputs", "take_goal_step", "shifted_taps", "GOAL_LOGIT"]

# the logit a legal move into the goal gets under ``goal_step`` (about; a GPPN value head's
# goal cost to go is its negative): above any score a network gives
GOAL_LOGIT = 1e6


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


def take_goal_step(logits: jax.Array, goal: jax.Array, moves) -> jax.Array:
    """``logits`` with every move into the goal raised to :data:`GOAL_LOGIT`.

    Under the movement model a legal move into the goal is always optimal (no path between
    two cells is shorter than the straight segment), so a policy loses nothing by taking
    it; the legal-move mask, applied after, drops the illegal ones. Without it, a GPPN's
    learned cost to go may put the goal above its neighbours, and where a single legal
    move enters the goal every path may end in a loop beside it.

    Args:
      logits: ``float[..., B, H, W, K]`` over ``moves`` (leading axes: deep-supervision steps).
      goal: ``int[B, 2]``.
    """
    b, hh, ww = logits.shape[-4:-1]
    at_goal = jnp.zeros((b, hh, ww), bool).at[jnp.arange(b), goal[:, 0], goal[:, 1]].set(True)
    return jnp.where(neighbours(at_goal, moves, False), jnp.asarray(GOAL_LOGIT, logits.dtype), logits)


def shifted_taps(a: jax.Array, kernel: int) -> list[jax.Array]:
    """The ``kernel**2`` windows a SAME cross-correlation reads, zeros off the map.

    Args:
      a: ``float[..., H, W]``.
      kernel: odd window side ``F``.

    Returns:
      ``kernel**2`` arrays shaped like ``a``, in row-major tap order ``(dy, dx)``: entry
      ``dy * F + dx`` holds ``a[..., y + dy - F // 2, x + dx - F // 2]`` at ``(y, x)``, so a
      SAME correlation with weights ``w[F, F]`` is ``sum_t w.ravel()[t] * taps[t]``. As plain
      slices they fuse into whatever reads them.
    """
    p = kernel // 2
    hh, ww = a.shape[-2:]
    ap = jnp.pad(a, [(0, 0)] * (a.ndim - 2) + [(p, p), (p, p)])
    return [ap[..., dy : dy + hh, dx : dx + ww] for dy in range(kernel) for dx in range(kernel)]
