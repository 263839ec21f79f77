"""MPNet (Qureshi et al., "Motion Planning Networks", 2019), batched: ``mpnet`` and ``mpnet_hybrid``.

The network (:mod:`pbjax.nets.mpnet`) encodes each map's obstacle point cloud to a code ``Z``;
its planner MLP, with dropout on, proposes the next point from the end of one path towards
the end of another. Planning a problem:

1. **Bidirectional growth** (:func:`connect`): two point sequences grow from ``a`` (the start)
   and ``b`` (the goal), one proposal per step, alternately at the end of each, each proposal
   aimed at the other sequence's end; growth stops as soon as the two ends see each other (a
   free straight segment) or after ``steps`` proposals. The result is the forward sequence
   followed by the reversed backward one, ``a ... b``; when the ends never met, its middle
   segment stays infeasible and is left to replanning.
2. **Cleaning and lazy vertex contraction** (:func:`contract`): interior points inside
   obstacles are dropped (the paper's replanning drops states in collision), then a vertex
   is dropped when the segment between its two neighbours is free. The paper contracts
   greedily from the start; here every pass drops every other vertex of each run of
   droppable ones (dropping two non-adjacent vertices never blocks a segment the other
   needed), until no vertex can be dropped, so the batch contracts in a few data-parallel
   passes. Contraction never makes a segment infeasible and never lengthens the path.
3. **Neural replanning** (``replan_rounds`` rounds at most): the first ``replan_slots``
   infeasible segments ``(p, q)`` of every unfinished path are grown again with step 1 from
   ``p`` to ``q`` (``replan_steps`` proposals each, new dropout masks), spliced in, and the
   path is cleaned and contracted again. A path whose segments are all free is done.
4. **Hybrid** (``mpnet_hybrid`` only): every segment still infeasible is filled by the batched
   A* of :func:`pbjax.planners.make` (``"astar"``) between the cells of its two end points
   (grid paths, kept as their turning points); when some segment has no A* path (an end
   point in a pocket of free space cut off from the rest), the whole problem is planned by A*
   from start to goal. The result is contracted again. A* rather than RRT-Connect: it is
   complete on the grid, so every solvable problem is solved, deterministic, and batched.

Segment checks are eval's exact supercover rule (:func:`pbjax.grid.supercover.segment_blocked`,
the rule :mod:`pbjax.eval.metrics` judges continuous paths by), so a path this planner calls
feasible is one eval calls legal. A path still infeasible after the last round is returned as
its legal prefix: from the start up to its first infeasible segment.

Batching: problems run in chunks of ``chunk`` (one compiled kernel per stage, a fixed shape);
a replanning round plans only the chunks of the problems not done yet, gathered together, so
its cost follows the number of unfinished problems; the rounds stop when every problem is
done. Step caps and buffer sizes depend on the map size only: ``steps = ceil(steps_factor *
(H + W))`` proposals for the first growth, ``replan_steps = ceil(replan_factor * (H + W))``
per replanned segment, ``max_path_len = steps + 2`` waypoints (``4 * (steps + 2)`` for the
hybrid). The optimal path is never read.

Randomness: problem ``i`` draws from ``fold_in(key, i)`` (its point cloud, every dropout mask),
so the same key and ``chunk`` give the same paths (another chunk size draws the same numbers
but batches the network's matrix products differently, whose rounding may differ).

Result: ``path float32[B, L, 2]`` (continuous points, cell coordinates), ``path_len``,
``visited`` None (the search space metric is NaN, as for the sampling planners),
``expansions`` the number of network proposals; ``extras``: ``rounds`` (replanning rounds a
problem went through), ``neural_ok`` (feasible before any classical help) and, for the
hybrid, ``astar_segments`` (segments filled by A*, or -1 when the whole problem was).
Trace (``trace=True``): ``trace_points`` / ``trace_len`` / ``trace_parent``: every growth's end
points and proposals in insertion order, each proposal's parent the point it grew from.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from pbjax.grid.supercover import crossing_cap, point_blocked, segment_blocked, segment_tables
from pbjax.moves import MOVINGAI
from pbjax.planners.registry import register
from pbjax.planners.trace import trace_option
from pbjax.types import PlanResult, Problems, make_problems

__all__ = ["MPNetPlanner", "connect", "contract", "clean", "bad_segments", "make_mpnet", "make_mpnet_hybrid"]


# ---------------------------------------------------------------------------------------------
# per-problem pieces (vmapped over problems); ``t`` is the SegmentTables of one map


def _free(t, a, b, cap):
    return ~segment_blocked(t, a, b, cap=cap)


def bad_segments(t, path, n, *, cap: int) -> jax.Array:
    """``bool[L - 1]``: which of the path's ``n - 1`` segments touch a blocked cell."""
    L = path.shape[0]
    blocked = jax.vmap(lambda a, b: segment_blocked(t, a, b, cap=cap))(path[:-1], path[1:])
    return blocked & (jnp.arange(L - 1) < n - 1)


