"""``dijkstra``: exact shortest paths from the start.

Two kernels with the same movement model and the same exact costs:

- on the CPU (``impl="auto"`` or ``"compiled"``), the compiled search kernel of
  :mod:`pbjax.planners.astar` with a zero heuristic: Dijkstra's algorithm from the start
  (binary heap, pop order lowest cost then lowest flat cell index) that stops when it settles
  the goal; the path follows the parents back from the goal. The search space is the closed
  set then: every cell with ``dist < dist(goal)`` and those tied with the goal that were
  settled before it (all reachable cells when the goal is unreachable);
- elsewhere (``impl="auto"`` on accelerators, or ``"jax"``), the batched distance field from
  the start (:func:`pbjax.grid.field.distance_field`, exact fast sweeping), read back from the
  goal by descent (:func:`pbjax.grid.field.descend`, ties to the first move in
  ``pbjax.moves.moves`` order) and reversed; the search space is every cell with
  ``dist <= dist(goal)``.

Where several shortest paths exist the two may return different ones. Step costs are the
movement model's (Euclidean lengths, or 1 per move with ``unit_cost``).

Extras: ``truncated: bool[B]`` (the path needed more than ``L`` waypoints; ``path_len`` is then
0) and ``cost: float32[B]`` (the goal's float32 distance, inf when unreachable; for an exact
cost of a long path sum the returned path's step lengths in float64 with
``pbjax.moves.path_cost``).

Trace (``trace=True``, off by default): ``extras["trace"]: int32[B, *S]``, the step at which
each cell was settled (-1 never): the compiled kernel's expansion step (its bucket queue
settles cells in order of ``floor(distance)``, a bucket in insertion order, the goal's bucket by
distance), or the distance-field kernel's rank by ``(distance, flat index)`` among the visited
cells (:mod:`pbjax.planners.trace`). Either way a cell comes after the neighbour it was reached from.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax

from pbjax.grid.cells import gather_cells
from pbjax.grid.field import _descend_jit, _distance_field_jit, default_chunk
from pbjax.moves import MovementModel
from pbjax.planners import astar as _astar
from pbjax.planners.common import GridPlanner, KernelOutput, make_grid_planner, reverse_paths
from pbjax.planners.registry import register
from pbjax.planners.trace import rank_order, trace_option

__all__ = ["dijkstra", "dijkstra_kernel"]


@functools.partial(jax.jit, static_argnames=("movement", "max_len", "impl", "threads", "trace"))
def dijkstra_kernel(occupancy, start, goal, *, movement: MovementModel, max_len: int, impl: str = "auto", threads: int = 1,
                    trace: bool = False) -> KernelOutput:
    """Batched Dijkstra: ``occupancy: bool[B, *S]``, ``start, goal: int32[B, nd]``; ``movement``
    resolved (:meth:`pbjax.moves.MovementModel.resolve`); ``impl`` picks the kernel as the
    module docstring says; ``trace`` adds ``extras["trace"]``."""
    tr = {"trace": True} if trace else {}
    run_field = functools.partial(_field_dijkstra, movement=movement, max_len=max_len, **tr)
    if impl == "jax" or (impl == "auto" and not _astar.compiled_available()):
        return run_field(occupancy, start, goal)
    if impl == "compiled" and not _astar.compiled_available():
        raise RuntimeError("dijkstra: impl='compiled' but the compiled kernel is not available (see the warning)")
    run_compiled = functools.partial(_astar._astar_compiled, movement=movement, max_len=max_len, threads=threads, heuristic=False, **tr)
    if impl == "compiled" or _astar._cpu_only():
        return run_compiled(occupancy, start, goal)
    return lax.platform_dependent(occupancy, start, goal, cpu=run_compiled, default=run_field)


def _field_dijkstra(occupancy, start, goal, *, movement: MovementModel, max_len: int, trace: bool = False) -> KernelOutput:
    """The JAX kernel: distance field from the start, then descent from the goal."""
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
    extras = {"truncated": truncated, "cost": dg}
    if trace:
        extras["trace"] = rank_order(d, visited)
    return KernelOutput(path, n, visited, expansions, extras)


@register("dijkstra", family="graph", backend="jax", dims=(2, 3))
def dijkstra(movement: MovementModel | None = None, max_path_len: int | None = None, impl: str = "auto", threads: int = 1,
             trace: bool = False) -> GridPlanner:
    """Dijkstra: exact shortest path from the start (batched exact distance field + descent).

    Args:
      movement: the movement model (None = MovingAI; connectivity None = 8 / 26, fixed per
        dimension at plan time). ``make`` also takes its fields one by one.
      max_path_len: path buffer length ``L``; None = ``prod(S)`` for maps up to 65536 cells,
        else ``16 * sum(S)``. Longer paths come back empty with ``extras["truncated"]``.
      impl: ``"auto"`` (the compiled search on the CPU, the distance-field kernel on
        accelerators), ``"compiled"`` (CPU only) or ``"jax"`` (the distance field).
      threads: CPU threads the compiled kernel splits the batch over (results do not depend
        on it).
      trace: also return ``extras["trace"]`` (module docstring); off, nothing changes.
    """
    if impl not in _astar.IMPLS:
        raise ValueError(f"impl: must be one of {_astar.IMPLS}, got {impl!r}")
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads: must be an integer >= 1, got {threads!r}")
    return make_grid_planner("dijkstra", dijkstra_kernel, movement, max_path_len, options={"impl": impl, "threads": threads, **trace_option(trace)})
