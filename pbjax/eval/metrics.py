"""The nine metrics of DESIGN.md §5, batched in JAX for grid and continuous paths, 2D and 3D.

One implementation for every planner: success is judged here from the path alone (never taken
from the planner), the path deviation uses the exact optimum under the same movement model
(a Dijkstra distance field from the start), and the clearance uses an exact Euclidean distance
transform. Time and max memory are measured by the runner (:func:`pbjax.eval.benchmark`) and
passed in.

Legality, per problem:

- a path whose valid waypoints are all integer cells and whose steps are all unit moves
  (``|d|_inf <= 1``) is a *grid path* and is checked with the move rule of the given
  :class:`pbjax.moves.MovementModel` (:func:`pbjax.grid.step_ok`; MovingAI by default);
- any other path is *continuous*: every segment, rasterised by the supercover rule of
  :func:`pbjax.moves.segment_cells`, must touch only free cells.

The plain numpy checkers ``pbjax.moves.path_is_legal`` / ``continuous_path_is_legal`` are the
reference these kernels are tested against.

Distance left (failures): the Euclidean distance to the goal from the last point the path
legally reached, the last waypoint of its longest collision-free prefix (the start when the
path is empty or its first waypoint is blocked); a path that runs through a wall onto the goal
is not "0 away".

Costs: ``path_length`` is always the Euclidean length (DESIGN.md §5), summed on the host in
float64. The deviation compares
``path_cost``, the path's cost under the movement model, with ``optimal``, the exact optimum
under it. With Euclidean costs (the default) ``path_cost`` equals ``path_length``; with
``unit_cost`` (the GPPN paper's model) both count moves: a segment ``d`` costs
``max(|d|_inf, |d|_1 / m)`` (``m`` = the most non-zero components of a move: 2 when
8-connected), the fewest moves that cover it, which is 1 for every non-zero move of a grid
path and 0 for a repeated waypoint.
"""

from __future__ import annotations

import itertools
import math
from functools import partial
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from pbjax.grid import blocked_at, distance_field, gather_cells, step_ok
from pbjax.grid.legal import MAX_NONZERO
from pbjax.moves import MovementModel, as_movement
from pbjax.types import PlanResult, Problems, validate_result

__all__ = ["METRICS", "metrics", "optimal_lengths", "clearance_field"]

#: The metric columns, in the order of DESIGN.md §5.
METRICS = (
    "success",
    "path_length",
    "distance_left",
    "time",
    "path_deviation",
    "search_space",
    "max_memory",
    "obstacle_clearance",
    "smoothness",
)

_START_TOL = 1e-4  # float32 start check (the reference uses 1e-6 in float64)
_GOAL_TOL = 0.5  # continuous paths must end within half a cell of the goal
_EPS = 1e-5  # on-a-cell-boundary tolerance of the supercover rule in float32
_CLEARANCE_STEP = 0.5  # clearance is sampled every <= 0.5 cell along the path
_LENGTH_RTOL = 1e-5  # relative float32 tolerance of a path length against the optimum


def optimal_lengths(problems: Problems, *, movement: Optional[MovementModel] = None) -> jax.Array:
    """Exact optimal cost from start to goal: ``float32[B]`` (inf if none).

    The :func:`pbjax.grid.distance_field` under ``movement`` (MovingAI by default): the
    shortest length in cells, or the fewest moves with ``movement.unit_cost``.
    """
    field = distance_field(problems.occupancy, problems.start, movement=as_movement(movement))
    return gather_cells(field, problems.goal).astype(jnp.float32)


def clearance_field(problems: Problems) -> jax.Array:
    """Euclidean distance of every cell centre to the nearest blocked cell, one field per map
    of the table: ``float32[M, *S]`` like ``problems.maps`` (``[B, *S]`` for one map per
    problem). Problems that share a map share its field."""
    from pbjax.edt import distance_transform

    return distance_transform(problems.maps).astype(jnp.float32)


# --------------------------------------------------------------------------------------------
# kernels for one problem (vmapped below)


