"""Artificial potential field planner (Khatib 1986) on the grid, batched in JAX, 2D and 3D.

The potential of a free cell ``c`` is

    U(c) = attractive * |c - goal| + repulsive * 0.5 * (1 / d(c) - 1 / influence)^2   if d(c) <= influence
    U(c) = attractive * |c - goal|                                                    otherwise

with ``|.|`` the Euclidean distance and ``d(c)`` the exact Euclidean distance from ``c`` to the
nearest blocked cell (:func:`pbjax.edt.distance_transform`; outside the map is blocked). The
robot starts at ``start`` and repeatedly takes the legal move (DESIGN.md §3 movement model) to
the neighbour with the lowest potential, ties going to the first move in
:func:`pbjax.moves.moves` order. It stops:

- at the goal: success;
- in a local minimum, when no legal neighbour has a strictly lower potential: failure
  (``extras["stuck"]``). Because every step strictly lowers ``U`` the robot can never revisit
  a cell, so a revisit loop cannot occur;
- after ``max_steps`` moves: failure (``extras["capped"]``).

A failure is reported as ``path_len = 0``; it never falls back to another planner and never
retries. The walked trajectory stays in ``path`` (its length in ``extras["trajectory_len"]``) so
that a "distance left" can be measured. ``visited`` = every cell whose potential the robot read
(its positions and their legal neighbours), ``expansions`` = moves made. Step costs do not
enter the descent: the movement model's ``unit_cost`` only changes how its paths are judged.

Trace (``trace=True``, off by default; :mod:`pbjax.planners.trace`): ``trace_points`` and
``trace_len``, the descent's positions in order (the walked trajectory, the failed ones' too,
as ``path`` holds it; ``trace_len`` is ``trajectory_len``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.edt import distance_transform
from pbjax.grid.legal import outgoing_move_bits
from pbjax.moves import MovementModel
from pbjax.planners.common import GridPlanner, KernelOutput, make_grid_planner
from pbjax.planners.registry import register
from pbjax.planners.trace import trace_option

__all__ = ["potential_field", "potential"]


def potential(occupancy, goal, *, attractive=1.0, repulsive=1.0, influence=3.0) -> jax.Array:
    """The potential ``U`` of every cell, ``float32[B, *S]`` (+inf on blocked cells).

    Args:
      occupancy: ``bool[B, *S]``; True = blocked.
      goal: ``int32[B, nd]``.
      attractive, repulsive, influence: the gains and the influence distance ``d0`` in cells.
    """
    occ = jnp.asarray(occupancy)
    nd = occ.ndim - 1
    d = distance_transform(occ)
    grids = jnp.stack(jnp.meshgrid(*[jnp.arange(n) for n in occ.shape[1:]], indexing="ij"), -1)
    delta = (grids[None] - jnp.asarray(goal)[(slice(None),) + (None,) * nd]).astype(jnp.float32)
    att = attractive * jnp.sqrt(jnp.sum(delta * delta, -1))
    inv = 1.0 / jnp.maximum(d, 1e-6) - 1.0 / influence
    rep = jnp.where(d <= influence, 0.5 * repulsive * inv * inv, 0.0)
    return jnp.where(occ, jnp.inf, att + rep).astype(jnp.float32)


def _step_one(off, pshape, max_steps, U, bits, goal, st):
    """One descent step of one problem; a no-op once it has stopped."""
    u, n, path, visited, going, stuck = st
    K = len(off)
    v = u + jnp.asarray(off)
    legal = ((bits[u] >> jnp.arange(K, dtype=jnp.int32)) & 1) == 1
    uv = jnp.where(legal, U[v], jnp.inf)
    k = jnp.argmin(uv)
    lower = uv[k] < U[u]
    at_goal = u == goal
    move = going & ~at_goal & lower & (n < max_steps)
    size = visited.shape[0]
    visited = visited.at[jnp.where(going & legal, v, size)].set(True, mode="drop")
    nu = jnp.where(move, v[k], u)
    path = path.at[jnp.where(move, n + 1, path.shape[0])].set(nu, mode="drop")
    stuck = stuck | (going & ~at_goal & ~lower)
    going = move
    return nu, n + move.astype(jnp.int32), path, visited, going, stuck


@functools.partial(jax.jit, static_argnames=("movement", "max_len", "attractive", "repulsive", "influence", "trace"))
def _pf_jit(occupancy, start, goal, *, movement: MovementModel, max_len: int, attractive, repulsive, influence,
            trace: bool = False) -> KernelOutput:
    """Batched descent: ``occupancy: bool[B, *S]``, ``start, goal: int32[B, nd]``; at most
    ``max_len - 1`` moves (the path buffer holds ``max_len`` cells)."""
    max_steps = max_len - 1
    B, shape = occupancy.shape[0], occupancy.shape[1:]
    nd = len(shape)
    pshape = tuple(s + 2 for s in shape)
    strides = np.asarray([int(np.prod(pshape[i + 1 :])) for i in range(nd)], np.int32)
    mv = movement.moves(nd)
    off = (mv @ strides).astype(np.int32)
    U = potential(occupancy, goal, attractive=attractive, repulsive=repulsive, influence=influence)
    U = jnp.pad(U, [(0, 0)] + [(1, 1)] * nd, constant_values=jnp.inf).reshape(B, -1)
    free = jnp.pad(~occupancy, [(0, 0)] + [(1, 1)] * nd, constant_values=False)
    bits = outgoing_move_bits(free, mv, movement.corner_cutting, axis=1, dtype=jnp.int32).reshape(B, -1)
    flat = lambda c: jnp.sum((c + 1) * strides, -1)  # noqa: E731
    s, g = flat(start), flat(goal)
    L = max_len
    path = jnp.broadcast_to(s[:, None], (B, L))
    visited = jnp.zeros((B, int(np.prod(pshape))), bool).at[jnp.arange(B), s].set(True)
    ok = free.reshape(B, -1)[jnp.arange(B), s]
    st = (s, jnp.zeros((B,), jnp.int32), path, visited, ok, jnp.zeros((B,), bool))
    step = jax.vmap(functools.partial(_step_one, off, pshape, max_steps))
    u, n, path, visited, _, stuck = lax.while_loop(lambda c: jnp.any(c[4]), lambda c: step(U, bits, g, c), st)
    success = u == g
    capped = ~success & ~stuck & ok
    # cells of the path, padded past the end by repeating the last one
    idx = jnp.minimum(jnp.arange(L)[None, :], n[:, None])
    cells = jnp.take_along_axis(path, idx, 1)
    coords = []
    rem = cells
    for st_ in strides:
        coords.append(rem // st_)
        rem = rem % st_
    path = (jnp.stack(coords, -1) - 1).astype(jnp.float32)
    visited = visited.reshape((B,) + pshape)[(slice(None),) + (slice(1, -1),) * nd]
    path_len = jnp.where(success, n + 1, 0).astype(jnp.int32)
    extras = {"stuck": stuck, "capped": capped, "trajectory_len": jnp.where(ok, n + 1, 0).astype(jnp.int32)}
    if trace:
        extras.update(trace_points=path, trace_len=extras["trajectory_len"])
    return KernelOutput(path, path_len, visited, n, extras)


def _default_len(shape) -> int:
    """Path buffer length when ``max_steps`` is not given: ``4 * sum(S)`` moves, plus the start."""
    return 4 * sum(shape) + 1


@register("potential_field", family="potential", backend="jax", dims=(2, 3))
def potential_field(
    attractive: float = 1.0,
    repulsive: float = 1.0,
    influence: float = 3.0,
    max_steps: int | None = None,
    movement: MovementModel | None = None,
    trace: bool = False,
) -> GridPlanner:
    """Attractive + repulsive (exact EDT) potential, greedy descent; a local minimum is a failure.

    Args:
      attractive: gain of the attractive (distance to goal) potential, per cell.
      repulsive: gain ``eta`` of the repulsive potential ``eta / 2 (1/d - 1/d0)^2``.
      influence: influence distance ``d0`` of obstacles, in cells.
      max_steps: step cap (default ``4 * sum(S)``); the path buffer holds ``max_steps + 1``
        cells (the planner's ``max_path_len``).
      movement: the movement model (None = MovingAI); ``make`` also takes its fields one by one.
      trace: also return the descent's positions in order (module docstring).
    """
    for name, val in (("attractive", attractive), ("repulsive", repulsive)):
        if not float(val) >= 0:
            raise ValueError(f"{name}: must be >= 0, got {val}")
    if not float(influence) > 0:
        raise ValueError(f"influence: must be > 0, got {influence}")
    if max_steps is not None and int(max_steps) < 0:
        raise ValueError(f"max_steps: must be >= 0, got {max_steps}")
    return make_grid_planner(
        "potential_field",
        _pf_jit,
        movement,
        None if max_steps is None else int(max_steps) + 1,
        options={"attractive": float(attractive), "repulsive": float(repulsive), "influence": float(influence),
                 **trace_option(trace)},
        default_len=_default_len,
    )
