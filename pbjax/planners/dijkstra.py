"""``dijkstra``: exact shortest paths from the start, via the batched distance field.

The field from the start (:func:`pbjax.planners.field.distance_field`, exact fast sweeping) is
what Dijkstra's algorithm computes; the path is read back from the goal by descent on it
(:func:`pbjax.planners.field.descend`, ties to the first move in ``pbjax.moves.moves`` order)
and reversed. The search space is what Dijkstra settles before it settles the goal: every cell
with ``dist <= dist(goal)`` (all reachable cells when the goal is unreachable, the same as a
Dijkstra that runs until its queue is empty).

Extras: ``truncated: bool[B]`` (the path needed more than ``L`` waypoints; ``path_len`` is then
0) and ``cost: float32[B]`` (the field's value at the goal; for an exact cost of a long path sum
the returned path's step lengths in float64 with ``pbjax.moves.path_cost``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from pbjax.planners.common import GridPlanner, KernelOutput, gather_cells, make_grid_planner, reverse_paths
from pbjax.planners.field import _descend_jit, _distance_field_jit, default_chunk
from pbjax.planners.registry import register

__all__ = ["dijkstra", "dijkstra_kernel"]


@functools.partial(jax.jit, static_argnames=("connectivity", "corner_cutting", "max_len"))
def dijkstra_kernel(occupancy, start, goal, *, connectivity: int, corner_cutting: bool, max_len: int) -> KernelOutput:
    """Batched Dijkstra: ``occupancy: bool[B, *S]``, ``start, goal: int32[B, nd]``."""
    shape = occupancy.shape[1:]
    d, _ = _distance_field_jit(
        occupancy,
        start,
        connectivity=connectivity,
        corner_cutting=corner_cutting,
        unit_cost=False,
        chunk=default_chunk(shape, occupancy.shape[0]),
    )
    dg = gather_cells(d, goal)
    bound = jnp.where(jnp.isfinite(dg), dg, jnp.float32(jnp.inf))
    visited = jnp.isfinite(d) & (d <= bound.reshape((-1,) + (1,) * len(shape)))
    back, n, truncated = _descend_jit(
        d,
        occupancy,
        goal,
        start,
        connectivity=connectivity,
        corner_cutting=corner_cutting,
        unit_cost=False,
        max_len=max_len,
        use_goal=True,
        prefer_straight=False,
    )
    path = reverse_paths(back, n)
    expansions = jnp.sum(visited.reshape(visited.shape[0], -1), axis=1).astype(jnp.int32)
    return KernelOutput(path, n, visited, expansions, {"truncated": truncated, "cost": dg})


@register("dijkstra", family="graph", backend="jax", dims=(2, 3))
def dijkstra(connectivity: int | None = None, corner_cutting: bool = False, max_path_len: int | None = None) -> GridPlanner:
    """Dijkstra: exact shortest path from the start (batched exact distance field + descent).

    Args:
      connectivity: 4 or 8 in 2D, 6, 18 or 26 in 3D; None = 8 / 26 (fixed per dimension at plan time).
      corner_cutting: allow diagonal moves past blocked cells.
      max_path_len: path buffer length ``L``; None = ``prod(S)`` for maps up to 65536 cells,
        else ``16 * sum(S)``. Longer paths come back empty with ``extras["truncated"]``.
    """
    return make_grid_planner("dijkstra", dijkstra_kernel, connectivity, corner_cutting, max_path_len)
