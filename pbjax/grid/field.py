"""Exact distance fields on occupancy grids and path extraction by descent.

The movement model is a :class:`pbjax.moves.MovementModel` (DESIGN.md §3): 8-connected in 2D /
26-connected in 3D by default (4 / 6 / 18 as options), step cost = Euclidean length of the move
(or 1 with ``unit_cost``: breadth-first step counts), no corner cutting unless ``corner_cutting``.

Algorithm (``distance_field``): Gauss-Seidel *fast sweeping*. The batch is laid out
batch-minor (``[*S, B]``, so every operation is a wide vector operation over maps) and cut into
cache-sized chunks (``lax.map``). One *pass* sweeps every axis forwards and backwards; a sweep
visits the slices perpendicular to its axis in order and relaxes each slice from the slice
before it, which is already final for this sweep, so information crosses the whole map in one
sweep. Moves that stay inside a slice are handled by the sweeps along the other axes. Passes
repeat until a pass changes nothing (then the field is the exact fixed point of the Bellman
equations, i.e. the shortest-path costs), capped at ``prod(S)`` passes. Legality of every move
into every cell (target free, and with no corner cutting every cell of the move's sub-box free)
is precomputed once per map as a bit mask, so the sweeps never re-derive it.

Values are float32; costs of long paths accumulate float32 rounding (relative error ~1e-7 per
step). Callers that need an exact cost should sum the step lengths of the extracted path in
float64 (``pbjax.moves.path_cost``) - the path itself is a shortest path.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.grid.cells import check_cells as _check_cells
from pbjax.grid.cells import check_occupancy as _check_occupancy
from pbjax.grid.legal import incoming_move_bits
from pbjax.moves import MOVINGAI, MovementModel, as_movement, move_costs, moves, sweep_offsets

__all__ = ["distance_field", "descend", "default_chunk", "default_max_len"]

_INF = float("inf")


# ----------------------------------------------------------------------------------------------
# the sweeping kernel (batch-minor: arrays are [*S, C])


def _sweep(d, bits, axis, forward, mv, cost):
    """One Gauss-Seidel sweep of ``d`` (``f32[*S, C]``) along ``axis``."""
    nd = mv.shape[1]
    n = d.shape[axis]
    sign = 1 if forward else -1
    ks = [k for k in range(len(mv)) if mv[k][axis] == sign]
    other = [a for a in range(nd) if a != axis]
    slice_shape = tuple(d.shape[a] for a in other)
    pad = [(1, 1)] * (nd - 1) + [(0, 0)]

    def body(i, d):
        idx = i if forward else n - 1 - i
        prev = lax.dynamic_index_in_dim(d, idx - sign, axis, keepdims=False)
        cur = lax.dynamic_index_in_dim(d, idx, axis, keepdims=False)
        bt = lax.dynamic_index_in_dim(bits, idx, axis, keepdims=False)
        pp = jnp.pad(prev, pad, constant_values=_INF)
        new = cur
        for k in ks:
            o = [-int(mv[k][a]) for a in other]
            sl = tuple(slice(1 + oo, 1 + oo + s) for oo, s in zip(o, slice_shape))
            ok = (bt & (1 << k)) != 0
            new = jnp.minimum(new, jnp.where(ok, pp[sl] + cost[k], _INF))
        return lax.dynamic_update_index_in_dim(d, new, idx, axis)

    return lax.fori_loop(1, n, body, d)


def _field_chunk(free, src_onehot, mv, cost, corner_cutting, max_passes):
    """Distance field of one chunk: ``free: bool[*S, C]``, ``src_onehot: bool[*S, C]``."""
    nd = mv.shape[1]
    bits = incoming_move_bits(free, mv, corner_cutting, axis=0)
    d0 = jnp.where(src_onehot & free, 0.0, _INF).astype(jnp.float32)
    # Each sweep runs on a copy of the field transposed so that its axis leads: the slices it
    # visits are then contiguous (this matters most for big maps, where the chunk is 1 map).
    perms = [(a,) + tuple(x for x in range(nd) if x != a) + (nd,) for a in range(nd)]
    bits_t = [bits if a == 0 else jnp.transpose(bits, perms[a]) for a in range(nd)]

    def one_pass(state):
        d_old, _, it = state
        d = d_old
        for axis in range(nd):
            perm = perms[axis]
            dt = d if axis == 0 else jnp.transpose(d, perm)
            mvt = mv[:, list(perm[:-1])]
            for forward in (True, False):
                dt = _sweep(dt, bits_t[axis], 0, forward, mvt, cost)
            d = dt if axis == 0 else jnp.transpose(dt, tuple(np.argsort(perm)))
        return d, jnp.any(d < d_old), it + 1

    def cond(state):
        _, changed, it = state
        return changed & (it < max_passes)

    d, _, passes = lax.while_loop(cond, one_pass, (d0, jnp.array(True), jnp.int32(0)))
    return d, passes


@functools.partial(jax.jit, static_argnames=("movement", "chunk"))
def _distance_field_jit(occupancy, source, *, movement: MovementModel, chunk):
    b = occupancy.shape[0]
    shape = occupancy.shape[1:]
    nd = len(shape)
    mv = movement.moves(nd)
    corner_cutting = movement.corner_cutting
    cost = [float(np.float32(c)) for c in movement.costs(nd)]
    max_passes = int(np.prod(shape)) + 1
    nchunk = -(-b // chunk)
    bp = nchunk * chunk
    free = ~occupancy
    grids = jnp.stack(jnp.meshgrid(*[jnp.arange(n, dtype=jnp.int32) for n in shape], indexing="ij"), 0)
    onehot = jnp.all(grids[None] == source.reshape((b, nd) + (1,) * nd), axis=1)
    if bp != b:  # padding maps are all blocked: they converge in one pass
        free = jnp.concatenate([free, jnp.zeros((bp - b,) + shape, bool)], 0)
        onehot = jnp.concatenate([onehot, jnp.zeros((bp - b,) + shape, bool)], 0)
    perm = (0,) + tuple(range(2, nd + 2)) + (1,)  # [n, C, *S] -> [n, *S, C]
    free = free.reshape((nchunk, chunk) + shape).transpose(perm)
    onehot = onehot.reshape((nchunk, chunk) + shape).transpose(perm)

    def run(args):
        return _field_chunk(args[0], args[1], mv, cost, corner_cutting, max_passes)

    d, passes = lax.map(run, (free, onehot))
    inv = (0, nd + 1) + tuple(range(1, nd + 1))  # [n, *S, C] -> [n, C, *S]
    d = d.transpose(inv).reshape((bp,) + shape)[:b]
    return d, passes


def distance_field(
    occupancy,
    source,
    *,
    movement: MovementModel = MOVINGAI,
    chunk: int | None = None,
    return_passes: bool = False,
):
    """Exact shortest-path cost from ``source`` to every cell, for a batch of maps.

    Args:
      occupancy: ``bool[B, H, W]`` or ``bool[B, D, H, W]``; True = blocked.
      source: ``int32[B, nd]`` source cell of each map.
      movement: the movement model (``unit_cost``: breadth-first step counts, the wavefront
        planner's field).
      chunk: maps per cache-sized chunk (default: chosen from the map size).
      return_passes: also return ``int32[n_chunks]`` passes each chunk needed.

    Returns:
      ``float32[B, *S]`` cost of the cheapest legal path from the source to each cell; ``inf``
      for blocked and unreachable cells (everything, when the source is blocked or outside).
    """
    occ = _check_occupancy(occupancy)
    src = _check_cells(source, occ, "source")
    mm = as_movement(movement).resolve(occ.ndim - 1)
    if chunk is None:
        chunk = default_chunk(occ.shape[1:], occ.shape[0])
    d, passes = _distance_field_jit(occ, src, movement=mm, chunk=int(chunk))
    return (d, passes) if return_passes else d


def default_chunk(shape, batch: int) -> int:
    """Maps per chunk, at most ``batch``: 16 maps, and at most 2^18 cells (1 MiB of float32
    field), for small maps; 4 maps for maps of 2^16 cells or more (one map alone is too narrow a
    vector, loop overhead dominates; more no longer fit the caches).

    A chunk sweeps until its slowest map has converged, so narrower chunks waste fewer passes on
    maps that are already final. Measured on the 2-core CPU (3000 mixed maps, ms per map):
    64x64 0.16 at 16 maps against 0.22 at 64 (uniform maps need 13-17 passes, block maps 4-5);
    32x32 0.029 at 16 against 0.038 at 256; 128x128 0.93 at 16 against 1.14 at 2.
    """
    cells = int(np.prod(shape))
    c = 4 if cells >= (1 << 16) else max(1, min(16, (1 << 18) // cells))
    c = 1 << int(math.floor(math.log2(c)))  # power of two
    return int(max(1, min(c, batch)))


def default_max_len(shape) -> int:
    """Default path buffer length: ``prod(S)`` (never too short) up to 2^16 cells, else 16 * sum(S)."""
    cells = int(np.prod(shape))
    return cells if cells <= (1 << 16) else int(16 * sum(shape))


# ----------------------------------------------------------------------------------------------
# descent


def _move_tables(nd, movement: MovementModel, prefer_straight):
    """Static tables of the descent: moves, their costs, and the box cells each must find free."""
    connectivity, corner_cutting, unit_cost = movement.connectivity, movement.corner_cutting, movement.unit_cost
    mv = np.asarray(moves(nd, connectivity))
    euclid = move_costs(nd, connectivity)
    if prefer_straight:  # stable sort of the moves by length: ties go to the shorter move
        order = np.argsort(euclid, kind="stable")
        mv, euclid = mv[order], euclid[order]
    cost = np.ones(len(mv)) if unit_cost else euclid
    box = np.asarray(np.meshgrid(*[(-1, 0, 1)] * nd, indexing="ij")).reshape(nd, -1).T  # [3^nd, nd]
    box_index = {tuple(o): i for i, o in enumerate(box.tolist())}
    need = np.zeros((len(mv), len(box)), bool)  # need[k, j]: box cell j must be free for move k
    for k, m in enumerate(mv):
        cells = [tuple(m)] + ([] if corner_cutting else [tuple(s) for s in sweep_offsets(m)])
        for c in cells:
            need[k, box_index[c]] = True
    return mv, cost.astype(np.float32), box, need


@functools.partial(jax.jit, static_argnames=("movement", "max_len", "use_goal", "prefer_straight"))
def _descend_jit(field, occupancy, start, goal, *, movement: MovementModel, max_len, use_goal, prefer_straight):
    """Batched descent. All walks advance in lock-step, so step ``t`` of every path is written
    with one in-place column update of the ``[B, L, nd]`` buffer; walks that have stopped keep
    their cell, which is exactly the padding rule (repeat the last waypoint)."""
    b = field.shape[0]
    nd = field.ndim - 1
    mv, cost, box, need = _move_tables(nd, movement, prefer_straight)
    pad = [(0, 0)] + [(1, 1)] * nd
    fp = jnp.pad(field, pad, constant_values=_INF)
    op = jnp.pad(occupancy, pad, constant_values=True)
    rows = jnp.arange(b)
    mv_j, box_j, need_j, cost_j = jnp.asarray(mv), jnp.asarray(box), jnp.asarray(need), jnp.asarray(cost)

    def value(c):  # c: int32[B, nd] in unpadded coordinates (-1..S allowed)
        return fp[(rows,) + tuple((c + 1).T)]

    def at_goal(c):
        return jnp.all(c == goal, axis=1) if use_goal else value(c) == 0.0

    # status: 0 walking, 1 arrived, 2 failed (unreachable / stuck), 3 out of buffer
    def step(state):
        t, cur, buf, status, n = state
        walking = status == 0
        nb = cur[:, None, :] + 1 + box_j[None]  # [B, 3^nd, nd] padded coordinates
        blocked = op[(rows[:, None],) + tuple(jnp.moveaxis(nb, -1, 0))]  # [B, 3^nd]
        legal = ~jnp.any(blocked[:, None, :] & need_j[None], axis=-1)  # [B, K]
        tgt = cur[:, None, :] + mv_j[None]  # [B, K, nd]
        dn = fp[(rows[:, None],) + tuple(jnp.moveaxis(tgt + 1, -1, 0))]  # [B, K]
        ok = legal & (dn < value(cur)[:, None])
        k = jnp.argmin(jnp.where(ok, dn + cost_j[None], _INF), axis=1)  # first minimum
        moved = ok[rows, k] & walking
        nxt = jnp.where(moved[:, None], tgt[rows, k], cur)
        buf = lax.dynamic_update_index_in_dim(buf, nxt, t, 1)
        status = jnp.where(
            walking, jnp.where(~moved, 2, jnp.where(at_goal(nxt), 1, jnp.where(t + 1 >= max_len, 3, 0))), status
        )
        return t + 1, nxt, buf, status, n + moved.astype(jnp.int32)

    def cond(state):
        t, _, _, status, _ = state
        return (t < max_len) & jnp.any(status == 0)

    reachable = jnp.isfinite(value(start)) & ~op[(rows,) + tuple((start + 1).T)]
    status0 = jnp.where(~reachable, 2, jnp.where(at_goal(start), 1, 3 if max_len < 2 else 0)).astype(jnp.int32)
    buf0 = jnp.broadcast_to(start[:, None], (b, max_len, nd)).astype(jnp.int32)
    t_end, last, buf, status, n = lax.while_loop(
        cond, step, (jnp.int32(1), start, buf0, status0, jnp.ones((b,), jnp.int32))
    )
    ok = status == 1
    # columns t_end.. were never written: fill them with each walk's last cell; failed walks
    # are reset to their start (path_len 0)
    tt = jnp.arange(max_len)[None, :, None]
    fill = jnp.where(ok[:, None], last, start)[:, None, :]
    path = jnp.where((tt < t_end) & ok[:, None, None], buf, fill)
    path_len = jnp.where(ok, n, 0)
    return path, path_len, status == 3


def descend(
    field,
    start,
    goal=None,
    *,
    occupancy,
    movement: MovementModel = MOVINGAI,
    prefer_straight: bool = False,
    max_len: int | None = None,
    return_truncated: bool = False,
):
    """Extracts paths by steepest descent on a distance field.

    From ``start`` the walk repeatedly moves to the legal neighbour ``n`` (under ``movement``) with the smallest ``field[n] + cost(move)`` among the
    neighbours whose value is strictly below the current cell's (so the walk always terminates).
    Ties go to the first move in ``pbjax.moves.moves`` order (lexicographic offsets, e.g.
    ``(-1,-1), (-1,0), (-1,1), (0,-1), ...``); with ``prefer_straight`` the moves are first
    stably sorted by length, so straight moves win ties over diagonals. On an exact field with
    Euclidean costs this follows a shortest-path tree, so the path is a shortest path.

    The walk stops at ``goal`` (when given) or at the first cell whose field value is 0 (the
    field's source).

    Args:
      field: ``float32[B, *S]`` (e.g. ``distance_field`` from the goal).
      start: ``int32[B, nd]`` where each walk begins.
      goal: optional ``int32[B, nd]`` where each walk must end.
      occupancy: ``bool[B, *S]``; True = blocked (for move legality).
      movement: the movement model the field was computed under (``unit_cost``: score
        neighbours by ``field[n] + 1``, for breadth-first step-count fields).
      prefer_straight: break ties in favour of shorter moves (see above).
      max_len: path buffer length ``L`` (default :func:`default_max_len`).
      return_truncated: also return the ``truncated`` flags.

    Returns:
      ``(path, path_len)``, or ``(path, path_len, truncated)`` with ``return_truncated``:
      ``int32[B, L, nd]`` cells from ``start`` to the end, padded by repeating the last cell;
      ``int32[B]`` number of valid cells (0 when the start is blocked, outside or unreachable,
      the walk got stuck, or it did not fit); ``bool[B]`` True where the path needed more than
      ``L`` cells (then ``path_len`` is 0: a path is never silently cut).
    """
    occ = _check_occupancy(occupancy)
    field = jnp.asarray(field)
    if field.shape != occ.shape:
        raise ValueError(f"field: expected shape {tuple(occ.shape)} (that of occupancy), got {tuple(field.shape)}")
    st = _check_cells(start, occ, "start")
    use_goal = goal is not None
    gl = _check_cells(goal, occ, "goal") if use_goal else st
    mm = as_movement(movement).resolve(occ.ndim - 1)
    if max_len is None:
        max_len = default_max_len(occ.shape[1:])
    if int(max_len) < 1:
        raise ValueError(f"max_len: must be >= 1, got {max_len}")
    # clamp out-of-range starts onto the padding ring (value inf there: an empty path)
    st = jnp.clip(st, -1, jnp.asarray(occ.shape[1:], jnp.int32))
    path, n, truncated = _descend_jit(
        field.astype(jnp.float32),
        occ,
        st,
        gl,
        movement=mm,
        max_len=int(max_len),
        use_goal=use_goal,
        prefer_straight=bool(prefer_straight),
    )
    return (path, n, truncated) if return_truncated else (path, n)
