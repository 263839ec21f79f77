"""Search traces: the order in which a planner touched the map, as arrays in ``PlanResult.extras``.

Planners record a trace only when made with ``trace=True`` (``pbjax.planners.make("astar",
trace=True)``); off by default, their compiled functions are the ones they have without the
option. A trace is batched like the rest of the result (leading axis ``B``) and is one of:

- ``extras["trace"]: int32[B, *S]`` for the grid searches (``astar``, ``dijkstra``,
  ``wavefront``): the step at which each cell was settled, ``0, 1, ...``, and ``-1`` for cells
  never settled. ``trace >= 0`` equals ``visited``. For A* and the compiled Dijkstra the step is
  the expansion count when the cell was taken off the open set (the compiled Dijkstra's bucket
  queue orders by ``floor(distance)`` only, see :mod:`pbjax.planners.dijkstra`); for the distance-field kernels
  (``dijkstra`` with ``impl="jax"``, ``wavefront``) it is the cell's rank in the order a
  label-setting search would settle them: by distance (wavefront: by move count from the goal),
  then by flat cell index (:func:`rank_order`).
- ``extras["trace_points"]: float32[B, T, nd]`` and ``extras["trace_len"]: int32[B]`` for
  planners whose search is a sequence of positions (rollouts of the learned planners, the bug
  planners' moves, ...): the positions in the order they were reached, padded by repeating the
  last one; ``trace_parent: int32[B, T]`` (optional) gives for each point the index of the
  point it was connected from (-1 for none), so tree planners draw their edges in insertion
  order. The learned planners' trace is their rollout; the bug planners' is the walked
  trajectory, with ``trace_mode: int32[B, T]`` (the mode each move was made in: 0 motion to the
  goal, 1 boundary following, 2 Bug1's walk to the leave point).

Trees and roadmaps (the OMPL planners, ``sprm``, ``rt``) give ``trace_points`` with
``trace_parent`` (:func:`tree_trace`); the learned planners, the bug planners and
``potential_field`` give their walk.

:func:`pbjax.viz.animate` and the browser viewer (``pbjax view``) play any of them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pbjax.planners._grid import tree_trace

__all__ = ["trace_option", "rank_order", "tree_trace", "TRACE_KEYS"]

#: the extras keys a trace may use
TRACE_KEYS = ("trace", "trace_points", "trace_len", "trace_parent")


def trace_option(trace) -> dict:
    """The static option dict a planner passes to its kernel: ``{"trace": True}`` or ``{}``
    (nothing at all when off, so the kernel's jit cache key is the one it has without traces).

    Raises:
      ValueError: ``trace`` is not a bool (naming it).
    """
    if not isinstance(trace, bool):
        raise ValueError(f"trace: must be True or False, got {trace!r}")
    return {"trace": True} if trace else {}


def rank_order(values: jax.Array, settled: jax.Array) -> jax.Array:
    """The settle step of every cell: its rank by ``(value, flat index)`` among the ``settled``
    cells of its problem, ``-1`` elsewhere.

    Args:
      values: ``float[B, *S]`` (a distance field).
      settled: ``bool[B, *S]``.

    Returns:
      ``int32[B, *S]``. A cell's step exceeds that of every settled cell with a smaller value, so
      along a path of increasing distance the steps increase.
    """
    b = values.shape[0]
    v = jnp.where(settled, values, jnp.inf).reshape(b, -1)
    perm = jnp.argsort(v, axis=1, stable=True)  # settled cells first, by value then index
    rank = jnp.zeros_like(perm).at[jnp.arange(b)[:, None], perm].set(jnp.arange(v.shape[1], dtype=perm.dtype)[None, :])
    return jnp.where(settled.reshape(b, -1), rank, -1).astype(jnp.int32).reshape(values.shape)
