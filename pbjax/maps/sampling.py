"""Start/goal sampling among free cells, connected under the movement model (JAX, batched)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.maps.connectivity import reachable

__all__ = ["sample_cells", "sample_start_goal"]


def sample_cells(key: jax.Array, mask: jax.Array, *, tries: int = 32) -> tuple[jax.Array, jax.Array]:
    """Draws one cell uniformly from each map's candidate set.

    Rejection sampling with ``tries`` uniform draws per map (cheap when candidates are common);
    maps where every draw missed fall back, in one batch-level ``lax.cond``, to an exact draw
    (argmax of uniform noise over the candidates). Both branches are uniform, so the result is.

    Args:
      key: PRNG key.
      mask: ``bool[B, N]`` candidate cells (flattened maps).
      tries: rejection draws per map before the fallback.

    Returns:
      ``(index int32[B], found bool[B])``; ``found`` is False where the mask is empty (the index
      is then 0 and meaningless).
    """
    k_try, k_exact = jax.random.split(key)
    return _sample_cells(jax.random.uniform(k_try, (mask.shape[0], tries)), k_exact, mask)


def _sample_cells(u_try: jax.Array, k_exact: jax.Array, mask: jax.Array):
    """:func:`sample_cells` given the rejection draws ``u_try: float32[B, tries]`` in [0, 1)."""
    b, n = mask.shape
    # floor(uniform * n) rather than randint: fewer PRNG calls (each one costs compile time)
    draws = jnp.minimum(jnp.floor(u_try * n), n - 1).astype(jnp.int32)
    hits = jnp.take_along_axis(mask, draws, axis=1)
    first = jnp.argmax(hits, axis=1)
    pick = jnp.take_along_axis(draws, first[:, None], axis=1)[:, 0]
    hit = jnp.any(hits, axis=1)
    found = jnp.any(mask, axis=1)
    need = found & ~hit

    def exact(_):
        noise = jax.random.uniform(k_exact, (b, n))
        return jnp.argmax(jnp.where(mask, noise, -1.0), axis=1).astype(jnp.int32)

    fallback = lax.cond(jnp.any(need), exact, lambda _: pick, None)
    return jnp.where(need, fallback, pick), found


def _unravel(idx: jax.Array, shape) -> jax.Array:
    return jnp.stack(jnp.unravel_index(idx, shape), axis=-1).astype(jnp.int32)


def sample_start_goal(
    key: jax.Array,
    occupancy: jax.Array,
    *,
    connectivity: int | None = None,
    corner_cutting: bool = False,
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
      connectivity, corner_cutting: the movement model (DESIGN.md §3).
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
    k_try, k_s_exact, k_g_exact = jax.random.split(key, 3)
    u_try = jax.random.uniform(k_try, (2, b, 32))
    free = ~occupancy.reshape(b, n)
    s_idx, has_free = _sample_cells(u_try[0], k_s_exact, free)
    if active is not None:
        has_free = has_free & active
    cells = jnp.arange(n, dtype=jnp.int32)
    is_start = cells[None, :] == s_idx[:, None]
    if allow_unsolvable:
        cand = free
    else:
        seeds = (is_start & has_free[:, None]).reshape(occupancy.shape)
        cand = reachable(occupancy, seeds, connectivity=connectivity, corner_cutting=corner_cutting).reshape(b, n)
    cand = cand & ~is_start
    start = _unravel(s_idx, shape)
    grid = _unravel(cells, shape).astype(jnp.float32)  # [N, nd]
    d2 = jnp.sum((grid[None] - start[:, None, :].astype(jnp.float32)) ** 2, axis=-1)
    cand = cand & (d2 >= jnp.asarray(min_distance, jnp.float32) ** 2)
    g_idx, has_goal = _sample_cells(u_try[1], k_g_exact, cand)
    return start, _unravel(g_idx, shape), has_free & has_goal