def _compact(path, n, keep):
    """The points of ``path`` where ``keep`` (and ``< n``), in order, padded by the last one."""
    L = path.shape[0]
    keep = keep & (jnp.arange(L) < n)
    idx = jnp.where(keep, jnp.cumsum(keep) - 1, L)
    out = jnp.zeros_like(path).at[idx].set(path, mode="drop")
    m = jnp.sum(keep).astype(jnp.int32)
    return jnp.where((jnp.arange(L) < m)[:, None], out, out[jnp.maximum(m - 1, 0)]), m


def contract(t, path, n, *, cap: int, max_passes: int | None = None):
    """Lazy vertex contraction: drops vertex ``i`` when the segment ``(i - 1, i + 1)`` is free.

    Each pass drops, in every run of consecutive droppable vertices, the first, third, ...
    (non-adjacent, so each dropped vertex's neighbours stay), and repeats until no vertex is
    droppable or ``max_passes`` passes (default ``2 * L``, more than any path needs) ran.
    Returns ``(path, n)``.
    """
    L = path.shape[0]
    i = jnp.arange(L)
    max_passes = 2 * L if max_passes is None else int(max_passes)

    def droppable(path, n):
        prev, nxt = path[jnp.maximum(i - 1, 0)], path[jnp.minimum(i + 1, L - 1)]
        free = jax.vmap(lambda a, b: _free(t, a, b, cap))(prev, nxt)
        return free & (i >= 1) & (i < n - 1)

    def body(c):
        path, n, k, _ = c
        r = droppable(path, n)
        run_start = jax.lax.cummax(jnp.where(~r, i, -1))
        drop = r & ((i - run_start - 1) % 2 == 0)
        path, n = _compact(path, n, ~drop)
        return path, n, k + 1, jnp.any(drop)

    path, n, _, _ = jax.lax.while_loop(lambda c: c[3] & (c[2] < max_passes), body, (path, n, jnp.int32(0), jnp.bool_(True)))
    return path, n


def connect(step, t, z, a, b, key, *, n_steps: int, cap: int):
    """Bidirectional growth from ``a`` and ``b`` (module docstring, step 1).

    As in the paper, proposals are not collision-checked as they are added (a proposal may
    lie in an obstacle or be reached through one); only the two ends' connection is checked.
    Cleaning, contraction and replanning repair the rest.

    Args:
      step: ``step(z, x, goal, key) -> next`` (the network's planner, dropout on).
      t: the map's segment tables; ``z``: its code; ``a, b``: ``float32[2]``; ``key``: PRNG key.
      n_steps, cap: static cap on network calls and crossing slots per segment check.

    Returns:
      ``(path float32[n_steps + 2, 2], n, met, props float32[n_steps, 2], parent int32[n_steps],
      n_props, calls)``: the path ``a ... b`` (``n`` points), whether the ends met, the
      proposals in order with the index of the point each grew from (0 = ``a``, 1 = ``b``,
      ``2 + j`` = proposal ``j``), how many were added and the network calls made (equal here).
    """
    S = n_steps
    fa = jnp.zeros((S + 1, 2), jnp.float32).at[0].set(a)
    fb = jnp.zeros((S + 1, 2), jnp.float32).at[0].set(b)
    props = jnp.zeros((S, 2), jnp.float32)
    parent = jnp.full((S,), -1, jnp.int32)
    met0 = _free(t, a, b, cap)

    def body(c):
        k, fa, na, fb, nb, ia, ib, props, parent, met = c
        fwd = k % 2 == 0
        end_a, end_b = fa[na - 1], fb[nb - 1]
        x = jnp.where(fwd, end_a, end_b)
        g = jnp.where(fwd, end_b, end_a)
        new = step(z, x, g, jax.random.fold_in(key, k))
        fa = jnp.where(fwd, fa.at[na].set(new), fa)
        fb = jnp.where(fwd, fb, fb.at[nb].set(new))
        props = props.at[k].set(new)
        parent = parent.at[k].set(jnp.where(fwd, ia, ib))
        ia, ib = jnp.where(fwd, 2 + k, ia), jnp.where(fwd, ib, 2 + k)
        na, nb = na + fwd, nb + ~fwd
        met = _free(t, new, g, cap)
        return k + 1, fa, na, fb, nb, ia, ib, props, parent, met

    one = jnp.int32(1)
    c = (jnp.int32(0), fa, one, fb, one, jnp.int32(0), jnp.int32(1), props, parent, met0)
    k, fa, na, fb, nb, _, _, props, parent, met = jax.lax.while_loop(lambda c: ~c[-1] & (c[0] < S), body, c)
    j = jnp.arange(S + 2)
    n = na + nb
    path = jnp.where((j < na)[:, None], fa[jnp.minimum(j, S)], fb[jnp.clip(n - 1 - j, 0, S)])
    path = jnp.where((j < n)[:, None], path, b)
    return path, n, met, props, parent, k, k