def _corner_masks(nd: int) -> jax.Array:
    """``int32[2**nd, nd]``: every 0/1 choice per axis (the corners of a move's sub-box)."""
    return jnp.asarray(list(itertools.product((0, 1), repeat=nd)), jnp.int32)


def _segment_costs(d, seglen, movement: MovementModel):
    """Cost of each segment ``d: float[..., nd]``: its Euclidean length ``seglen``, or with
    ``unit_cost`` the fewest moves covering it, ``max(|d|_inf, |d|_1 / m)``."""
    if not movement.unit_cost:
        return seglen
    a = jnp.abs(d)
    return jnp.maximum(jnp.max(a, axis=-1), jnp.sum(a, axis=-1) / float(MAX_NONZERO[movement.connectivity]))


def _deviation(cost, optimal, success):
    """``(cost - optimal) / optimal * 100`` on successes (0 when the optimum is 0), else NaN."""
    excess = cost - optimal
    # float32 sums of 1 / sqrt2 / sqrt3 steps differ from the optimum in the last bits: an
    # excess within float32 rounding of the length counts as optimal (deviation exactly 0)
    excess = jnp.where(jnp.abs(excess) <= _LENGTH_RTOL * jnp.maximum(optimal, 1.0), 0.0, excess)
    deviation = jnp.where(optimal > 0, excess / jnp.where(optimal > 0, optimal, 1.0) * 100.0, 0.0)
    return jnp.where(success & jnp.isfinite(optimal), deviation, jnp.nan)


def _grid_eval(packed, path, plen, seg_valid, seglen, *, movement: MovementModel, k: int):
    """Move-rule legality and clearance of a grid path (integer waypoints, unit steps).

    ``packed`` is the distance transform with blocked cells set to -1, so one gather of a
    move's sub-box corners gives both the legality (no corner cutting: every corner free) and
    the clearance samples, which all lie inside that box: multilinear interpolation there
    needs only its corners.

    Returns:
      ``(legal, clearance, reach)``: ``reach`` is the index of the last waypoint of the path's
      longest legal prefix (-1 when the first waypoint is blocked).
    """
    nd = packed.ndim
    shape = jnp.asarray(packed.shape, jnp.int32)
    cells = jnp.round(path).astype(jnp.int32)  # [L, nd]
    a, b = cells[:-1], cells[1:]
    d = b - a  # [L-1, nd]
    masks = _corner_masks(nd)  # [M, nd], row 0 = a, row M-1 = a + d
    corners = a[:, None, :] + masks[None] * d[:, None, :]  # the sub-box, [L-1, M, nd]

    def gather(c):
        """(blocked, clearance) at cells ``c``; outside is blocked, its clearance clamped in."""
        inside = jnp.all((c >= 0) & (c < shape), axis=-1)
        v = packed[tuple(jnp.clip(c[..., j], 0, packed.shape[j] - 1) for j in range(nd))]
        return ~inside | (v < 0), jnp.maximum(v, 0.0)

    blocked, vals = gather(corners)  # [L-1, M]
    first_ok = ~gather(cells[0])[0]
    bad = seg_valid & ~step_ok(d, blocked, movement)
    legal = first_ok & ~jnp.any(bad)
    reach = _reach(first_ok, bad, plen)

    # clearance: n = ceil(len / 0.5) samples at t = j / n on every non-zero step, plus the end
    n = jnp.where(seg_valid & (seglen > 0), jnp.ceil(seglen / _CLEARANCE_STEP - 1e-6), 0.0)
    n = jnp.minimum(n, float(k))
    j = jnp.arange(k, dtype=jnp.float32)
    use = j[None, :] < n[:, None]  # [L-1, k]
    t = j[None, :] / jnp.maximum(n[:, None], 1.0)
    w = t[..., None] * jnp.abs(d).astype(jnp.float32)[:, None, :]  # [L-1, k, nd]
    weight = jnp.prod(jnp.where(masks[None, None] == 1, w[:, :, None, :], 1.0 - w[:, :, None, :]), axis=-1)  # [L-1, k, M]
    samples = jnp.sum(weight * vals[:, None, :], axis=-1)
    end = gather(cells[jnp.maximum(plen - 1, 0)])[1]
    total = jnp.sum(jnp.where(use, samples, 0.0)) + end
    clearance = jnp.where(plen > 0, total / (jnp.sum(use) + 1), jnp.nan)
    return legal, clearance, reach


