"""RT (random tree) as a batched JAX kernel, 2D and 3D.

The definition of :func:`pbjax.planners.sampling.random_tree`, registered as ``rt`` (the
OMPL-RNG version is ``rt_ompl``): grow a tree from the start; each iteration draws a target
(the goal with probability ``goal_bias``, else a uniform point of the map's box ``[-0.5,
extent - 0.5]``) and a *uniformly random* tree vertex, and steps from that vertex at most
``range`` towards the target. The step becomes a vertex when its segment is free (eval's
supercover rule, :mod:`pbjax.grid.supercover`). A new vertex within ``range`` of the goal that
sees it with a free segment connects to it (the path ends at the goal); one within
``goal_threshold`` of the goal that does not see it ends the path there. ``max_iterations``
iterations (targets drawn) at most; an iteration whose target coincides with the chosen vertex
adds nothing. A blocked start or goal fails at once.

Randomness: problem ``i`` draws from ``fold_in(key, i)`` (iteration ``t`` from
``fold_in(fold_in(key, i), t)``), so its result depends on the key and its index only.

Batching: ``lanes`` trees grow side by side, one iteration per lane per step, each in a
fixed buffer of ``max_iterations + 2`` vertices. A lane whose problem ends (goal reached or
iterations spent) writes its path out, one waypoint per step walking up the tree, then takes
the next problem from a queue, so a batch costs about ``(sum of iterations + path lengths) /
lanes`` steps plus the slowest problem's tail, not ``max(iterations)`` per group.

Result (``PlanResult``): ``path: float32[B, L, nd]`` (``L = max_path_len``), ``path_len`` (0
on failure, or when the path has more than ``L`` waypoints: ``extras["truncated"]``),
``visited`` None (the tree's cells are not rasterised), ``expansions`` the tree's vertices,
``extras``: ``iterations``, ``hit_max_iterations``, ``truncated``.

Trace (``trace=True``, off by default; :mod:`pbjax.planners.trace`): the tree's vertices in
insertion order as ``trace_points: float32[B, max_iterations + 2, nd]`` (the start first,
padded by repeating the last vertex), ``trace_parent`` (the vertex each was grown from, -1 for
the start) and ``trace_len`` (the vertex count, ``expansions``): ``B x (max_iterations + 2)``
vertices are kept, so trace a few problems, not a benchmark.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.grid.supercover import crossing_cap, point_blocked, segment_blocked, segment_tables
from pbjax.moves import MOVINGAI, MovementModel
from pbjax.planners.registry import register
from pbjax.planners.sprm_jax import box_bounds, problem_keys, run_split
from pbjax.planners.trace import trace_option
from pbjax.types import PlanResult, Problems, validate_problems

__all__ = ["RTPlanner", "make_rt"]

DEFAULT_GOAL_THRESHOLD = 0.499  # as the OMPL adapter's: just under eval's 0.5-cell success radius
_IDLE, _GROW, _WALK = 0, 1, 2


@functools.partial(jax.jit, static_argnames=("n_iter", "max_len", "lanes", "cap", "trace"))
def _rt_kernel(maps, rows, start, goal, extent, keys, rng, goal_bias, goal_threshold, *, n_iter, max_len, lanes, cap, trace=False):
    """The random trees of a batch (module docstring); ``rng``: ``float32[B]`` step lengths.
    ``trace``: also return every problem's tree (its vertices and parents)."""
    b, nd = start.shape
    w = min(lanes, b)
    nv = n_iter + 2
    tables = jax.vmap(segment_tables)(maps)
    startf = start.astype(jnp.float32)
    goalf = goal.astype(jnp.float32)
    lo, hi = jax.vmap(box_bounds)(extent)
    ok_ends = ~jax.vmap(lambda r, s, g: point_blocked(tables, s, row=r) | point_blocked(tables, g, row=r))(rows, startf, goalf)
    lane = jnp.arange(w, dtype=jnp.int32)

    def seg_free(row, a, b):
        return ~segment_blocked(tables, a, b, cap=cap, ends=False, row=row)

    def grow(verts, count, it, p, key):
        """One iteration of one lane: the step ``new`` from vertex ``vi``, whether it is free
        (``ok``), whether it connects to the goal (``conn``) or ends near it (``near``)."""
        row, g, r = rows[p], goalf[p], rng[p]
        k = jax.random.fold_in(key, it)
        ku, kq, kv = jax.random.split(k, 3)
        q = jnp.where(jax.random.uniform(ku) < goal_bias, g, jax.random.uniform(kq, (nd,), jnp.float32, lo[p], hi[p]))
        vi = jax.random.randint(kv, (), 0, count)
        a = verts[vi]
        step = q - a
        dist = jnp.sqrt(jnp.sum(step * step))
        new = a + step * jnp.minimum(1.0, r / jnp.where(dist > 0, dist, 1.0))
        ok = (dist > 0) & ~point_blocked(tables, new, row=row) & seg_free(row, a, new)
        gd = jnp.sqrt(jnp.sum((g - new) ** 2))
        conn = ok & (gd <= r) & seg_free(row, new, g)
        near = ok & (gd <= goal_threshold)
        return new, vi, ok, conn, near

    def body(st):
        (verts, parent, depth, count, it, found, mode, p, wnode, wpos, q, out_path, out_len, out_it, out_nv, out_trunc, tree) = st
        # 1. lanes without a problem take the next ones from the queue
        idle = mode == _IDLE
        rank = jnp.cumsum(idle.astype(jnp.int32)) - 1
        newp = q + rank
        take = idle & (newp < b)
        p = jnp.where(take, newp, p)
        q = q + jnp.sum(take)
        pc = jnp.minimum(p, b - 1)
        verts = verts.at[lane, 0].set(jnp.where(take[:, None], startf[pc], verts[:, 0]))
        parent = parent.at[:, 0].set(-1)
        depth = depth.at[:, 0].set(0)
        count = jnp.where(take, 1, count)
        it = jnp.where(take, 0, it)
        at_goal = jnp.sqrt(jnp.sum((startf[pc] - goalf[pc]) ** 2, axis=-1)) <= goal_threshold
        found = jnp.where(take, jnp.where(at_goal, 0, -1), found)
        mode = jnp.where(take, _GROW, mode)
        fail_now = take & ~ok_ends[pc]
        # 2. growing lanes do one iteration
        grows = (mode == _GROW) & (found < 0) & ~fail_now
        new, vi, ok, conn, near = jax.vmap(grow)(verts, count, it, pc, keys[pc])
        ok, conn = ok & grows, conn & grows
        i1 = jnp.where(ok, count, nv)  # scatters that drop what a lane does not add
        i2 = jnp.where(conn, count + 1, nv)
        verts = verts.at[lane, i1].set(new, mode="drop").at[lane, i2].set(goalf[pc], mode="drop")
        parent = parent.at[lane, i1].set(vi, mode="drop").at[lane, i2].set(count, mode="drop")
        d1 = depth[lane, vi] + 1
        depth = depth.at[lane, i1].set(d1, mode="drop").at[lane, i2].set(d1 + 1, mode="drop")
        found = jnp.where(conn, count + 1, jnp.where(near & grows, count, found))
        count = count + ok + conn
        it = jnp.where(grows, it + 1, it)
        # 3. lanes that found the goal start walking; lanes out of iterations (or with a blocked end) fail
        fd = depth[lane, jnp.maximum(found, 0)]
        start_walk = (mode == _GROW) & (found >= 0) & ~fail_now
        too_long = start_walk & (fd + 1 > max_len)
        fail = fail_now | ((mode == _GROW) & (found < 0) & (it >= n_iter)) | too_long
        start_walk = start_walk & ~too_long
        wnode = jnp.where(start_walk, found, wnode)
        wpos = jnp.where(start_walk, fd, wpos)
        mode = jnp.where(start_walk, _WALK, mode)
        # 4. walking lanes write one waypoint
        walking = mode == _WALK
        out_path = out_path.at[jnp.where(walking, p, b), wpos].set(verts[lane, jnp.maximum(wnode, 0)], mode="drop")
        wnode = jnp.where(walking, parent[lane, jnp.maximum(wnode, 0)], wnode)
        wpos = jnp.where(walking, wpos - 1, wpos)
        done_walk = walking & (wnode < 0)
        # 5. finished lanes record their problem and go idle
        fin = fail | done_walk
        fp = jnp.where(fin, p, b)
        out_len = out_len.at[fp].set(jnp.where(done_walk, fd + 1, 0), mode="drop")
        out_it = out_it.at[fp].set(it, mode="drop")
        out_nv = out_nv.at[fp].set(count, mode="drop")
        out_trunc = out_trunc.at[fp].set(too_long, mode="drop")
        if trace:  # the finished lanes' trees
            tree = (tree[0].at[fp].set(verts, mode="drop"), tree[1].at[fp].set(parent, mode="drop"))
        mode = jnp.where(fin | (mode == _IDLE), _IDLE, mode)
        return (verts, parent, depth, count, it, found, mode, p, wnode, wpos, q, out_path, out_len, out_it, out_nv, out_trunc, tree)

    def cond(st):
        mode, q = st[6], st[10]
        return (q < b) | jnp.any(mode != _IDLE)

    zi = jnp.zeros((w,), jnp.int32)
    st = (jnp.zeros((w, nv, nd), jnp.float32), jnp.full((w, nv), -1, jnp.int32), jnp.zeros((w, nv), jnp.int32), zi, zi,
          zi - 1, zi, zi + b, zi, zi, jnp.int32(0), jnp.zeros((b, max_len, nd), jnp.float32), jnp.zeros((b,), jnp.int32),
          jnp.zeros((b,), jnp.int32), jnp.zeros((b,), jnp.int32), jnp.zeros((b,), bool),
          (jnp.zeros((b, nv, nd), jnp.float32), jnp.full((b, nv), -1, jnp.int32)) if trace else ())
    st = lax.while_loop(cond, body, st)
    out_path, out_len, out_it, out_nv, out_trunc, tree = st[11:]
    j = jnp.arange(max_len)[None, :]
    src = jnp.minimum(j, jnp.maximum(out_len - 1, 0)[:, None])
    path = jnp.take_along_axis(out_path, src[..., None], axis=1)
    path = jnp.where((out_len > 0)[:, None, None], path, startf[:, None, :])
    if trace:  # a lane's buffer holds older problems' vertices past the count: pad with the last vertex
        k = jnp.arange(nv)[None, :]
        last = jnp.maximum(out_nv - 1, 0)[:, None]
        tree = (jnp.take_along_axis(tree[0], jnp.minimum(k, last)[..., None], axis=1), jnp.where(k <= last, tree[1], -1))
    return path, out_len, out_it, out_nv, out_trunc, tree