def clean(t, path, n):
    """Drops interior points that touch a blocked cell (the end points always stay)."""
    L = path.shape[0]
    i = jnp.arange(L)
    blocked = jax.vmap(lambda p: point_blocked(t, p))(path)
    return _compact(path, n, ~blocked | (i == 0) | (i == n - 1))


def _splice(path, n, seg, local, m, L2):
    """``path`` with the interior points of ``local[k]`` (``m[k]`` points, ends included)
    inserted after vertex ``seg[k]`` (``-1``: slot unused), in a buffer of ``L2`` points."""
    L = path.shape[0]
    K, M = local.shape[:2]
    i = jnp.arange(L)
    hit = seg[None, :] == i[:, None]  # [L, K]
    slot = jnp.argmax(hit, 1)
    has = jnp.any(hit, 1)
    inner = local[slot, 1:-1]  # [L, M - 2, 2]
    cnt = jnp.where(has, m[slot] - 2, 0)
    cand = jnp.concatenate([path[:, None], inner], 1)  # [L, M - 1, 2]
    ok = jnp.concatenate([(i < n)[:, None], (jnp.arange(M - 2)[None, :] < cnt[:, None]) & (i < n)[:, None]], 1)
    cand, ok = cand.reshape(-1, 2), ok.reshape(-1)
    idx = jnp.where(ok, jnp.cumsum(ok) - 1, L2)
    out = jnp.zeros((L2, 2), jnp.float32).at[idx].set(cand, mode="drop")
    total = jnp.sum(ok).astype(jnp.int32)
    m_out = jnp.minimum(total, L2)
    out = jnp.where((jnp.arange(L2) < m_out)[:, None], out, out[jnp.maximum(m_out - 1, 0)])
    return out, m_out, total > L2


def _fit(path, n, L):
    """The first ``L`` points of ``path`` and whether all ``n`` fit."""
    return path[:L], jnp.minimum(n, L), n <= L


# ---------------------------------------------------------------------------------------------
# chunk kernels


def _network(graphdef, state):
    from flax import nnx

    return nnx.merge(graphdef, state)


def _stepper(net, occ):
    """``step(z, x, g, key)`` of ``net`` on the map ``occ: bool[H, W]`` (its local windows
    when it has them)."""
    if not net.patch:
        return net.step
    padded = net.pad_map(occ)
    return lambda z, x, g, key: net.step(z, x, g, key, net.window(padded, x))


@partial(jax.jit, static_argnames=("graphdef", "n_points", "n_steps", "cap", "L"))
def _initial_kernel(state, occ, start, goal, keys, *, graphdef, n_points, n_steps, cap, L):
    """Codes, first growth, cleaning and contraction of a chunk of problems."""
    from pbjax.maps.pointcloud import to_point_cloud

    net = _network(graphdef, state)
    kp = jax.vmap(lambda k: jax.random.fold_in(k, 0))(keys)
    kg = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)
    pts = jax.vmap(lambda k, o: to_point_cloud(k, o[None], n_points)[0])(kp, occ)
    z = net.encode(pts)
    tabs = jax.vmap(segment_tables)(occ)
    s, g = start.astype(jnp.float32), goal.astype(jnp.float32)

    def one(t, o, z, a, b, k):
        path, n, _, props, parent, n_props, calls = connect(_stepper(net, o), t, z, a, b, k, n_steps=n_steps, cap=cap)
        path, n = clean(t, path, n)
        path, n = contract(t, path, n, cap=cap)
        path, n, _ = _fit(path, n, L)
        return path, n, jnp.any(bad_segments(t, path, n, cap=cap)), props, parent, n_props, calls

    return (z, *jax.vmap(one)(tabs, occ, z, s, g, kg))