def _reach(first_ok, bad, plen):
    """Index of the last waypoint before the first illegal segment (``bad: bool[L-1]``), or
    ``plen - 1`` when none is; -1 when the first waypoint itself is blocked."""
    first_bad = jnp.min(jnp.where(bad, jnp.arange(bad.shape[0]), bad.shape[0]))
    return jnp.where(first_ok & (plen > 0), jnp.minimum(first_bad, jnp.maximum(plen - 1, 0)), -1)


def _supercover_blocked(occ, a, b, *, cap: int):
    """Whether the supercover of segment ``a -> b`` (``float[nd]``) touches a blocked cell.

    Samples every boundary crossing (up to ``cap`` per axis, enough for any segment that
    stays inside the map) and the middle of every interval between them; at a sample lying on
    cell boundaries every cell meeting there is checked (as ``pbjax.moves.segment_cells``).
    """
    nd = occ.ndim
    d = b - a
    j = jnp.arange(cap, dtype=jnp.float32)
    ts = [jnp.zeros((1,), jnp.float32), jnp.ones((1,), jnp.float32)]
    for k in range(nd):
        up = jnp.ceil(a[k] - 0.5 - _EPS) + 0.5 + j
        down = jnp.floor(a[k] + 0.5 + _EPS) - 0.5 - j
        x = jnp.where(d[k] > 0, up, down)
        safe = jnp.where(d[k] == 0, 1.0, d[k])
        t = (x - a[k]) / safe
        ok = (d[k] != 0) & (t >= -_EPS) & (t <= 1.0 + _EPS)
        ts.append(jnp.where(ok, jnp.clip(t, 0.0, 1.0), 0.0))
    ts = jnp.sort(jnp.concatenate(ts))
    samples = jnp.concatenate([ts, 0.5 * (ts[:-1] + ts[1:])])  # [S]
    pts = a[None, :] + samples[:, None] * d[None, :]  # [S, nd]
    r = pts + 0.5
    f = jnp.round(r)
    on_boundary = jnp.abs(r - f) <= _EPS
    lo = jnp.where(on_boundary, f - 1, jnp.floor(r)).astype(jnp.int32)
    hi = jnp.where(on_boundary, f, jnp.floor(r)).astype(jnp.int32)
    masks = _corner_masks(nd)  # [M, nd]
    cells = jnp.where(masks[None] == 1, hi[:, None, :], lo[:, None, :])  # [S, M, nd]
    return jnp.any(blocked_at(occ, cells))


def _continuous_legal(occ, path, seg_valid, plen, *, cap: int):
    """Supercover check of a continuous path (the first point, then every valid segment):
    ``(legal, reach)`` as in :func:`_grid_eval`."""
    first_ok = ~_supercover_blocked(occ, path[0], path[0], cap=1)
    bad = jax.vmap(partial(_supercover_blocked, occ, cap=cap))(path[:-1], path[1:]) & seg_valid
    return first_ok & ~jnp.any(bad), _reach(first_ok, bad, plen)


def _interp(field, pts):
    """Multilinear interpolation of ``field: float[*S]`` at ``pts: float[N, nd]`` (clamped)."""
    nd = field.ndim
    hi_idx = jnp.asarray(field.shape, jnp.float32) - 1
    p = jnp.clip(pts, 0.0, hi_idx)
    base = jnp.clip(jnp.floor(p), 0.0, jnp.maximum(hi_idx - 1, 0.0))
    w = p - base
    base = base.astype(jnp.int32)
    out = jnp.zeros(pts.shape[0], jnp.float32)
    for corner in itertools.product((0, 1), repeat=nd):
        c = jnp.asarray(corner, jnp.int32)
        idx = jnp.minimum(base + c, jnp.asarray(field.shape, jnp.int32) - 1)
        weight = jnp.prod(jnp.where(c == 1, w, 1.0 - w), axis=-1)
        out = out + weight * field[tuple(idx[:, k] for k in range(nd))]
    return out


