"""Bug1 and Bug2 (Lumelsky & Stepanov 1987) on the 2D grid, batched in JAX.

Sensor-based planners: the robot only senses the cells around it. Both alternate between

- **motion to goal**: a step along a straight line to the goal. Bug1 steps along the digital
  line from its current cell (each step is ``round(d / max|d|)`` for the offset ``d`` to the
  goal, which strictly shortens the Euclidean distance); Bug2 steps along the *m-line*, the
  fixed digital line from start to goal (cell ``t`` is ``start + round(t * D / n)``, ``D`` =
  goal - start, ``n`` = max|D|).
- **boundary following**: when the next step is not a legal move the robot has hit an
  obstacle at a *hit point* and follows its boundary with the left-hand rule (the obstacle on
  its left; it tries to turn left, go straight, turn right, turn back, in that order, with
  straight moves only). A diagonal step blocked only by its diagonal cell first takes the
  straight step that puts the obstacle on its left.

Termination, as in the textbook:

- **Bug1** circumnavigates the whole obstacle (until its boundary walk has gone once round a
  loop, detected exactly with Brent's cycle detection on the state cell + heading), remembering the boundary cell closest to the goal (first one on ties). If that cell is not
  strictly closer than the hit point, the goal is unreachable. Otherwise it walks to that
  *leave point* along the boundary (the shorter way: replaying the loop forwards or
  retracing its own steps) and
  resumes motion to goal; if that first step is blocked (on the grid this happens when another
  obstacle touches the leave point) the leave point is a new hit point. Hit points get strictly
  closer to the goal, so this terminates.
- **Bug2** leaves the boundary at the first m-line cell strictly closer to the goal (further
  along the m-line) than the hit point. If the next m-line step from there is blocked, that
  cell is the new hit point (further along the m-line, so this terminates). If it gets back to
  a state of its boundary walk first (it has gone once round the loop without meeting
  such a cell), the goal is unreachable. (A 4-connected boundary
  walk cannot cross the 8-connected digital m-line without standing on one of its cells.)
- Both stop with success on reaching the goal, and with failure when boundary following finds
  no free neighbour or after ``max_steps`` moves (``extras["capped"]``).

All moves are legal 8-connected moves without corner cutting (DESIGN.md §3), so paths pass
``pbjax.moves.path_is_legal``; the planners' ``movement`` is MovingAI's, fixed (not an option).
A failure is ``path_len = 0`` (no exception, no retry); the walked trajectory stays in ``path``
with its length in ``extras["trajectory_len"]``. ``visited`` = the 3x3 sensor footprint of
every cell the robot stood on; ``expansions`` = moves made.

Trace (``trace=True``, off by default; :mod:`pbjax.planners.trace`): ``trace_points`` (the
walked trajectory, as ``path`` holds it), ``trace_len`` (``trajectory_len``) and ``trace_mode:
int32[B, L]``, the mode each move to waypoint ``k`` was made in: 0 motion to the goal, 1
boundary following, 2 (Bug1) walking the boundary to the leave point.

3D maps are not supported (there is no unique boundary to follow around a 3D obstacle): they
raise a ``ValueError`` naming the planner.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.moves import MOVINGAI, MovementModel
from pbjax.planners.common import GridPlanner, KernelOutput, make_grid_planner
from pbjax.planners.registry import register
from pbjax.planners.trace import trace_option

__all__ = ["bug1", "bug2"]

# straight headings, counter-clockwise: E, N, W, S in (row, col); left turn = +1
_DIRS = ((0, 1), (-1, 0), (0, -1), (1, 0))
_MOTION, _FOLLOW, _GOTO, _SUCCESS, _FAIL = 0, 1, 2, 3, 4


def _dir_index(v):
    """Index in ``_DIRS`` of a straight unit offset ``v`` (int32[2])."""
    return jnp.where(v[1] == 1, 0, jnp.where(v[0] == -1, 1, jnp.where(v[1] == -1, 2, 3)))


def _line_step(d, n):
    """``round(d / n)`` per component, for integer ``d`` and ``n = max|d| > 0`` (halves round up)."""
    n = jnp.maximum(n, 1)
    return jnp.floor_divide(2 * d + n, 2 * n)


def _tick(variant: int, max_steps: int, fp, start, goal, st):
    """One tick of the Bug state machine for one problem (a no-op once it has stopped)."""
    dirs = jnp.asarray(_DIRS, jnp.int32)
    free = lambda c: fp[c[0] + 1, c[1] + 1]  # noqa: E731  (padded: outside is blocked)

    def legal(c, m):
        straight = jnp.sum(jnp.abs(m)) < 2
        return free(c + m) & (straight | (free(c + jnp.stack([m[0], 0])) & free(c + jnp.stack([0, m[1]]))))

    def d2(c):
        e = goal - c
        return jnp.sum(e * e)

    D = goal - start
    nD = jnp.max(jnp.abs(D))

    def line(t):  # m-line cell t (Bug2)
        return start + _line_step(t * D, nD)

    def on_line(c):  # m-line index of c, or -1
        ax = jnp.argmax(jnp.abs(D))
        t = (c[ax] - start[ax]) * jnp.sign(D[ax])
        ok = (t >= 0) & (t <= nD) & jnp.all(line(t) == c)
        return jnp.where(ok, t, -1)

    pos, mode, h, n = st["pos"], st["mode"], st["h"], st["n"]
    active = mode < _SUCCESS
    at_goal = jnp.all(pos == goal)

    # ---- motion to goal
    if variant == 1:
        e = goal - pos
        m = _line_step(e, jnp.max(jnp.abs(e)))
    else:
        m = line(st["i"] + 1) - pos
    ok_m = legal(pos, m)
    a_dir, b_dir = jnp.stack([m[0], 0]), jnp.stack([0, m[1]])
    diag = jnp.all(m != 0)
    a_blk, b_blk = ~free(pos + a_dir), ~free(pos + b_dir)
    o = jnp.where(~diag | a_blk, jnp.where(diag, a_dir, m), b_dir)
    special = diag & ~a_blk & ~b_blk  # only the diagonal cell blocks the step
    ia, ib = _dir_index(a_dir), _dir_index(b_dir)
    x_first = (ia + 1) % 4 == ib  # step along a, then b is on the left
    x_idx = jnp.where(x_first, ia, ib)
    hit_pos = jnp.where(special, pos + dirs[x_idx], pos)
    hit_h = jnp.where(special, x_idx, (_dir_index(o) + 3) % 4)

    # ---- boundary following (left-hand rule, straight moves)
    tries = (h + jnp.asarray([1, 0, 3, 2])) % 4
    cand_free = jax.vmap(lambda t: free(pos + dirs[t]))(tries)
    any_free = jnp.any(cand_free)
    t_sel = tries[jnp.argmax(cand_free)]
    # Brent's cycle detection on the follower state (cell, heading): the checkpoint is reset to
    # the current state whenever lam == power (then power doubles), so a full loop is seen
    # within a few times its length even if the hit state itself is not on the loop.
    back_at_hit = (st["since"] > 0) & jnp.all(pos == st["ck_pos"]) & (h == st["ck_h"])
    reset_ck = st["lam"] == st["power"]
    j = on_line(pos)
    leave2 = (variant == 2) & (j > st["i_hit"])
    closer = st["best_k"] != st["a"]
    fwd = jnp.where(st["best_k"] >= st["ck_n"], st["best_k"] - st["ck_n"], n + 1)  # replay the loop forwards
    bwd = n - st["best_k"]  # retrace the walk backwards

    # ---- walk back to the leave point (Bug1)
    ptr = st["ptr"]
    goto_target = st["path"][jnp.clip(ptr, 0, st["path"].shape[0] - 1)]
    arrived = ptr == st["best_k"]  # this tick's move reaches the leave point

    # ---- choose what this tick does
    is_mo, is_fo, is_go = mode == _MOTION, mode == _FOLLOW, mode == _GOTO
    new_mode = mode
    new_pos = pos
    moved = jnp.bool_(False)
    upd = {}

    # motion
    mo_move = is_mo & ok_m
    mo_hit = is_mo & ~ok_m
    new_pos = jnp.where(mo_move, pos + m, new_pos)
    new_pos = jnp.where(mo_hit & special, hit_pos, new_pos)
    moved = moved | mo_move | (mo_hit & special)
    new_mode = jnp.where(mo_hit, _FOLLOW, new_mode)
    # follow
    fo_done2 = is_fo & back_at_hit & (variant == 2)
    fo_done1 = is_fo & back_at_hit & (variant == 1)
    fo_leave = is_fo & ~back_at_hit & leave2
    fo_step = is_fo & ~back_at_hit & ~leave2 & any_free
    fo_stuck = is_fo & ~back_at_hit & ~leave2 & ~any_free
    new_pos = jnp.where(fo_step, pos + dirs[t_sel], new_pos)
    moved = moved | fo_step
    new_mode = jnp.where(fo_done2 | fo_stuck | (fo_done1 & ~closer), _FAIL, new_mode)
    # (fwd == 0: the loop closed on the leave point itself, the robot is already there)
    new_mode = jnp.where(fo_done1 & closer, jnp.where(fwd == 0, _MOTION, _GOTO), new_mode)
    new_mode = jnp.where(fo_leave, _MOTION, new_mode)
    # goto leave point
    go_move = is_go
    new_pos = jnp.where(go_move, goto_target, new_pos)
    moved = moved | go_move
    new_mode = jnp.where(is_go & arrived, _MOTION, new_mode)
    # goal reached / step cap: override everything
    capped = active & ~at_goal & moved & (n >= max_steps)
    moved = moved & active & ~at_goal & ~capped
    new_pos = jnp.where(moved, new_pos, pos)
    new_mode = jnp.where(active & at_goal, _SUCCESS, jnp.where(capped, _FAIL, jnp.where(active, new_mode, mode)))
    new_n = n + moved.astype(jnp.int32)

    # bookkeeping
    ok = active & ~at_goal & ~capped
    upd["h"] = jnp.where(ok & mo_hit, hit_h, jnp.where(ok & fo_step, t_sel, h))
    upd["a"] = jnp.where(ok & mo_hit, new_n, st["a"])
    upd["since"] = jnp.where(ok & mo_hit, 0, st["since"] + (ok & fo_step).astype(jnp.int32))
    upd["i_hit"] = jnp.where(ok & mo_hit, st["i"], st["i_hit"])
    upd["i"] = jnp.where(ok & mo_move, st["i"] + 1, jnp.where(ok & fo_leave, j, st["i"]))
    hd2 = d2(hit_pos)
    better = ok & fo_step & (d2(new_pos) < st["best_d2"])
    upd["best_d2"] = jnp.where(ok & mo_hit, hd2, jnp.where(better, d2(new_pos), st["best_d2"]))
    upd["best_k"] = jnp.where(ok & mo_hit, new_n, jnp.where(better, new_n, st["best_k"]))
    go_start = ok & fo_done1 & closer
    upd["ptr"] = jnp.where(go_start, jnp.where(fwd <= bwd, st["ck_n"] + 1, n - 1), jnp.where(ok & go_move, ptr + st["pdir"], ptr))
    ck_now = ok & fo_step & reset_ck
    upd["ck_pos"] = jnp.where(ok & mo_hit, hit_pos, jnp.where(ck_now, pos, st["ck_pos"]))
    upd["ck_h"] = jnp.where(ok & mo_hit, hit_h, jnp.where(ck_now, h, st["ck_h"]))
    upd["ck_n"] = jnp.where(ok & mo_hit, new_n, jnp.where(ck_now, n, st["ck_n"]))
    upd["power"] = jnp.where(ok & mo_hit, 1, jnp.where(ck_now, 2 * st["power"], st["power"]))
    lam = jnp.where(ck_now, 0, st["lam"]) + (ok & fo_step).astype(jnp.int32)
    upd["lam"] = jnp.where(ok & mo_hit, 0, lam)
    upd["pdir"] = jnp.where(go_start, jnp.where(fwd <= bwd, 1, -1), st["pdir"])
    L = st["path"].shape[0]
    path = st["path"].at[jnp.where(moved, new_n, L)].set(new_pos, mode="drop")
    # sensor footprint of the cell the robot stands on (padded coordinates)
    vis = st["visited"]
    fs = lax.dynamic_slice(vis, (new_pos[0], new_pos[1]), (3, 3))
    vis = lax.dynamic_update_slice(vis, fs | active, (new_pos[0], new_pos[1]))
    out = dict(st)
    out.update(upd)
    out.update(pos=new_pos, mode=new_mode, n=new_n, path=path, visited=vis, capped=st["capped"] | capped)
    return out


@functools.partial(jax.jit, static_argnames=("movement", "max_len", "variant", "trace"))
def _bug_jit(occupancy, start, goal, *, movement: MovementModel, max_len: int, variant: int, trace: bool = False) -> KernelOutput:
    """Batched Bug1 / Bug2 (``variant``) on ``occupancy: bool[B, H, W]``; at most ``max_len - 1``
    moves. ``movement`` must be the one model the robot's moves follow (8-connected, no corner
    cutting)."""
    if movement.connectivity != 8 or movement.corner_cutting:
        raise ValueError(f"bug{variant}: the moves are 8-connected without corner cutting, got movement {movement}")
    max_steps = max_len - 1
    B, H, W = occupancy.shape
    fp = jnp.pad(~occupancy, ((0, 0), (1, 1), (1, 1)), constant_values=False)
    rows = jnp.arange(B)
    ok = fp[rows, start[:, 0] + 1, start[:, 1] + 1] & fp[rows, goal[:, 0] + 1, goal[:, 1] + 1]
    L = max_len
    z = jnp.zeros((B,), jnp.int32)
    st = dict(
        pos=start,
        mode=jnp.where(ok, _MOTION, _FAIL).astype(jnp.int32),
        h=z,
        n=z,
        a=z,
        since=z,
        i=z,
        i_hit=z,
        best_d2=z,
        best_k=z,
        ptr=z,
        pdir=z,
        ck_pos=start,
        ck_h=z,
        ck_n=z,
        power=z + 1,
        lam=z,
        capped=jnp.zeros((B,), bool),
        path=jnp.broadcast_to(start[:, None, :], (B, L, 2)).astype(jnp.int32),
        visited=jax.vmap(lambda c: lax.dynamic_update_slice(jnp.zeros((H + 2, W + 2), bool), jnp.ones((3, 3), bool), (c[0], c[1])))(start),
    )
    tick = jax.vmap(functools.partial(_tick, variant, max_steps))
    cap = 2 * max_steps + 4

    def cond(c):
        it, s = c
        return (it < cap) & jnp.any(s["mode"] < _SUCCESS)

    if trace:  # the mode of every move, written where the move landed

        def body(c):
            it, s, modes = c
            s2 = tick(fp, start, goal, s)
            moved = s2["n"] > s["n"]
            return it + 1, s2, modes.at[rows, jnp.where(moved, s2["n"], L)].set(s["mode"], mode="drop")

        _, st, modes = lax.while_loop(lambda c: cond(c[:2]), body, (jnp.int32(0), st, jnp.zeros((B, L), jnp.int32)))
    else:
        _, st = lax.while_loop(cond, lambda c: (c[0] + 1, tick(fp, start, goal, c[1])), (jnp.int32(0), st))
    success = st["mode"] == _SUCCESS
    n = st["n"]
    idx = jnp.minimum(jnp.arange(L)[None, :], n[:, None])
    path = jnp.take_along_axis(st["path"], idx[..., None], 1).astype(jnp.float32)
    visited = st["visited"][:, 1:-1, 1:-1]
    extras = {
        "capped": st["capped"] | (st["mode"] < _SUCCESS),
        "trajectory_len": jnp.where(ok, n + 1, 0).astype(jnp.int32),
    }
    if trace:
        extras.update(trace_points=path, trace_len=extras["trajectory_len"], trace_mode=modes)
    return KernelOutput(path, jnp.where(success, n + 1, 0).astype(jnp.int32), visited, n, extras)


def _default_len(shape) -> int:
    """Path buffer length when ``max_steps`` is not given: ``2 * prod(S)`` moves, plus the start."""
    return 2 * int(np.prod(shape)) + 1


def _make_bug(variant: int, max_steps: int | None, trace: bool = False) -> GridPlanner:
    """Bug``variant`` with a step cap ``max_steps`` (default ``2 * prod(S)``); the path buffer
    holds ``max_steps + 1`` cells (the planner's ``max_path_len``)."""
    name = f"bug{variant}"
    if max_steps is not None and int(max_steps) < 1:
        raise ValueError(f"{name}: max_steps must be >= 1, got {max_steps}")
    max_len = None if max_steps is None else int(max_steps) + 1
    return make_grid_planner(name, _bug_jit, MOVINGAI, max_len, options={"variant": variant, **trace_option(trace)}, default_len=_default_len, dims=(2,))


@register("bug1", family="sensor", backend="jax", dims=(2,))
def bug1(max_steps: int | None = None, trace: bool = False) -> GridPlanner:
    """Bug1: circumnavigate each obstacle, leave at its point closest to the goal (2D)."""
    return _make_bug(1, max_steps, trace)


@register("bug2", family="sensor", backend="jax", dims=(2,))
def bug2(max_steps: int | None = None, trace: bool = False) -> GridPlanner:
    """Bug2: follow the boundary until the start-goal line is met closer to the goal (2D)."""
    return _make_bug(2, max_steps, trace)
