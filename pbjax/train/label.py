"""Ground truth for learned planners, from the exact cost-to-go under the movement model.

Everything here is batched JAX on fixed shapes (one compile per map shape):

- :func:`legal_moves` — which moves are legal at every cell (:func:`pbjax.grid.legal_moves`);
- :func:`cost_to_go` — the exact distance to the goal (the distance field from the goal;
  moves are symmetric, so cost-to-go to the goal equals the field from the goal);
- :func:`dense_labels` — the multi-hot set of optimal moves at every free cell, so tied
  optimal moves are never counted as errors;
- :func:`optimal_trajectories` — start-to-goal optimal paths as padded sequences with masks;
- :func:`step_features` — the per-step features of PathBench's generator (positions,
  direction/distance/angle to the goal, obstacle rays, valid moves, a k x k local view);
- :func:`sequence_features` — the same quantities normalised into one vector per step, the
  input of the LSTM planners (:mod:`pbjax.nets.lstm`), and :func:`sequence_labels` /
  :func:`trajectory_labels`, the multi-hot optimal moves along a trajectory, padded with masks.

A move ``m`` is optimal at cell ``c`` when it is legal and ``cost(m) + d(c + m) == d(c)``
within ``tol`` (``d`` = cost-to-go). Cells that are blocked, unreachable or the goal itself
have no optimal move.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from pbjax.grid.cells import check_occupancy, shift
from pbjax.grid.field import distance_field
from pbjax.grid.legal import legal_moves
from pbjax.grid.rays import clipped_ray_distances, ray_directions, ray_distances
from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.nets.lstm import sequence_feature_vector

__all__ = [
    "legal_moves",
    "cost_to_go",
    "dense_labels",
    "optimal_trajectories",
    "ray_directions",
    "ray_distances",
    "clipped_ray_distances",
    "step_features",
    "FEATURE_NAMES",
    "sequence_features",
    "sequence_feature_vector",
    "trajectory_labels",
    "sequence_labels",
]

DEFAULT_TOL = 1e-3


def cost_to_go(occupancy, goal, *, movement: MovementModel = MOVINGAI) -> jax.Array:
    """Exact shortest-path cost from every cell to ``goal`` under the movement model.

    The distance field from the goal (:func:`pbjax.grid.distance_field`): moves are
    symmetric, so the field from the goal is the cost-to-go to it.

    Args:
      occupancy: ``bool[B, *S]``; True = blocked.
      goal: ``int[B, nd]`` goal cells.
      movement: the movement model (``unit_cost``: every move costs 1, the number of moves,
        the GPPN paper's model, instead of its Euclidean length).

    Returns:
      ``float32[B, *S]``; 0 at the goal, ``inf`` at unreachable and blocked cells.
    """
    occ = check_occupancy(occupancy)
    goal = jnp.asarray(goal, jnp.int32)
    nd = occ.ndim - 1
    if goal.shape != (occ.shape[0], nd):
        raise ValueError(f"goal: expected shape [B={occ.shape[0]}, nd={nd}], got {tuple(goal.shape)}")
    d = distance_field(occ, goal, movement=as_movement(movement))
    return jnp.where(occ, jnp.inf, jnp.asarray(d, jnp.float32))


def dense_labels(
    occupancy,
    dist,
    *,
    movement: MovementModel = MOVINGAI,
    tol: float = DEFAULT_TOL,
) -> jax.Array:
    """The multi-hot set of optimal moves at every cell.

    Args:
      occupancy: ``bool[B, *S]``; True = blocked.
      dist: ``float[B, *S]`` cost-to-go to the goal (:func:`cost_to_go` under ``movement``).
      movement: the movement model (its moves, their legality and costs).
      tol: absolute tolerance of the optimality test ``cost(m) + d(c + m) == d(c)``. The
        default 1e-3 separates distinct path costs ``a + b·sqrt(2)`` for paths up to a few
        hundred cells while absorbing float32 rounding in the field.

    Returns:
      ``bool[B, *S, K]``; all False at blocked, unreachable and goal cells.
    """
    occ = check_occupancy(occupancy)
    dist = jnp.asarray(dist, jnp.float32)
    if dist.shape != occ.shape:
        raise ValueError(f"dist: expected shape {tuple(occ.shape)} (same as occupancy), got {tuple(dist.shape)}")
    nd = occ.ndim - 1
    movement = as_movement(movement)
    mv = movement.moves(nd)
    cost = movement.costs(nd).astype(np.float32)
    legal = legal_moves(occ, movement=movement)
    finite = jnp.isfinite(dist)
    out = []
    for k, m in enumerate(mv):
        dn = shift(dist, m, jnp.inf)
        ok = legal[..., k] & finite & jnp.isfinite(dn) & (jnp.abs(cost[k] + dn - dist) <= tol)
        out.append(ok)
    return jnp.stack(out, axis=-1)


@partial(jax.jit, static_argnames=("max_len", "movement"))
def _follow(labels, start, goal, max_len, movement):
    nd = start.shape[-1]
    mv = jnp.asarray(movement.moves(nd))

    def one(lab, s, g):
        def step(pos, _):
            here = lab[tuple(pos)]
            at_goal = jnp.all(pos == g)
            can = jnp.any(here) & ~at_goal
            a = jnp.argmax(here)  # lowest-index optimal move: a fixed tie-break
            nxt = jnp.where(can, pos + mv[a], pos)
            return nxt, (nxt, jnp.where(can, a, -1), can)

        _, (cells, acts, valid) = jax.lax.scan(step, s, None, length=max_len)
        cells = jnp.concatenate([s[None], cells], 0)
        n = jnp.sum(valid)
        reached = jnp.all(cells[-1] == g)
        return cells, acts, valid, n, reached

    return jax.vmap(one)(labels, start, goal)


def optimal_trajectories(labels, start, goal, *, max_len: int, movement: MovementModel = MOVINGAI):
    """Optimal start-to-goal trajectories as padded sequences, following the dense labels.

    At each step the lowest-index optimal move is taken (a fixed tie-break), so the path is
    optimal whenever ``labels`` are.

    Args:
      labels: ``bool[B, *S, K]`` from :func:`dense_labels`.
      start, goal: ``int[B, nd]``.
      max_len: static number of steps (pad length); trajectories longer than this are cut
        (``reached`` is then False).
      movement: the labels' movement model (its moves must match their ``K``).

    Returns:
      dict with ``cells: int32[B, max_len + 1, nd]`` (padded by repeating the last cell),
      ``actions: int32[B, max_len]`` (-1 on padding), ``mask: bool[B, max_len]`` (True on
      real steps), ``length: int32[B]`` (number of steps) and ``reached: bool[B]``.
    """
    labels = jnp.asarray(labels, bool)
    start = jnp.asarray(start, jnp.int32)
    goal = jnp.asarray(goal, jnp.int32)
    nd = start.shape[-1]
    movement = as_movement(movement).resolve(nd)
    k = len(movement.moves(nd))
    if labels.ndim != nd + 2 or labels.shape[-1] != k:
        raise ValueError(f"labels: expected bool[B, *S, K={k}] for {nd}D connectivity {movement.connectivity}, "
                         f"got {tuple(labels.shape)}")
    if int(max_len) < 1:
        raise ValueError(f"max_len: must be >= 1, got {max_len}")
    cells, acts, valid, n, reached = _follow(labels, start, goal, int(max_len), movement)
    return {"cells": cells, "actions": acts.astype(jnp.int32), "mask": valid, "length": n.astype(jnp.int32), "reached": reached}


FEATURE_NAMES = (
    "agent_pos",
    "goal_pos",
    "goal_dir",
    "goal_dir_unit",
    "goal_dist",
    "goal_dist_norm",
    "goal_angle",
    "rays",
    "valid_moves",
    "local_view",
)


@partial(jax.jit, static_argnames=("view", "movement"))
def _features(occ, pos, goal, view, movement):
    nd = occ.ndim - 1
    shape = jnp.asarray(occ.shape[1:], jnp.float32)
    legal = legal_moves(occ, movement=movement)
    rays = ray_distances(occ)
    half = view // 2
    occ_pad = jnp.pad(occ, [(0, 0)] + [(half, half)] * nd, constant_values=True)

    def one(o, op, lg, ry, p, g):  # p: [T, nd]
        def at(p1):
            idx = tuple(jnp.clip(p1, 0, jnp.asarray(o.shape) - 1))
            win = jax.lax.dynamic_slice(op, tuple(p1), (view,) * nd)
            return lg[idx], ry[idx], win

        return jax.vmap(at)(p)

    valid, ray, local = jax.vmap(one)(occ, occ_pad, legal, rays, pos, goal)
    posf = pos.astype(jnp.float32)
    goalf = jnp.broadcast_to(goal[:, None, :], pos.shape).astype(jnp.float32)
    diff = goalf - posf
    dist = jnp.sqrt(jnp.sum(diff**2, -1, keepdims=True))
    unit = jnp.where(dist > 0, diff / jnp.maximum(dist, 1e-12), 0.0)
    diag = jnp.sqrt(jnp.sum((shape - 1.0) ** 2))
    if nd == 2:
        angle = jnp.arctan2(diff[..., 0], diff[..., 1])[..., None]  # radians, atan2(d_row, d_col)
    else:
        az = jnp.arctan2(diff[..., 1], diff[..., 2])
        el = jnp.arctan2(diff[..., 0], jnp.sqrt(diff[..., 1] ** 2 + diff[..., 2] ** 2))
        angle = jnp.stack([az, el], -1)
    return {
        "agent_pos": posf,
        "goal_pos": goalf,
        "goal_dir": diff,
        "goal_dir_unit": unit,
        "goal_dist": dist,
        "goal_dist_norm": dist / jnp.maximum(diag, 1.0),
        "goal_angle": angle,
        "rays": ray,
        "valid_moves": valid,
        "local_view": local,
    }


def step_features(
    occupancy,
    positions,
    goal,
    *,
    view: int = 5,
    movement: MovementModel = MOVINGAI,
) -> dict:
    """Per-step features of PathBench's generator at given agent positions.

    Args:
      occupancy: ``bool[B, *S]``; True = blocked (the global map feature is this array).
      positions: ``int[B, T, nd]`` agent cells (e.g. a trajectory's ``cells``).
      goal: ``int[B, nd]``.
      view: odd side ``k`` of the local ``k x k`` (``k^3`` in 3D) view; outside is blocked.
      movement: the movement model of ``valid_moves``.

    Returns:
      dict of ``[B, T, ...]`` float32/bool arrays named in :data:`FEATURE_NAMES`:
      ``agent_pos, goal_pos, goal_dir`` (goal - agent) ``[.., nd]``; ``goal_dir_unit``;
      ``goal_dist`` and ``goal_dist_norm`` (Euclidean, raw and divided by the map diagonal)
      ``[.., 1]``; ``goal_angle`` ``[.., 1]`` in 2D (atan2(d_row, d_col)), ``[.., 2]`` in 3D
      (azimuth, elevation); ``rays`` ``[.., R]`` obstacle distances; ``valid_moves``
      ``bool[.., K]``; ``local_view`` ``bool[.., k, k]``.
    """
    occ, nd, positions, goal = _check_positions(occupancy, positions, goal)
    if view < 1 or view % 2 == 0:
        raise ValueError(f"view: must be a positive odd window side, got {view}")
    return _features(occ, positions, goal, int(view), as_movement(movement).resolve(nd))


def _check_positions(occupancy, positions, goal):
    """``(occ, nd, positions int32, goal int32)``, checked against each other (naming the argument)."""
    occ = check_occupancy(occupancy)
    nd = occ.ndim - 1
    positions = jnp.asarray(positions, jnp.int32)
    goal = jnp.asarray(goal, jnp.int32)
    if positions.ndim != 3 or positions.shape[0] != occ.shape[0] or positions.shape[2] != nd:
        raise ValueError(f"positions: expected int[B={occ.shape[0]}, T, nd={nd}], got {tuple(positions.shape)}")
    if goal.shape != (occ.shape[0], nd):
        raise ValueError(f"goal: expected shape [B={occ.shape[0]}, nd={nd}], got {tuple(goal.shape)}")
    return occ, nd, positions, goal


def _gather_cells(table, cells):
    """``table[b, *cells[b, t]]`` for ``table: [B, *S, C]``, ``cells: int[B, T, nd]`` -> ``[B, T, C]``."""
    nd = cells.shape[-1]
    b = jnp.arange(table.shape[0])[:, None]
    idx = tuple(jnp.clip(cells[..., i], 0, table.shape[1 + i] - 1) for i in range(nd))
    return table[(b,) + idx]


@partial(jax.jit, static_argnames=("movement", "ray_clip"))
def _sequence_features(occ, positions, goal, movement, ray_clip):
    legal = legal_moves(occ, movement=movement)
    rays = clipped_ray_distances(occ, math.ceil(ray_clip))  # the features clip them there anyway
    return sequence_feature_vector(_gather_cells(rays, positions), _gather_cells(legal, positions), positions,
                                   goal[:, None, :], occ.shape[1:], ray_clip=ray_clip)


def sequence_features(occupancy, positions, goal, *, movement: MovementModel = MOVINGAI, ray_clip: float = 16.0) -> jax.Array:
    """The LSTM planners' per-step input at given agent cells (:func:`sequence_feature_vector`).

    Args:
      occupancy: ``bool[B, *S]``; True = blocked.
      positions: ``int[B, T, nd]`` agent cells (a trajectory's ``cells``).
      goal: ``int[B, nd]``.
      movement: the movement model of the legal-move flags.
      ray_clip: see :func:`sequence_feature_vector`.

    Returns:
      ``float32[B, T, F]``.
    """
    occ, nd, positions, goal = _check_positions(occupancy, positions, goal)
    if not ray_clip > 0:
        raise ValueError(f"ray_clip: must be > 0, got {ray_clip}")
    return _sequence_features(occ, positions, goal, as_movement(movement).resolve(nd), float(ray_clip))


def trajectory_labels(labels, cells, mask) -> jax.Array:
    """The multi-hot optimal moves at each step of trajectories.

    Args:
      labels: ``bool[B, *S, K]`` dense labels (:func:`dense_labels`).
      cells: ``int[B, T, nd]`` the cell of each step (a trajectory's ``cells[:, :-1]``).
      mask: ``bool[B, T]`` real steps.

    Returns:
      ``bool[B, T, K]``: ``labels`` at each step's cell, all False on padding.
    """
    labels = jnp.asarray(labels, bool)
    cells = jnp.asarray(cells, jnp.int32)
    mask = jnp.asarray(mask, bool)
    nd = cells.shape[-1] if cells.ndim == 3 else -1
    if cells.ndim != 3 or labels.ndim != nd + 2 or labels.shape[0] != cells.shape[0]:
        raise ValueError(f"cells: expected int[B={labels.shape[0]}, T, nd={labels.ndim - 2}], got {tuple(cells.shape)}")
    if mask.shape != cells.shape[:2]:
        raise ValueError(f"mask: expected bool{list(cells.shape[:2])}, got {tuple(mask.shape)}")
    return _gather_cells(labels, cells) & mask[..., None]


def sequence_labels(occupancy, start, goal, *, max_len: int, movement: MovementModel = MOVINGAI, tol: float = DEFAULT_TOL) -> dict:
    """Optimal trajectories with the tied-optimal move set at every step, padded with masks.

    Args:
      occupancy: ``bool[B, *S]``; start, goal: ``int[B, nd]``.
      max_len: static number of steps (longer trajectories are cut, ``reached`` False).
      movement, tol: as :func:`dense_labels`.

    Returns:
      :func:`optimal_trajectories`' dict plus ``step_labels: bool[B, max_len, K]`` (the
      optimal moves at each step's cell, all False on padding), ``legal: bool[B, max_len,
      K]`` and ``cost_to_go: float32[B, *S]``.
    """
    occ = check_occupancy(occupancy)
    movement = as_movement(movement).resolve(occ.ndim - 1)
    d = cost_to_go(occ, goal, movement=movement)
    lab = dense_labels(occ, d, movement=movement, tol=tol)
    t = optimal_trajectories(lab, start, goal, max_len=max_len, movement=movement)
    cells = t["cells"][:, :-1]
    t["step_labels"] = trajectory_labels(lab, cells, t["mask"])
    t["legal"] = _gather_cells(legal_moves(occ, movement=movement), cells) & t["mask"][..., None]
    t["cost_to_go"] = d
    return t