def _clearance(edt, path, plen, seg_valid, seglen, *, k: int):
    """Mean interpolated EDT over points every <= 0.5 cell along the path (NaN if empty)."""
    n = jnp.where(seg_valid & (seglen > 0), jnp.ceil(seglen / _CLEARANCE_STEP - 1e-6), 0.0)
    n = jnp.minimum(n, float(k))  # k is chosen on the host to cover the longest segment
    j = jnp.arange(k, dtype=jnp.float32)
    use = j[None, :] < n[:, None]  # [L-1, k]
    t = j[None, :] / jnp.maximum(n[:, None], 1.0)
    a, d = path[:-1], path[1:] - path[:-1]
    pts = a[:, None, :] + t[..., None] * d[:, None, :]  # [L-1, k, nd]
    vals = _interp(edt, pts.reshape(-1, path.shape[-1])).reshape(use.shape)
    last = path[jnp.maximum(plen - 1, 0)]
    total = jnp.sum(jnp.where(use, vals, 0.0)) + _interp(edt, last[None])[0]
    count = jnp.sum(use) + 1
    return jnp.where(plen > 0, total / count, jnp.nan)


def _smoothness(path, seg_valid, seglen):
    """Mean turning angle in degrees between consecutive non-zero segments (0 if none)."""
    d = path[1:] - path[:-1]
    nz = seg_valid & (seglen > 1e-6)
    u = d / jnp.where(nz, seglen, 1.0)[:, None]
    idx = jnp.arange(d.shape[0])
    last_nz = jax.lax.cummax(jnp.where(nz, idx, -1))
    prev = jnp.concatenate([jnp.full((1,), -1, last_nz.dtype), last_nz[:-1]])
    has_prev = nz & (prev >= 0)
    v = u[jnp.maximum(prev, 0)]
    # arccos(u . v) written as 2 atan2(|u - v|, |u + v|): exact near 0 and 180 degrees in float32
    ang = jnp.degrees(2.0 * jnp.arctan2(jnp.linalg.norm(u - v, axis=-1), jnp.linalg.norm(u + v, axis=-1)))
    cnt = jnp.sum(has_prev)
    return jnp.where(cnt > 0, jnp.sum(jnp.where(has_prev, ang, 0.0)) / jnp.maximum(cnt, 1), 0.0)


def _one(occ, start, goal, path, plen, visited, edt, res, optimal, *, movement, cap, k, has_visited):
    L = path.shape[0]
    path = path.astype(jnp.float32)
    wp_valid = jnp.arange(L) < plen
    seg_valid = jnp.arange(L - 1) + 1 < plen
    d = path[1:] - path[:-1]
    seglen = jnp.sqrt(jnp.sum(d * d, axis=-1))
    length = jnp.sum(jnp.where(seg_valid, seglen, 0.0))
    cost = jnp.sum(jnp.where(seg_valid, _segment_costs(d, seglen, movement), 0.0))
    start_f = start.astype(jnp.float32)
    goal_f = goal.astype(jnp.float32)
    last = jnp.where(plen > 0, path[jnp.maximum(plen - 1, 0)], start_f)

    integer = jnp.all((path == jnp.round(path)) | ~wp_valid[:, None])
    unit = jnp.all((jnp.max(jnp.abs(d), axis=-1) <= 1.0) | ~seg_valid)
    is_grid = integer & unit
    packed = jnp.where(occ, -1.0, edt)
    legal, clearance, reach = _grid_eval(packed, path, plen, seg_valid, seglen, movement=movement, k=k)
    if cap > 0:  # some path of the batch is continuous: the general rules for those
        c_legal, c_reach = _continuous_legal(occ, path, seg_valid, plen, cap=cap)
        legal = jnp.where(is_grid, legal, c_legal)
        reach = jnp.where(is_grid, reach, c_reach)
        clearance = jnp.where(is_grid, clearance, _clearance(edt, path, plen, seg_valid, seglen, k=k))
    starts = jnp.linalg.norm(path[0] - start_f) <= _START_TOL
    ends = jnp.linalg.norm(last - goal_f) <= _GOAL_TOL + _EPS
    success = (plen > 0) & starts & ends & legal
    # distance left: from the last point the robot legally reached (the start if none)
    reached = jnp.where(reach >= 0, path[jnp.maximum(reach, 0)], start_f)
    left = jnp.linalg.norm(reached - goal_f)
    deviation = _deviation(cost, optimal, success)
    cost_scale = 1.0 if movement.unit_cost else res  # moves are counted, lengths scaled
    if has_visited:
        free = ~occ
        search = jnp.sum(visited & free) / jnp.maximum(jnp.sum(free), 1) * 100.0
    else:
        search = jnp.nan
    return dict(
        success=success,
        path_length=length * res,
        distance_left=jnp.where(success, 0.0, left * res),
        path_deviation=deviation,
        search_space=jnp.asarray(search, jnp.float32),
        obstacle_clearance=clearance * res,
        smoothness=_smoothness(path, seg_valid, seglen),
        optimal=optimal * cost_scale,
        path_cost=cost * cost_scale,
        grid_path=is_grid,
    )


