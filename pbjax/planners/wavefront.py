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

Trace (``trace=True``, off by default): ``extras["trace"]: int32[B, *S]``, each labelled cell's
rank in the wave's settle order, by step count from the goal, then flat cell index (-1 outside
the search space), so the wave's passes appear one after another (:mod:`pbjax.planners.trace`).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from pbjax.grid.cells import gather_cells
from pbjax.grid.field import _descend_jit, _distance_field_jit, default_chunk
from pbjax.moves import MovementModel
from pbjax.planners.common import GridPlanner, KernelOutput, make_grid_planner
from pbjax.planners.registry import register
from pbjax.planners.trace import rank_order, trace_option

__all__ = ["wavefront", "wavefront_kernel"]


@functools.partial(jax.jit, static_argnames=("movement", "max_len", "trace"))
def wavefront_kernel(occupancy, start, goal, *, movement: MovementModel, max_len: int, trace: bool = False) -> KernelOutput:
    """Batched wavefront: ``occupancy: bool[B, *S]``, ``start, goal: int32[B, nd]``; ``movement``
    resolved. Moves are counted whatever ``movement.unit_cost`` says."""
    shape = occupancy.shape[1:]
    steps_model = dataclasses.replace(movement, unit_cost=True)
    steps, _ = _distance_field_jit(occupancy, goal, movement=steps_model, chunk=default_chunk(shape, occupancy.shape[0]))
    ss = gather_cells(steps, start)
    visited = jnp.isfinite(steps) & (steps <= ss.reshape((-1,) + (1,) * len(shape)))
    path, n, truncated = _descend_jit(
        steps,
        occupancy,
        start,
        goal,
        movement=steps_model,
        max_len=max_len,
        use_goal=True,
        prefer_straight=True,
    )
    expansions = jnp.sum(visited.reshape(visited.shape[0], -1), axis=1).astype(jnp.int32)
    extras = {"truncated": truncated, "steps": ss}
    if trace:
        extras["trace"] = rank_order(steps, visited)
    return KernelOutput(path, n, visited, expansions, extras)


@register("wavefront", family="graph", backend="jax", dims=(2, 3))
def wavefront(movement: MovementModel | None = None, max_path_len: int | None = None, trace: bool = False) -> GridPlanner:
    """Wavefront (PathBench): breadth-first step counts from the goal, descent from the start.

    Args:
      movement: the movement model whose moves the wave uses (None = MovingAI); the wave
        counts moves whatever its ``unit_cost`` says, which only changes how paths are judged.
      max_path_len: path buffer length ``L`` (default as for ``dijkstra``).
      trace: also return ``extras["trace"]`` (module docstring); off, nothing changes.
    """
    return make_grid_planner("wavefront", wavefront_kernel, movement, max_path_len, options=trace_option(trace))
