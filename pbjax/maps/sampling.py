"""Start/goal sampling among free cells, connected under the movement model (JAX, batched)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from pbjax.maps.connectivity import reachable
from pbjax.moves import MovementModel

__all__ = ["sample_cells", "sample_start_goal"]


def sample_cells(key: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Draws one cell uniformly from each map's candidate set (exact, fixed cost).

    Two-level inverse-CDF sampling: the cells are cut into groups of ``G ~ sqrt(N)``; one
    uniform number picks the ``r``-th candidate, found by a cumulative sum over the group
    counts and then over the chosen group. Costs one reduction over ``[B, N]`` and no
    data-dependent branch.

    Args:
      key: PRNG key.
      mask: ``bool[B, N]`` candidate cells (flattened maps).

    Returns:
      ``(index int32[B], found bool[B])``; ``found`` is False where the mask is empty (the index
      is then meaningless).
    """
    return _sample_cells(jax.random.uniform(key, (mask.shape[0],)), mask)


def _sample_cells(u: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """:func:`sample_cells` given one uniform draw per map, ``u: float32[B]`` in [0, 1)."""
    b, n = mask.shape
    g = 1 << (((max(n, 2) - 1).bit_length() + 1) // 2)  # group size ~ sqrt(N), a power of 2
    n_groups = -(-n // g)
    m = jnp.pad(mask, ((0, 0), (0, n_groups * g - n))).reshape(b, n_groups, g)
    counts = jnp.sum(m, axis=2, dtype=jnp.int32)  # [B, n_groups]
    csum = jnp.cumsum(counts, axis=1)
    total = csum[:, -1]
    r = jnp.minimum(jnp.floor(u * total.astype(jnp.float32)).astype(jnp.int32), jnp.maximum(total - 1, 0))
    grp = jnp.argmax(csum > r[:, None], axis=1)  # group holding the r-th candidate
    before = jnp.take_along_axis(csum - counts, grp[:, None], axis=1)[:, 0]
    row = jnp.take_along_axis(m, grp[:, None, None], axis=1)[:, 0, :]  # [B, G]
    within = jnp.argmax(jnp.cumsum(row, axis=1, dtype=jnp.int32) > (r - before)[:, None], axis=1)
    return (grp * g + within).astype(jnp.int32), total > 0


def _unravel(idx: jax.Array, shape) -> jax.Array:
    return jnp.stack(jnp.unravel_index(idx, shape), axis=-1).astype(jnp.int32)


def sample_start_goal(
    key: jax.Array,
    occupancy: jax.Array,
    *,
    movement: MovementModel | None = None,
    min_distance: float | jax.Array = 0.0,
    allow_unsolvable: bool = False,
    active: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Samples a start and a distinct goal per map, connected under the movement model.

    The start is uniform over free cells; the goal is uniform over the cells reachable from
    it (flood fill, :func:`pbjax.maps.connectivity.reachable`) at Euclidean distance at least
    ``min_distance``. With ``allow_unsolvable`` the goal is uniform over all free cells at that
    distance, connected or not.

    Args:
      key: PRNG key.
      occupancy: ``bool[B, *S]``; True = blocked.
      movement: the movement model (DESIGN.md §3; None = MovingAI).
      min_distance: minimum start-goal Euclidean distance in cells (may be traced).
      allow_unsolvable: skip the connectivity requirement.
      active: optional ``bool[B]``; inactive maps get no flood fill (their result is unused),
        which lets a retry loop pay only for the maps it redoes.

    Returns:
      ``(start int32[B, nd], goal int32[B, nd], ok bool[B])``; ``ok`` is False where no valid
      pair was found from the drawn start.
    """
    b = occupancy.shape[0]
    shape = occupancy.shape[1:]
    n = int(np.prod(shape))
    u = jax.random.uniform(key, (2, b))
    free = ~occupancy.reshape(b, n)
    s_idx, has_free = _sample_cells(u[0], free)
    if active is not None:
        has_free = has_free & active
    cells = jnp.arange(n, dtype=jnp.int32)
    is_start = cells[None, :] == s_idx[:, None]
    if allow_unsolvable:
        cand = free
    else:
        seeds = (is_start & has_free[:, None]).reshape(occupancy.shape)
        cand = reachable(occupancy, seeds, movement=movement).reshape(b, n)
    cand = cand & ~is_start
    start = _unravel(s_idx, shape)
    grid = _unravel(cells, shape).astype(jnp.float32)  # [N, nd]
    d2 = jnp.sum((grid[None] - start[:, None, :].astype(jnp.float32)) ** 2, axis=-1)
    cand = cand & (d2 >= jnp.asarray(min_distance, jnp.float32) ** 2)
    g_idx, has_goal = _sample_cells(u[1], cand)
    return start, _unravel(g_idx, shape), has_free & has_goal