def _positive(name: str, value, *, integer=False):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer) if integer else (int, float, np.integer, np.floating)):
        raise ValueError(f"planner 'rt': {name} must be a{'n int' if integer else ' number'} > 0, got {value!r}")
    if not (math.isfinite(float(value)) and value > 0):
        raise ValueError(f"planner 'rt': {name} must be a{'n int' if integer else ' finite number'} > 0, got {value!r}")
    return int(value) if integer else float(value)


@dataclasses.dataclass(frozen=True)
class RTPlanner:
    """Batched random tree (module docstring); built by ``pbjax.planners.make("rt", ...)``.

    Attributes:
      range: longest tree edge in cells; None = 0.2 x the diagonal of each map's extent
        (OMPL's default, as the OMPL-RNG version).
      goal_bias: probability of steering towards the goal.
      max_iterations: targets drawn per problem at most.
      goal_threshold: a vertex this close to the goal ends the path (in (0, 0.5)).
      max_path_len: path buffer length ``L`` (a longer path is a failure, ``truncated``).
      lanes: trees grown side by side.
      threads: the batch is cut into this many parts planned from as many threads (None = the
        number of cores; at most one part per ``lanes`` problems).
      trace: also return each tree (module docstring).
    """

    name: str = "rt"
    range: Optional[float] = None
    goal_bias: float = 0.05
    max_iterations: int = 10_000
    goal_threshold: float = DEFAULT_GOAL_THRESHOLD
    max_path_len: int = 1024
    lanes: int = 128
    threads: Optional[int] = None
    trace: bool = False

    @property
    def movement(self) -> MovementModel:
        """MovingAI: the paths are continuous and judged by the supercover rule."""
        return MOVINGAI

    def plan(self, key: jax.Array, problems: Problems) -> PlanResult:
        """Plans every problem of the batch; problem ``i`` draws from ``fold_in(key, i)``."""
        if problems.ndim not in (2, 3):
            raise ValueError(f"rt: only 2D and 3D maps are supported, got a {problems.ndim}D map")
        validate_problems(problems)
        import os

        b = problems.batch_size
        if self.range is not None:
            rng, longest = jnp.full((b,), self.range, jnp.float32), self.range
        else:  # OMPL's default, per map: 0.2 x the diagonal of its extent
            rng = 0.2 * jnp.sqrt(jnp.sum(problems.extent.astype(jnp.float32) ** 2, axis=-1))
            longest = 0.2 * float(np.linalg.norm(np.asarray(problems.shape, np.float64)))
        rows = jnp.arange(b, dtype=jnp.int32) if problems.map_index is None else problems.map_index
        maps = problems.maps
        opts = dict(n_iter=self.max_iterations, max_len=min(self.max_path_len, self.max_iterations + 2), lanes=self.lanes,
                    cap=crossing_cap(longest * (1 + 1e-6)), **trace_option(self.trace))
        threads = self.threads if self.threads is not None else (os.cpu_count() or 1)
        threads = max(1, min(threads, b // self.lanes))
        scalars = (jnp.float32(self.goal_bias), jnp.float32(self.goal_threshold))

        def run(rows, start, goal, extent, keys, rng):
            return _rt_kernel(maps, rows, start, goal, extent, keys, rng, *scalars, **opts)

        args = (rows, problems.start, problems.goal, problems.extent, problem_keys(key, b), rng)
        path, plen, it, nv, trunc, tree = run_split(run, b, threads, args)
        extras = dict(iterations=it, hit_max_iterations=(plen == 0) & (it >= self.max_iterations), truncated=trunc)
        if self.trace:
            extras.update(trace_points=tree[0], trace_parent=tree[1], trace_len=nv.astype(jnp.int32))
        return PlanResult(path=path, path_len=plen.astype(jnp.int32), visited=None, expansions=nv.astype(jnp.int32), extras=extras)


@register("rt", family="sampling", backend="jax", dims=(2, 3))
def make_rt(range: Optional[float] = None, goal_bias: float = 0.05, max_iterations: int = 10_000,
            goal_threshold: float = DEFAULT_GOAL_THRESHOLD, max_path_len: int = 1024, lanes: int = 128,
            threads: Optional[int] = None, trace: bool = False) -> RTPlanner:
    """random tree: extend a uniformly random vertex towards a sample (batched JAX kernel)"""
    if range is not None:
        range = _positive("range", range)
    if isinstance(goal_bias, (bool, np.bool_)) or not isinstance(goal_bias, (int, float, np.integer, np.floating)) or not 0.0 <= goal_bias <= 1.0:
        raise ValueError(f"planner 'rt': goal_bias must lie in [0, 1], got {goal_bias!r}")
    max_iterations = _positive("max_iterations", max_iterations, integer=True)
    if isinstance(goal_threshold, (bool, np.bool_)) or not isinstance(goal_threshold, (int, float, np.integer, np.floating)) or not 0.0 < goal_threshold < 0.5:
        raise ValueError(f"planner 'rt': goal_threshold must lie in (0, 0.5) cells (eval's success radius is 0.5), got {goal_threshold!r}")
    max_path_len = _positive("max_path_len", max_path_len, integer=True)
    lanes = _positive("lanes", lanes, integer=True)
    if threads is not None:
        threads = _positive("threads", threads, integer=True)
    return RTPlanner(range=range, goal_bias=float(goal_bias), max_iterations=max_iterations, goal_threshold=float(goal_threshold),
                     max_path_len=max_path_len, lanes=lanes, threads=threads, trace=bool(trace_option(trace)))