@partial(jax.jit, static_argnames=("movement", "cap", "k", "has_visited"))
def _metrics_kernel(maps, rows, start, goal, path, plen, visited, edt, res, optimal, *, movement, cap, k, has_visited):
    """The per-problem kernel :func:`_one` vmapped over the batch; ``maps`` and ``edt`` are
    tables indexed by ``rows: int32[B]`` (None: one row per problem)."""
    occ, edt = (maps, edt) if rows is None else (maps[rows], edt[rows])
    fn = partial(_one, movement=movement, cap=cap, k=k, has_visited=has_visited)
    vis_axis = 0 if has_visited else None
    return jax.vmap(fn, in_axes=(0, 0, 0, 0, 0, vis_axis, 0, 0, 0))(occ, start, goal, path, plen, visited, edt, res, optimal)


@partial(jax.jit, static_argnames=("movement", "total", "k", "has_visited"))
def _flat_grid_kernel(maps, rows, start, goal, path, plen, visited, edt, res, optimal, *, movement, total, k, has_visited):
    """All metrics for a batch of grid paths, with the segments of all paths laid end to end.

    Paths are padded to the batch's longest one; laying the ``total`` valid segments out flat
    (``prob[f]`` = the problem of flat segment ``f``) and reducing per problem with
    ``segment_sum`` does work proportional to the real path lengths, not to ``B x L``.
    Same definitions as the per-problem kernel (:func:`_one`), which the tests check against
    the numpy reference too. ``maps`` and ``edt`` are tables read at row ``rows[p]`` for
    problem ``p`` (``rows`` None: row ``p``), so no map is copied per problem.
    """
    b, L, nd = path.shape
    path = path.astype(jnp.float32)
    occ = maps
    row = (lambda pid: pid) if rows is None else (lambda pid: rows[pid])
    shape = jnp.asarray(occ.shape[1:], jnp.int32)
    nseg = jnp.maximum(plen - 1, 0)
    csum = jnp.cumsum(nseg)
    f = jnp.arange(total)
    prob = jnp.minimum(jnp.searchsorted(csum, f, side="right"), b - 1)
    valid = f < csum[-1]
    i = jnp.clip(f - (csum - nseg)[prob], 0, L - 2)
    pa, pb = path[prob, i], path[prob, i + 1]  # [T, nd]
    d = pb - pa
    seglen = jnp.sqrt(jnp.sum(d * d, axis=-1))
    ca = jnp.round(pa).astype(jnp.int32)
    di = jnp.round(pb).astype(jnp.int32) - ca
    masks = _corner_masks(nd)
    corners = ca[:, None, :] + masks[None] * di[:, None, :]  # [T, M, nd]
    packed = jnp.where(occ, -1.0, edt)

    def gather(pid, c):
        inside = jnp.all((c >= 0) & (c < shape), axis=-1)
        v = packed[(row(pid),) + tuple(jnp.clip(c[..., j], 0, occ.shape[j + 1] - 1) for j in range(nd))]
        return ~inside | (v < 0), jnp.maximum(v, 0.0)

    blocked, vals = gather(prob[:, None], corners)  # [T, M]
    bad = valid & ~step_ok(di, blocked, movement)
    seg = partial(jax.ops.segment_sum, segment_ids=prob, num_segments=b)
    pid = jnp.arange(b)
    first = jnp.round(path[:, 0]).astype(jnp.int32)
    last_i = jnp.maximum(plen - 1, 0)
    last_cell = jnp.round(path[pid, last_i]).astype(jnp.int32)
    first_ok = ~gather(pid, first)[0]
    legal = first_ok & (seg(bad.astype(jnp.int32)) == 0)
    first_bad = jax.ops.segment_min(jnp.where(bad, i, L), prob, num_segments=b)
    reach = jnp.where(first_ok & (plen > 0), jnp.minimum(first_bad, last_i), -1)

    length = seg(jnp.where(valid, seglen, 0.0))
    cost = seg(jnp.where(valid, _segment_costs(d, seglen, movement), 0.0))
    # clearance samples (as in _grid_eval)
    n = jnp.where(valid & (seglen > 0), jnp.minimum(jnp.ceil(seglen / _CLEARANCE_STEP - 1e-6), float(k)), 0.0)
    j = jnp.arange(k, dtype=jnp.float32)
    use = j[None, :] < n[:, None]
    t = j[None, :] / jnp.maximum(n[:, None], 1.0)
    w = t[..., None] * jnp.abs(di).astype(jnp.float32)[:, None, :]
    weight = jnp.prod(jnp.where(masks[None, None] == 1, w[:, :, None, :], 1.0 - w[:, :, None, :]), axis=-1)
    samples = jnp.sum(weight * vals[:, None, :], axis=-1)
    ctotal = seg(jnp.sum(jnp.where(use, samples, 0.0), axis=1)) + gather(pid, last_cell)[1]
    ccount = seg(jnp.sum(use, axis=1)) + 1
    clearance = jnp.where(plen > 0, ctotal / ccount, jnp.nan)
    # smoothness: turning angle to the previous non-zero segment of the same path
    nz = valid & (seglen > 1e-6)
    u = d / jnp.where(nz, seglen, 1.0)[:, None]
    last_nz = jax.lax.cummax(jnp.where(nz, f, -1))
    prev = jnp.concatenate([jnp.full((1,), -1, last_nz.dtype), last_nz[:-1]])
    has_prev = nz & (prev >= 0) & (prob[jnp.maximum(prev, 0)] == prob)
    v = u[jnp.maximum(prev, 0)]
    ang = jnp.degrees(2.0 * jnp.arctan2(jnp.linalg.norm(u - v, axis=-1), jnp.linalg.norm(u + v, axis=-1)))
    turns = seg(has_prev.astype(jnp.int32))
    smooth = jnp.where(turns > 0, seg(jnp.where(has_prev, ang, 0.0)) / jnp.maximum(turns, 1), 0.0)

    start_f, goal_f = start.astype(jnp.float32), goal.astype(jnp.float32)
    last = jnp.where((plen > 0)[:, None], path[pid, last_i], start_f)
    starts = jnp.linalg.norm(path[:, 0] - start_f, axis=-1) <= _START_TOL
    ends = jnp.linalg.norm(last - goal_f, axis=-1) <= _GOAL_TOL + _EPS
    success = (plen > 0) & starts & ends & legal
    reached = jnp.where((reach >= 0)[:, None], path[pid, jnp.maximum(reach, 0)], start_f)
    left = jnp.linalg.norm(reached - goal_f, axis=-1)
    deviation = _deviation(cost, optimal, success)
    cost_scale = 1.0 if movement.unit_cost else res
    if has_visited:
        axes = tuple(range(1, occ.ndim))
        free = ~occ if rows is None else ~occ[rows]
        search = jnp.sum(visited & free, axis=axes) / jnp.maximum(jnp.sum(free, axis=axes), 1) * 100.0
    else:
        search = jnp.full((b,), jnp.nan)
    return dict(
        success=success,
        path_length=length * res,
        distance_left=jnp.where(success, 0.0, left * res),
        path_deviation=deviation,
        search_space=search.astype(jnp.float32),
        obstacle_clearance=clearance * res,
        smoothness=smooth,
        optimal=optimal * cost_scale,
        path_cost=cost * cost_scale,
        grid_path=jnp.ones((b,), bool),
    )


