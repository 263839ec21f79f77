"""``dijkstra``: exact shortest paths from the start, via the batched distance field.

The field from the start (:func:`pbjax.grid.field.distance_field`, exact fast sweeping) is
what Dijkstra's algorithm computes; the path is read back from the goal by descent on it
(:func:`pbjax.grid.field.descend`, ties to the first move in ``pbjax.moves.moves`` order)
and reversed. Step costs are the movement model's (Euclidean lengths, or 1 per move with
``unit_cost``). The search space is what Dijkstra settles before it settles the goal: every
cell with ``dist <= dist(goal)`` (all reachable cells when the goal is unreachable, the same
as a Dijkstra that runs until its queue is empty).

Extras: ``truncated: bool[B]`` (the path needed more than ``L`` waypoints; ``path_len`` is then
0) and ``cost: float32[B]`` (the field's value at the goal; for an exact cost of a long path sum
the returned path's step lengths in float64 with ``pbjax.moves.path_cost``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from pbjax.grid.cells import gather_cells
from pbjax.grid.field import _descend_jit, _distance_field_jit, default_chunk
from pbjax.moves import MovementModel
from pbjax.planners.common import GridPlanner, KernelOutput, make_grid_planner, reverse_paths
from pbjax.planners.registry import register

__all__ = ["dijkstra", "dijkstra_kernel"]


@functools.partial(jax.jit, static_argnames=("movement", "max_len"))
def dijkstra_kernel(occupancy, start, goal, *, movement: MovementModel, max_len: int) -> KernelOutput:
    """Batched Dijkstra: ``occupancy: bool[B, *S]``, ``start, goal: int32[B, nd]``; ``movement``
    resolved (:meth:`pbjax.moves.MovementModel.resolve`)."""
    shape = occupancy.shape[1:]
    d, _ = _distance_field_jit(occupancy, start, movement=movement, chunk=default_chunk(shape, occupancy.shape[0]))
    dg = gather_cells(d, goal)
    bound = jnp.where(jnp.isfinite(dg), dg, jnp.float32(jnp.inf))
    visited = jnp.isfinite(d) & (d <= bound.reshape((-1,) + (1,) * len(shape)))
    back, n, truncated = _descend_jit(
        d,
        occupancy,
        goal,
        start,
        movement=movement,
        max_len=max_len,
        use_goal=True,
        prefer_straight=False,
    )
    path = reverse_paths(back, n)
    expansions = jnp.sum(visited.reshape(visited.shape[0], -1), axis=1).astype(jnp.int32)
    return KernelOutput(path, n, visited, expansions, {"truncated": truncated, "cost": dg})


@register("dijkstra", family="graph", backend="jax", dims=(2, 3))
def dijkstra(movement: MovementModel | None = None, max_path_len: int | None = None) -> GridPlanner:
    """Dijkstra: exact shortest path from the start (batched exact distance field + descent).

    Args:
      movement: the movement model (None = MovingAI; connectivity None = 8 / 26, fixed per
        dimension at plan time). ``make`` also takes its fields one by one.
      max_path_len: path buffer length ``L``; None = ``prod(S)`` for maps up to 65536 cells,
        else ``16 * sum(S)``. Longer paths come back empty with ``extras["truncated"]``.
    """
    return make_grid_planner("dijkstra", dijkstra_kernel, movement, max_path_len)