@partial(jax.jit, static_argnames=("graphdef", "n_steps", "cap", "slots"))
def _replan_kernel(state, occ, z, path, n, keys, rnd, *, graphdef, n_steps, cap, slots):
    """One replanning round of a chunk of unfinished problems."""
    net = _network(graphdef, state)
    tabs = jax.vmap(segment_tables)(occ)
    L = path.shape[1]
    L2 = L + slots * n_steps

    def one(t, o, z, path, n, key):
        bad = bad_segments(t, path, n, cap=cap)
        rank = jnp.cumsum(bad) - 1
        j = jnp.arange(L - 1)
        seg = jnp.stack([jnp.max(jnp.where(bad & (rank == s), j, -1)) for s in range(slots)])
        a, b = path[jnp.maximum(seg, 0)], path[jnp.maximum(seg, 0) + 1]
        kr = jax.random.fold_in(jax.random.fold_in(key, 2), rnd)
        ks = jax.vmap(lambda s: jax.random.fold_in(kr, s))(jnp.arange(slots))
        step = _stepper(net, o)
        grow = jax.vmap(lambda a, b, k: connect(step, t, z, a, b, k, n_steps=n_steps, cap=cap))
        local, m, _, props, parent, n_props, calls = grow(a, b, ks)
        n_props, calls = jnp.where(seg >= 0, n_props, 0), jnp.where(seg >= 0, calls, 0)
        new, m2, over = _splice(path, n, seg, local, m, L2)
        new, m2 = clean(t, new, m2)
        new, m2 = contract(t, new, m2, cap=cap)
        new, m2, fits = _fit(new, m2, L)
        keep_old = over | ~fits
        path = jnp.where(keep_old, path, new)
        n = jnp.where(keep_old, n, m2)
        return path, n, jnp.sum(bad_segments(t, path, n, cap=cap)), a, b, seg, props, parent, n_props, calls

    return jax.vmap(one)(tabs, occ, z, path, n, keys)


@partial(jax.jit, static_argnames=("cap",))
def _finish_kernel(occ, path, n, *, cap):
    """Contraction, then the legal prefix of each path (up to its first infeasible segment)."""
    tabs = jax.vmap(segment_tables)(occ)

    def one(t, path, n):
        path, n = contract(t, path, n, cap=cap)
        bad = bad_segments(t, path, n, cap=cap)
        first = jnp.min(jnp.where(bad, jnp.arange(bad.shape[0]), n - 1))
        m = jnp.minimum(n, first + 1)
        return jnp.where((jnp.arange(path.shape[0]) < m)[:, None], path, path[m - 1]), m

    return jax.vmap(one)(tabs, path, n)


@partial(jax.jit, static_argnames=("cap",))
def _bad_kernel(occ, path, n, *, cap):
    """``bool[C, L - 1]``: the infeasible segments of a chunk of paths."""
    return jax.vmap(lambda o, p, m: bad_segments(segment_tables(o), p, m, cap=cap))(occ, path, n)


# ---------------------------------------------------------------------------------------------


def _turning_points(cells: np.ndarray) -> np.ndarray:
    """The first, last and every direction-changing cell of a grid path ``int[n, 2]``."""
    if len(cells) <= 2:
        return cells
    d = np.diff(cells, axis=0)
    turn = np.any(d[1:] != d[:-1], axis=1)
    return np.concatenate([cells[:1], cells[1:-1][turn], cells[-1:]])