@jax.jit
def _scan_paths(path, plen):
    """Host-side sizing: (any continuous path, longest |d_k| and longest segment length)."""
    path = path.astype(jnp.float32)
    L = path.shape[1]
    wp_valid = jnp.arange(L)[None] < plen[:, None]
    seg_valid = jnp.arange(L - 1)[None] + 1 < plen[:, None]
    d = path[:, 1:] - path[:, :-1]
    absd = jnp.max(jnp.abs(d), axis=-1)
    integer = jnp.all((path == jnp.round(path)) | ~wp_valid[..., None], axis=(1, 2))
    unit = jnp.all((absd <= 1.0) | ~seg_valid, axis=1)
    max_abs = jnp.max(jnp.where(seg_valid, absd, 0.0), initial=0.0)
    max_len = jnp.max(jnp.where(seg_valid, jnp.linalg.norm(d, axis=-1), 0.0), initial=0.0)
    return jnp.any(~(integer & unit)), max_abs, max_len


def _length64(path, plen, res) -> np.ndarray:
    """Euclidean path lengths ``float64[B]`` (x resolution), summed on the host in float64:
    a float32 sum of thousands of 1 / sqrt 2 steps drifts in its last digits."""
    p = np.asarray(jax.device_get(path), np.float64)
    n = np.asarray(jax.device_get(plen))
    seg = np.sqrt(np.sum(np.diff(p, axis=1) ** 2, axis=-1))  # [B, L-1]
    valid = np.arange(seg.shape[1])[None] + 1 < n[:, None]
    return np.where(valid, seg, 0.0).sum(axis=1) * np.asarray(jax.device_get(res), np.float64)


