"""``wavefront``: PathBench's wavefront planner, batched.

A breadth-first wave from the goal labels every reachable cell with its step count (every
legal move costs 1, diagonals included), then the path descends from the start to the goal,
always to a legal neighbour with the smallest step count. Ties go to straight moves before
diagonals, then to the first move in ``pbjax.moves.moves`` order (lexicographic offsets). The
paths are legal and have the fewest *moves*, but not always the shortest *length* (a diagonal
costs sqrt 2 yet counts one step).

Search space: the cells the wave labels before it reaches the start (step count <= that of the
start; all reachable cells when the start is unreachable). Expansions: their number.
Extras: ``truncated: bool[B]`` (path longer than ``L``: ``path_len`` 0) and
``steps: float32[B]`` (the start's step count).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from pbjax.planners.common import GridPlanner, KernelOutput, gather_cells, make_grid_planner
from pbjax.planners.field import _descend_jit, _distance_field_jit, default_chunk
from pbjax.planners.registry import register

__all__ = ["wavefront", "wavefront_kernel"]


@functools.partial(jax.jit, static_argnames=("connectivity", "corner_cutting", "max_len"))
def wavefront_kernel(occupancy, start, goal, *, connectivity: int, corner_cutting: bool, max_len: int) -> KernelOutput:
    """Batched wavefront: ``occupancy: bool[B, *S]``, ``start, goal: int32[B, nd]``."""
    shape = occupancy.shape[1:]
    steps, _ = _distance_field_jit(
        occupancy,
        goal,
        connectivity=connectivity,
        corner_cutting=corner_cutting,
        unit_cost=True,
        chunk=default_chunk(shape, occupancy.shape[0]),
    )
    ss = gather_cells(steps, start)
    visited = jnp.isfinite(steps) & (steps <= ss.reshape((-1,) + (1,) * len(shape)))
    path, n, truncated = _descend_jit(
        steps,
        occupancy,
        start,
        goal,
        connectivity=connectivity,
        corner_cutting=corner_cutting,
        unit_cost=True,
        max_len=max_len,
        use_goal=True,
        prefer_straight=True,
    )
    expansions = jnp.sum(visited.reshape(visited.shape[0], -1), axis=1).astype(jnp.int32)
    return KernelOutput(path, n, visited, expansions, {"truncated": truncated, "steps": ss})


@register("wavefront", family="graph", backend="jax", dims=(2, 3))
def wavefront(connectivity: int | None = None, corner_cutting: bool = False, max_path_len: int | None = None) -> GridPlanner:
    """Wavefront (PathBench): breadth-first step counts from the goal, descent from the start.

    Args:
      connectivity: 4 or 8 in 2D, 6, 18 or 26 in 3D; None = 8 / 26.
      corner_cutting: allow diagonal moves past blocked cells.
      max_path_len: path buffer length ``L`` (default as for ``dijkstra``).
    """
    return make_grid_planner("wavefront", wavefront_kernel, connectivity, corner_cutting, max_path_len)