class MPNetPlanner:
    """MPNet behind the planner interface (module docstring).

    Args:
      name: planner name.
      model: a :class:`pbjax.nets.mpnet.MPNet`; ``config``: its :class:`pbjax.nets.NetworkConfig`.
      hybrid: fill the segments still infeasible after replanning with A*.
      steps_factor, replan_factor: proposal caps as multiples of ``H + W``.
      replan_rounds: replanning rounds at most; replan_slots: segments replanned per path and round.
      patience: a path stops being replanned after this many rounds in a row without fewer
        infeasible segments than its best so far (None: never; it runs every round).
      n_points: obstacle points per map (default: the model config's).
      dropout: the planner MLP's dropout rate at planning time (default: the one it was trained with).
      chunk: problems per compiled call.
      trace: record the proposals (module docstring).
    """

    def __init__(self, name, model, config, *, hybrid=False, steps_factor=0.25, replan_factor=0.125, replan_rounds=20,
                 replan_slots=4, patience=None, n_points=None, dropout=None, chunk=256, trace=False):
        from flax import nnx

        if patience is not None and (isinstance(patience, bool) or not isinstance(patience, (int, np.integer)) or patience < 1):
            raise ValueError(f"patience: expected None or an int >= 1, got {patience!r}")
        self.patience = np.iinfo(np.int32).max if patience is None else int(patience)

        if dropout is not None:
            if isinstance(dropout, bool) or not isinstance(dropout, (int, float)) or not 0.0 <= dropout < 1.0:
                raise ValueError(f"dropout: expected a rate in [0, 1), got {dropout!r}")
            model.dropout = float(dropout)

        for arg, v in (("steps_factor", steps_factor), ("replan_factor", replan_factor)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ValueError(f"{arg}: expected a number > 0, got {v!r}")
        for arg, v, lo in (("replan_rounds", replan_rounds, 0), ("replan_slots", replan_slots, 1), ("chunk", chunk, 1)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{arg}: expected an int >= {lo}, got {v!r}")
        if not isinstance(hybrid, bool):
            raise ValueError(f"hybrid: must be True or False, got {hybrid!r}")
        self.name = name
        self.config = config
        self.movement = MOVINGAI  # eval judges continuous paths by the supercover rule; grid paths of the hybrid's A* under MovingAI
        self.hybrid = hybrid
        self.steps_factor, self.replan_factor = float(steps_factor), float(replan_factor)
        self.replan_rounds, self.replan_slots, self.chunk = int(replan_rounds), int(replan_slots), int(chunk)
        self.n_points = int(config.model.n_points if n_points is None else n_points)
        if self.n_points < 1:
            raise ValueError(f"n_points: expected an int >= 1, got {n_points!r}")
        self.trace = bool(trace_option(trace))
        self._graphdef, self._state = nnx.split(model)
        self._astar = None

    def sizes(self, shape) -> dict:
        """Step caps and buffer sizes for maps of spatial ``shape`` (functions of the size only)."""
        h, w = shape
        steps = max(2, int(math.ceil(self.steps_factor * (h + w))))
        replan = max(2, int(math.ceil(self.replan_factor * (h + w))))
        L = steps + 2
        return dict(steps=steps, replan_steps=replan, max_path_len=4 * L if self.hybrid else L, L=L,
                    cap=crossing_cap(math.hypot(h, w)))

    def _chunks(self, idx: np.ndarray):
        c = self.chunk
        for lo in range(0, len(idx), c):
            part = idx[lo : lo + c]
            yield part, np.concatenate([part, np.repeat(part[-1:], c - len(part))])

    def plan(self, key: jax.Array, problems: Problems) -> PlanResult:
        """Plans every problem (module docstring); ``key`` seeds the point clouds and dropout."""
        if problems.ndim != 2:
            raise ValueError(f"problems: planner {self.name!r} handles 2D maps only, got {problems.ndim}D")
        B = problems.batch_size
        sz = self.sizes(problems.shape)
        L, cap, S, R, K = sz["L"], sz["cap"], sz["steps"], sz["replan_steps"], self.replan_slots
        keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(B, dtype=jnp.uint32))
        rows = np.arange(B) if problems.map_index is None else np.asarray(problems.map_index)
        maps = problems.maps
        start, goal = jnp.asarray(problems.start), jnp.asarray(problems.goal)
        Z = np.zeros((B, self.config.model.latent), np.float32)
        path = np.zeros((B, L, 2), np.float32)
        plen = np.zeros(B, np.int32)
        bad = np.zeros(B, bool)
        expans = np.zeros(B, np.int32)
        rounds = np.zeros(B, np.int32)
        traces = [[] for _ in range(B)] if self.trace else None
        opts = dict(graphdef=self._graphdef, cap=cap)
        for part, idx in self._chunks(np.arange(B)):
            out = _initial_kernel(self._state, maps[rows[idx]], start[idx], goal[idx], keys[idx], n_points=self.n_points,
                                  n_steps=S, L=L, **opts)
            z, p, n, bd, props, parent, used, calls = jax.device_get(out)
            k = len(part)
            Z[part], path[part], plen[part], bad[part], expans[part] = z[:k], p[:k], n[:k], bd[:k], calls[:k]
            if traces is not None:
                s, g = np.asarray(start[idx], np.float32), np.asarray(goal[idx], np.float32)
                for j, i in enumerate(part):
                    traces[i].append((s[j], g[j], props[j, : used[j]], parent[j, : used[j]]))
        best = np.full(B, np.iinfo(np.int32).max, np.int64)
        stall = np.zeros(B, np.int32)
        for r in range(self.replan_rounds):
            live = np.flatnonzero(bad & (stall < self.patience))
            if live.size == 0:
                break
            for part, idx in self._chunks(live):
                out = _replan_kernel(self._state, maps[rows[idx]], jnp.asarray(Z[idx]), jnp.asarray(path[idx]), jnp.asarray(plen[idx]),
                                     keys[idx], jnp.int32(r), n_steps=R, slots=K, **opts)
                p, n, nbad, a, b, seg, props, parent, used, calls = jax.device_get(out)
                k = len(part)
                path[part], plen[part], bad[part] = p[:k], n[:k], nbad[:k] > 0
                better = nbad[:k] < best[part]
                stall[part] = np.where(better, 0, stall[part] + 1)
                best[part] = np.minimum(best[part], nbad[:k])
                expans[part] += calls[:k].sum(1)
                rounds[part] += 1
                if traces is not None:
                    for j, i in enumerate(part):
                        for s in range(K):
                            if seg[j, s] >= 0:
                                traces[i].append((a[j, s], b[j, s], props[j, s, : used[j, s]], parent[j, s, : used[j, s]]))
        neural_ok = ~bad
        extras = {"rounds": jnp.asarray(rounds), "neural_ok": jnp.asarray(neural_ok)}
        Lout = sz["max_path_len"]
        if self.hybrid:
            path, plen, filled = self._fill(problems, rows, path, plen, bad, Lout)
            extras["astar_segments"] = jnp.asarray(filled)
        out_p = np.empty((B, Lout, 2), np.float32)
        out_n = np.empty(B, np.int32)
        for part, idx in self._chunks(np.arange(B)):
            p, n = jax.device_get(_finish_kernel(maps[rows[idx]], jnp.asarray(path[idx]), jnp.asarray(plen[idx]), cap=cap))
            out_p[part], out_n[part] = p[: len(part)], n[: len(part)]
        if traces is not None:
            extras.update(self._trace_arrays(traces, sz))
        return PlanResult(path=jnp.asarray(out_p), path_len=jnp.asarray(out_n), visited=None, expansions=jnp.asarray(expans),
                          extras=extras)

    def _fill(self, problems, rows, path, plen, bad, Lout):
        """The hybrid's A* (module docstring, step 4): paths padded to ``Lout`` points."""
        from pbjax.planners import make

        if self._astar is None:
            self._astar = make("astar")
        B = len(plen)
        out = np.repeat(path[:, -1:], Lout, 1)
        out[:, : path.shape[1]] = path
        filled = np.zeros(B, np.int32)
        live = np.flatnonzero(bad)
        if live.size == 0:
            return out, plen.copy(), filled
        maps = np.asarray(problems.maps)
        cap = self.sizes(problems.shape)["cap"]
        segbad = np.zeros((B, path.shape[1] - 1), bool)
        for part, idx in self._chunks(live):
            sb = _bad_kernel(problems.maps[rows[idx]], jnp.asarray(path[idx]), jnp.asarray(plen[idx]), cap=cap)
            segbad[part] = np.asarray(sb)[: len(part)]
        segs = []  # (problem, segment index, start cell, goal cell)
        for i in live:
            p = path[i, : plen[i]]
            for s in range(plen[i] - 1):
                if segbad[i, s]:
                    segs.append((i, s, np.floor(p[s] + 0.5).astype(np.int32), np.floor(p[s + 1] + 0.5).astype(np.int32)))
        # whole problems too, for those with a segment A* cannot fill
        whole = [(i, -1, np.asarray(problems.start[i]), np.asarray(problems.goal[i])) for i in live]
        allq = segs + whole
        res = self._run_astar(maps, rows, allq)
        by_seg = {(q[0], q[1]): r for q, r in zip(allq, res)}
        new_len = plen.copy()
        for i in live:
            p = path[i, : plen[i]]
            pts, ok = [p[0]], True
            for s in range(plen[i] - 1):
                if (i, s) in by_seg:
                    cells = by_seg[(i, s)]
                    if cells is None:
                        ok = False
                        break
                    pts.extend(_turning_points(cells).astype(np.float32))
                pts.append(p[s + 1])
            pts = np.asarray(pts, np.float32)
            filled[i] = sum(1 for q in segs if q[0] == i)
            if not ok or len(pts) > Lout:
                cells = by_seg[(i, -1)]
                filled[i] = -1
                pts = np.asarray(problems.start[i], np.float32)[None] if cells is None else _turning_points(cells).astype(np.float32)
                if len(pts) > Lout:  # cannot happen on maps up to (H + W) turns; kept as the legal prefix
                    pts = pts[:Lout]
            out[i, : len(pts)] = pts
            out[i, len(pts) :] = pts[-1]
            new_len[i] = len(pts)
        return out, new_len, filled

    def _run_astar(self, maps, rows, queries):
        """A* paths (``int[n, 2]`` cells, or None when there is none) for ``(problem, seg, a, b)``."""
        c = 64
        out = []
        for lo in range(0, len(queries), c):
            qs = queries[lo : lo + c]
            pad = qs + [qs[-1]] * (c - len(qs))
            p = make_problems(maps, np.stack([q[2] for q in pad]), np.stack([q[3] for q in pad]),
                              map_index=np.asarray([rows[q[0]] for q in pad], np.int32), check_free=False)
            r = self._astar.plan(jax.random.key(0), p)
            pp, nn = np.asarray(r.path), np.asarray(r.path_len)
            out.extend(pp[j, : nn[j]].astype(np.int32) if nn[j] > 0 else None for j in range(len(qs)))
        return out

    def _trace_arrays(self, traces, sz):
        T = 2 + sz["steps"] + self.replan_rounds * self.replan_slots * (2 + sz["replan_steps"])
        B = len(traces)
        pts = np.zeros((B, T, 2), np.float32)
        par = np.full((B, T), -1, np.int32)
        tl = np.zeros(B, np.int32)
        for i, items in enumerate(traces):
            n = 0
            for a, b, props, parent in items:
                base = n
                pts[i, n], pts[i, n + 1] = a, b
                k = len(props)
                pts[i, n + 2 : n + 2 + k] = props
                par[i, n + 2 : n + 2 + k] = base + parent
                n += 2 + k
            tl[i] = n
            pts[i, n:] = pts[i, max(n - 1, 0)]
        return {"trace_points": jnp.asarray(pts), "trace_len": jnp.asarray(tl), "trace_parent": jnp.asarray(par)}


def _load(checkpoint, init_seed, config):
    """``(model, NetworkConfig)``: both MPNet planners run the one ``mpnet`` network."""
    from pbjax.planners.learned import load_model

    return load_model("mpnet", checkpoint, config, init_seed, train_hint="pbjax.train.mpnet_data.train_mpnet")


def _factory(name, hybrid):
    def factory(checkpoint=None, init_seed=None, config=None, steps_factor=0.25, replan_factor=0.125, replan_rounds=20,
                replan_slots=4, patience=None, n_points=None, dropout=None, chunk=256, trace=False):
        model, net = _load(checkpoint, init_seed, config)
        return MPNetPlanner(name, model, net, hybrid=hybrid, steps_factor=steps_factor, replan_factor=replan_factor,
                            replan_rounds=replan_rounds, replan_slots=replan_slots, patience=patience, n_points=n_points, dropout=dropout,
                            chunk=chunk, trace=trace)

    return factory


import pbjax.nets.mpnet  # noqa: E402,F401  (registers the network for load_network)

make_mpnet = register("mpnet", _factory("mpnet", False), family="learned", backend="jax", dims=(2,),
                      description="MPNet (Qureshi et al. 2019): point-cloud encoder + stochastic planner MLP, bidirectional, "
                                  "lazy contraction, neural replanning (neural only)")
make_mpnet_hybrid = register("mpnet_hybrid", _factory("mpnet_hybrid", True), family="learned", backend="jax", dims=(2,),
                             description="MPNet with its hybrid fallback: segments still infeasible after neural replanning "
                                         "are filled by A*")