def _bucket(n: int) -> int:
    """Next power of two (>= 1), so the static caps take few distinct values."""
    return 1 << max(0, math.ceil(math.log2(max(n, 1))))


def metrics(
    problems: Problems,
    result: PlanResult,
    *,
    movement: Optional[MovementModel] = None,
    optimal=None,
    clearance=None,
    time_s=None,
    memory_mb=None,
) -> dict:
    """All nine metrics of DESIGN.md §5 for a batch, computed in JAX.

    Args:
      problems: the batch (maps: ``bool[M, *S]``, True = blocked).
      result: the planner's ``PlanResult`` (``path: float[B, L, nd]``, ``path_len: int[B]``).
      movement: the :class:`pbjax.moves.MovementModel` grid paths are checked under and the
        optimum and ``path_cost`` are computed with (DESIGN.md §3); default MovingAI
        (8 / 26-connected, no corner cutting, Euclidean costs).
      optimal: ``float[B]`` optimal costs under ``movement`` in cells (moves with
        ``unit_cost``; inf = unreachable), e.g. from :func:`optimal_lengths` computed once for
        several planners; default: computed here.
      clearance: ``float[M, *S]`` Euclidean distance transform of every map of the table,
        like ``problems.maps`` (:func:`clearance_field`); default: computed here.
      time_s: planning seconds per problem (scalar or ``float[B]``) measured by the runner;
        NaN when not given.
      memory_mb: max memory per problem in MB measured by the runner; NaN when not given.

    Returns:
      dict of ``[B]`` arrays: ``success`` (bool), ``path_length`` (Euclidean, float64),
      ``distance_left`` (from the last legally reached point),
      ``time``, ``path_deviation`` (% excess of ``path_cost`` over ``optimal``; NaN unless
      successful), ``search_space`` (% of free cells; NaN when ``visited`` is None),
      ``max_memory``, ``obstacle_clearance``, ``smoothness`` (degrees), plus ``optimal`` (the
      optimal cost), ``path_cost`` (the path's cost under ``movement``; equal to
      ``path_length`` with Euclidean costs) and ``grid_path`` (which legality rule applied).
      Lengths and clearance are in cells x resolution; with ``unit_cost``, ``optimal`` and
      ``path_cost`` are numbers of moves.

    Example (a learned planner trained under the GPPN paper's model, judged under it)::

        m = metrics(problems, result, movement=MovementModel(corner_cutting=True, unit_cost=True))
        m["success"], m["path_cost"], m["path_deviation"]  # moves, % over the fewest moves
    """
    validate_result(result, problems)
    mm = as_movement(movement).resolve(problems.ndim)
    b = problems.batch_size
    if optimal is None:
        optimal = optimal_lengths(problems, movement=mm)
    optimal = jnp.asarray(optimal, jnp.float32)
    if optimal.shape != (b,):
        raise ValueError(f"optimal: expected float[B={b}], got shape {tuple(optimal.shape)}")
    if clearance is None:
        clearance = clearance_field(problems)
    clearance = jnp.asarray(clearance, jnp.float32)
    rows = problems.map_index
    if rows is not None and clearance.shape == (b,) + problems.shape and b != problems.num_maps:
        rows = None  # one field per problem for a shared batch: read the maps per problem
        maps = problems.occupancy
    else:
        maps = problems.maps
        if clearance.shape != problems.maps.shape:
            raise ValueError(f"clearance: expected float{list(problems.maps.shape)} (one field per map of the "
                             f"table, see clearance_field), got {tuple(clearance.shape)}")
    path = jnp.asarray(result.path, jnp.float32)
    plen = jnp.asarray(result.path_len, jnp.int32)
    # planners pad paths to a worst-case cap (often H * W); only the longest valid path of the
    # batch matters, so cut the padding (bucketed to a power of two: few distinct shapes)
    longest = int(jax.device_get(jnp.max(plen, initial=0)))
    keep = min(path.shape[1], _bucket(max(longest, 2)))
    plen = jnp.minimum(plen, path.shape[1])
    path = path[:, :keep]
    if path.shape[1] < 2:  # a one-waypoint buffer: pad so every kernel has a segment axis
        path = jnp.concatenate([path, path[:, -1:]], axis=1)
    any_cont, max_abs, max_len = (np.asarray(x) for x in jax.device_get(_scan_paths(path, plen)))
    cap = 0
    if bool(any_cont):
        cap = min(_bucket(int(math.ceil(float(max_abs))) + 2), max(problems.shape) + 2)
    k = _bucket(int(math.ceil(float(max_len) / _CLEARANCE_STEP)) + 1)
    has_visited = result.visited is not None
    visited = result.visited if has_visited else jnp.zeros((), bool)
    kernel = partial(_metrics_kernel, cap=int(cap))
    if cap == 0:  # every path is a grid path: the flat kernel, work ~ the real path lengths
        n_seg = int(jax.device_get(jnp.sum(jnp.maximum(plen - 1, 0))))
        kernel = partial(_flat_grid_kernel, total=_bucket(max(n_seg, 1)))
    out = kernel(
        maps,
        rows,
        problems.start,
        problems.goal,
        path,
        plen,
        visited,
        clearance,
        problems.resolution,
        optimal,
        movement=mm,
        k=int(k),
        has_visited=has_visited,
    )
    length = _length64(path, plen, problems.resolution)
    out["path_length"] = length
    if not mm.unit_cost:  # Euclidean costs: the cost is the length, in float64 too
        out["path_cost"] = length
    nan = jnp.full((b,), jnp.nan, jnp.float32)
    out["time"] = nan if time_s is None else jnp.broadcast_to(jnp.asarray(time_s, jnp.float32), (b,))
    out["max_memory"] = nan if memory_mb is None else jnp.broadcast_to(jnp.asarray(memory_mb, jnp.float32), (b,))
    return {name: out[name] for name in METRICS + ("optimal", "path_cost", "grid_path")}
