"""sPRM (simplified PRM) as a batched JAX kernel, 2D and 3D.

The definition of :func:`pbjax.planners.sampling.sprm` (Kavraki et al. 1996, as named by
Karaman & Frazzoli 2011), registered as ``sprm`` (the OMPL-RNG version is ``sprm_ompl``):

1. draw ``n_samples`` valid uniform samples in the map's box ``[-0.5, extent - 0.5]`` per
   axis (a sample is valid when no cell it touches is blocked), in rounds of ``n_samples``
   draws, keeping the first valid ones in draw order, at most ``max_draws`` draws;
2. the roadmap's vertices are start, goal and the samples (vertex 0, 1, 2...); every pair
   closer than ``radius`` (``|p - q| <= radius``) whose segment is free is an edge. The
   segment check is eval's supercover rule (:mod:`pbjax.grid.supercover`), so an edge is legal
   exactly when eval would judge it legal;
3. the shortest roadmap path from start to goal (Dijkstra on the dense ``V x V`` weight
   matrix, ``V = n_samples + 2``), its waypoints the vertices.

The default ``radius`` is the PRM* radius of Karaman & Frazzoli
(:func:`pbjax.planners.sampling.prm_star_radius`) for the samples found and the free cells of
the map inside its extent, capped at that radius for ``n_samples`` samples and a map with no
obstacles (the cap only binds when fewer than ``n_samples`` samples were found).

Randomness: problem ``i`` draws from ``fold_in(key, i)``, so a problem's result depends on
the key and its index only, not on the batch it is planned in or on ``lanes``.

Batching: problems run ``lanes`` at a time, the groups one after the other inside one
compiled call (``lax.map``); the compiled kernel splits each group over ``threads`` CPU
threads (so ``plan`` stays one traceable call), the JAX kernel cuts the batch into ``threads``
parts planned from as many host threads. Every problem does about the same work (one
sampling round, about ``V * 2**nd * (1 + 1/nd) * log(n_samples) / 2`` edge checks with the default radius, ``V`` Dijkstra steps).
Candidate pairs are found in the vertices sorted along the first axis (a window of offsets
per round, rounds until every vertex's partners are behind it) and checked ``edge_chunk`` at a
time until all are checked, so no pair is ever dropped.

Result (``PlanResult``): ``path: float32[B, V, nd]`` (``path_len`` waypoints, 0 when the goal
is not in the start's roadmap component; padded by repeating the last waypoint, the start on
failure), ``visited`` None by default (search-space metric NaN); with ``search_space=True``
the cells of the vertices and of the roadmap edges as :func:`pbjax.planners._grid.visited_cells`
marks them (the OMPL-RNG version's definition; about 5x the planning time),
``expansions`` the number of vertices, and ``extras``:
``vertices`` (``float32[B, V, nd]``, start, goal, samples; rows past ``2 + n_found`` unused),
``n_found`` (valid samples), ``draws`` (uniform draws made), ``hit_max_draws``, ``radius``,
``candidates`` (pairs within the radius), ``edges`` (free ones) and ``cost`` (float32 roadmap
path length, inf on failure).

Trace (``trace=True``, off by default; :mod:`pbjax.planners.trace`): the roadmap as
``trace_points`` / ``trace_parent`` / ``trace_len`` (:func:`pbjax.planners.trace.tree_trace`):
its vertices in draw order (start, goal, samples; parent -1), then every edge, ordered by its
newer vertex, as that vertex again with the older one as its parent. It runs the JAX kernel
(whose weight matrix holds the edges) and assembles the traces on the host, padded to the
batch's longest: trace a few problems, not a benchmark.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import os
import math
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.grid.supercover import crossing_cap, point_blocked, segment_blocked, segment_tables, segment_visit_cells
from pbjax.moves import MOVINGAI, MovementModel
from pbjax import _ffi
from pbjax.planners.common import reverse_paths
from pbjax.planners.registry import register
from pbjax.planners.sampling import prm_star_radius
from pbjax.planners.trace import trace_option, tree_trace
from pbjax.types import PlanResult, Problems, validate_problems

__all__ = ["SPRMPlanner", "make_sprm", "problem_keys", "box_bounds"]


@functools.partial(jax.jit, static_argnames=("n",))
def problem_keys(key: jax.Array, n: int) -> jax.Array:
    """One PRNG key per problem: ``fold_in(key, i)`` for ``i < n`` (independent of the batch size)."""
    return jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(n, dtype=jnp.uint32))


def run_split(fn, b: int, threads: int, args: tuple):
    """``fn(*args)`` on the batch (axis 0 of every argument, ``b`` rows) cut into ``threads``
    equal parts (the last padded with copies of the last row), run from that many threads
    (XLA runs each call on the calling thread's share of the CPU), and joined again."""
    if threads <= 1 or b < 2:
        return fn(*args)
    part = -(-b // threads)
    idx = np.minimum(np.arange(part * threads), b - 1)
    pieces = [tuple(a[idx[t * part : (t + 1) * part]] for a in args) for t in range(threads)]
    with concurrent.futures.ThreadPoolExecutor(threads) as ex:
        outs = list(ex.map(lambda p: jax.block_until_ready(fn(*p)), pieces))
    return jax.tree.map(lambda *xs: jnp.concatenate(xs)[:b], *outs)


def box_bounds(extent: jax.Array):
    """The sampling box of a map of ``extent`` cells: ``(-0.5, extent - 0.5)`` per axis, float32."""
    hi = extent.astype(jnp.float32) - 0.5
    return jnp.full_like(hi, -0.5), hi


def _prm_star_radius_jax(n, free_volume, nd: int):
    """:func:`pbjax.planners.sampling.prm_star_radius` in float32 for traced ``n`` and volume."""
    unit_ball = math.pi ** (nd / 2) / math.gamma(nd / 2 + 1)
    n = jnp.maximum(n.astype(jnp.float32), 2.0)
    c = 2.0 * (1 + 1 / nd) ** (1 / nd)
    return c * (free_volume / unit_ball) ** (1 / nd) * (jnp.log(n) / n) ** (1 / nd)


def _free_volume(occ, extent):
    inside = jnp.ones(occ.shape, bool)
    for k in range(occ.ndim):
        shape = [1] * occ.ndim
        shape[k] = occ.shape[k]
        inside = inside & (jnp.arange(occ.shape[k]).reshape(shape) < extent[k])
    return jnp.sum(inside & ~occ).astype(jnp.float32)


def _sample(key, tables, lo, hi, *, n: int, rounds: int):
    """The first ``n`` valid uniform samples of up to ``rounds`` rounds of ``n`` draws:
    ``(points float32[n, nd], found, draws)``."""
    nd = lo.shape[0]

    def cond(s):
        _, found, _, r = s
        return (found < n) & (r < rounds)

    def body(s):
        buf, found, draws, r = s
        q = jax.random.uniform(jax.random.fold_in(key, r), (n, nd), jnp.float32, lo, hi)
        ok = ~jax.vmap(lambda p: point_blocked(tables, p))(q)
        rank = jnp.cumsum(ok.astype(jnp.int32))
        pos = found + rank - 1
        buf = buf.at[jnp.where(ok & (pos < n), pos, n)].set(q, mode="drop")
        need = n - found
        last = jnp.argmax(rank >= need)  # the draw that fills the buffer, if any
        draws = draws + jnp.where(rank[-1] >= need, last + 1, n)
        return buf, jnp.minimum(found + rank[-1], n), draws, r + 1

    buf, found, draws, _ = lax.while_loop(cond, body, (jnp.zeros((n, nd), jnp.float32), jnp.int32(0), jnp.int32(0), jnp.int32(0)))
    return buf, found, draws


def _dijkstra(w, source: int, target: int):
    """Dense Dijkstra on ``w: float32[V, V]`` (inf = no edge) from ``source`` until ``target``
    is settled: ``(dist, parent)``, ``parent = -1`` for the source and unreached vertices.
    Ties pop the lowest vertex index."""
    v = w.shape[0]
    iv = jnp.arange(v, dtype=jnp.int32)
    dist = jnp.full((v,), jnp.inf, jnp.float32).at[source].set(0.0)
    parent = jnp.full((v,), -1, jnp.int32)
    done = jnp.zeros((v,), bool)

    def body(s):
        dist, parent, done, _ = s
        key = jnp.where(done, jnp.inf, dist)
        du = jnp.min(key)
        u = jnp.min(jnp.where(key == du, iv, v))  # two plain reductions (an argmin is slower)
        live = jnp.isfinite(du)
        u = jnp.where(live, u, 0)
        done = done | ((iv == u) & live)
        alt = du + w[u]
        better = live & ~done & (alt < dist)
        dist = jnp.where(better, alt, dist)
        parent = jnp.where(better, u, parent)
        return dist, parent, done, ~live | (u == target)

    dist, parent, _, _ = lax.while_loop(lambda s: ~s[3], body, (dist, parent, done, jnp.bool_(False)))
    return dist, parent


def _walk(parent, verts, target: int):
    """The vertices from ``target`` back to the source along ``parent``: ``(rev float32[V, nd],
    count)`` (``rev[0]`` is the target)."""
    v = parent.shape[0]

    def cond(s):
        node, k, _ = s
        return (node >= 0) & (k < v)

    def body(s):
        node, k, rev = s
        return parent[node], k + 1, rev.at[k].set(verts[node])

    _, k, rev = lax.while_loop(cond, body, (jnp.int32(target), jnp.int32(0), jnp.zeros_like(verts)))
    return rev, k


def _roadmap(tables, verts, valid, r, vis, *, window: int, edge_chunk: int, cap: int, search_space: bool):
    """The roadmaps of a group of lanes (leading axis ``c`` on every argument):
    ``(w float32[c, V, V] (inf = no edge), visited, candidate pairs int32[c])``.

    Candidate pairs come from each lane's vertices sorted by their first coordinate: pair
    ``(i, i + o)`` of the sorted order for offsets ``o`` in rounds of ``window``, until no
    vertex has a later one within ``r`` on that axis. Each round's pairs within ``r`` are
    compacted and their segments checked ``edge_chunk`` at a time. The loops run over the
    group (until every lane is done) and update the lanes' arrays by scatters that drop what
    a lane does not use, so the ``V x V`` matrices are never selected per step."""
    c, v, nd = verts.shape
    order = jnp.argsort(jnp.where(valid, verts[..., 0], jnp.inf), axis=1).astype(jnp.int32)
    sv = jnp.take_along_axis(verts, order[..., None], axis=1)
    sval = jnp.take_along_axis(valid, order, axis=1)
    x = jnp.where(sval, sv[..., 0], jnp.inf)
    iv = jnp.arange(v, dtype=jnp.int32)
    slot = jnp.arange(edge_chunk, dtype=jnp.int32)
    offs = jnp.arange(window, dtype=jnp.int32)

    def more(x, r, q):  # some vertex has a partner at the round's first offset within r on axis 0
        j = iv + q * window + 1
        return jnp.any((j < v) & (x[jnp.minimum(j, v - 1)] - x <= r))

    pad = jnp.full((c, v + window, nd), jnp.inf, jnp.float32)
    svp = jnp.concatenate([sv, pad], axis=1)  # a round's partners at offset o are one slice of this
    valp = jnp.concatenate([sval, jnp.zeros((c, v + window), bool)], axis=1)

    def pairs(sv, svp, sval, valp, r, q):  # the round's candidate pairs of one lane, in [V * window] order
        first = q * window + 1

        def at_offset(run, o):  # partners i + first + o, and each row's running count of candidates
            part = lax.dynamic_slice_in_dim(svp, first + o, v, axis=0)
            pv = lax.dynamic_slice_in_dim(valp, first + o, v, axis=0)
            diff = part - sv
            d = jnp.sqrt(jnp.sum(diff * diff, axis=-1))
            cand = pv & sval & (d <= r)
            run = run + cand.astype(jnp.int32)
            return run, (cand, run, d)

        counts, (cand, incl, d) = lax.scan(at_offset, jnp.zeros((v,), jnp.int32), jnp.arange(window, dtype=jnp.int32))
        cand, incl, d = cand.T, incl.T, d.T  # [V, window]
        before = jnp.cumsum(counts) - counts
        pos = (before[:, None] + incl - 1).reshape(-1)
        jc = jnp.minimum(iv[:, None] + first + offs[None, :], v - 1)
        return cand.reshape(-1), pos, jnp.sum(counts), jc.reshape(-1), d.reshape(-1)

    def edges(tables, sv, order, flat, pos, total, jflat, dflat, off):  # one chunk of one lane
        sel = flat & (pos >= off) & (pos < off + edge_chunk)
        lst = jnp.zeros((edge_chunk,), jnp.int32).at[jnp.where(sel, pos - off, edge_chunk)].set(
            jnp.arange(flat.shape[0], dtype=jnp.int32), mode="drop")
        i, j = lst // window, jflat[lst]
        free = (off + slot < total) & ~jax.vmap(lambda a, b: segment_blocked(tables, a, b, cap=cap, ends=False))(sv[i], sv[j])
        return free, order[i], order[j], dflat[lst], sv[i], sv[j]

    def set_w(w, free, oi, oj, dij):
        return w.at[jnp.where(free, oi, v), oj].set(dij, mode="drop").at[jnp.where(free, oj, v), oi].set(dij, mode="drop")

    def mark_edges(vis, free, a, b):  # one flat scatter for the whole group (a vmapped one is slower)
        cells, ok = jax.vmap(jax.vmap(functools.partial(segment_visit_cells, cap=cap)))(a, b)  # [c, E, M, nd]
        ok = ok & free[:, :, None]
        lane = jnp.broadcast_to(jnp.arange(c, dtype=jnp.int32)[:, None, None, None], cells.shape[:-1] + (1,))
        return _mark(vis, jnp.concatenate([lane, cells], axis=-1).reshape(-1, nd + 1), ok.reshape(-1))

    def round_body(st):
        q, w, vis, ncand = st
        flat, pos, total, jflat, dflat = jax.vmap(pairs, in_axes=(0, 0, 0, 0, 0, None))(sv, svp, sval, valp, r, q)

        def chunk_body(cs):
            off, w, vis = cs
            free, oi, oj, dij, a, b = jax.vmap(edges, in_axes=(0,) * 8 + (None,))(tables, sv, order, flat, pos, total, jflat, dflat, off)
            w = jax.vmap(set_w)(w, free, oi, oj, dij)
            if search_space:
                vis = mark_edges(vis, free, a, b)
            return off + edge_chunk, w, vis

        _, w, vis = lax.while_loop(lambda cs: jnp.any(cs[0] < total), chunk_body, (jnp.int32(0), w, vis))
        return q + 1, w, vis, ncand + total

    def round_cond(st):
        return jnp.any(jax.vmap(more, in_axes=(0, 0, None))(x, r, st[0]))

    w0 = jnp.full((c, v, v), jnp.inf, jnp.float32)
    _, w, vis, ncand = lax.while_loop(round_cond, round_body, (jnp.int32(0), w0, vis, jnp.zeros((c,), jnp.int32)))
    return w, vis, ncand


def _prepare(occ, start, goal, extent, key, radius, *, n: int, rounds: int, r_cap: float, search_space: bool):
    """One problem's tables, vertices (start, goal, samples), their validity, radius and sampling counts."""
    nd = occ.ndim
    tables = segment_tables(occ)
    lo, hi = box_bounds(extent)
    samples, found, draws = _sample(key, tables, lo, hi, n=n, rounds=rounds)
    s = start.astype(jnp.float32)
    g = goal.astype(jnp.float32)
    verts = jnp.concatenate([s[None], g[None], samples])  # [V, nd]
    valid = jnp.concatenate([~point_blocked(tables, s)[None], ~point_blocked(tables, g)[None], jnp.arange(n) < found])
    default_r = jnp.minimum(_prm_star_radius_jax(found, _free_volume(occ, extent), nd), r_cap)
    r = jnp.where(radius > 0, radius, default_r)
    vis = jnp.zeros(occ.shape, bool)
    if search_space:
        vis = _mark(vis, jnp.floor(verts + 0.5).astype(jnp.int32), valid)
    return tables, verts, valid, r, vis, found, draws


def _finish(w, verts):
    """Shortest roadmap path start (0) -> goal (1): ``(reversed waypoints, path_len, cost, edges)``."""
    dist, parent = _dijkstra(w, 0, 1)
    rev, k = _walk(parent, verts, 1)
    plen = jnp.where(jnp.isfinite(dist[1]), k, 0)
    return rev, plen, dist[1], (jnp.sum(jnp.isfinite(w)) // 2).astype(jnp.int32)


def _roadmap_compiled(occ, verts, valid, r, threads: int = 1):
    """Roadmap and query of a group of problems in the compiled CPU kernel
    (``_csrc/sprm_ffi.cc``: the same pairs, segment rule, float32 lengths and Dijkstra as
    :func:`_roadmap` + :func:`_finish`): ``(reversed waypoints, path_len, cost, candidates, edges)``."""
    c, v, nd = verts.shape
    out = (
        jax.ShapeDtypeStruct((c, v, nd), jnp.float32),
        jax.ShapeDtypeStruct((c,), jnp.int32),
        jax.ShapeDtypeStruct((c,), jnp.float32),
        jax.ShapeDtypeStruct((c,), jnp.int32),
        jax.ShapeDtypeStruct((c,), jnp.int32),
    )
    call = jax.ffi.ffi_call("pbjax_sprm", out, vmap_method="sequential")
    return call(occ.astype(jnp.bool_), verts.astype(jnp.float32), valid.astype(jnp.bool_), r.astype(jnp.float32), threads=int(threads))


def _sprm_group(occ, start, goal, extent, keys, radius, *, n: int, rounds: int, r_cap: float, cap: int,
                window: int, edge_chunk: int, search_space: bool, impl: str = "jax", threads: int = 1, trace: bool = False):
    """sPRM (module docstring) on a group of problems planned side by side; ``radius`` <= 0
    means the PRM* default; ``impl`` ``"compiled"`` builds the roadmap and answers the query
    in the compiled CPU kernel (``search_space`` False only), over ``threads`` CPU threads;
    ``trace`` (``impl="jax"`` only) adds the roadmap's weight matrix as ``extras["weights"]``."""
    prep = functools.partial(_prepare, n=n, rounds=rounds, r_cap=r_cap, search_space=search_space)
    tables, verts, valid, r, vis, found, draws = jax.vmap(prep, in_axes=(0, 0, 0, 0, 0, None))(occ, start, goal, extent, keys, radius)
    if impl == "compiled":
        rev, plen, cost, total, edges = _roadmap_compiled(occ, verts, valid, r, threads)
    else:
        w, vis, total = _roadmap(tables, verts, valid, r, vis, window=window, edge_chunk=edge_chunk, cap=cap, search_space=search_space)
        rev, plen, cost, edges = jax.vmap(_finish)(w, verts)
    extras = dict(vertices=verts, n_found=found, draws=draws, hit_max_draws=found < n, radius=r, candidates=total,
                  edges=edges, cost=cost)
    if trace:
        extras["weights"] = w
    return rev, plen, vis, found + 2, extras


def _mark(vis, cells, ok):
    """``vis`` with the ``cells`` (``int32[N, nd]``) marked where ``ok`` and inside the map."""
    shape = jnp.asarray(vis.shape, jnp.int32)
    inside = ok & jnp.all((cells >= 0) & (cells < shape), axis=-1)
    flat = jnp.ravel_multi_index(tuple(cells[:, k] for k in range(cells.shape[1])), vis.shape, mode="clip")
    flat = jnp.where(inside, flat, vis.size)
    return vis.reshape(-1).at[flat].set(True, mode="drop").reshape(vis.shape)


@functools.partial(jax.jit, static_argnames=("n", "rounds", "r_cap", "cap", "window", "edge_chunk", "search_space", "lanes", "impl",
                                             "threads", "trace"))
def _sprm_kernel(maps, rows, start, goal, extent, keys, radius, *, n, rounds, r_cap, cap, window, edge_chunk, search_space, lanes,
                 impl="jax", threads=1, trace=False):
    b = start.shape[0]
    c = min(lanes, b)
    m = -(-b // c)
    idx = jnp.minimum(jnp.arange(m * c), b - 1)
    group = functools.partial(_sprm_group, n=n, rounds=rounds, r_cap=r_cap, cap=cap, window=window, edge_chunk=edge_chunk,
                              search_space=search_space, impl=impl, threads=threads, **trace_option(trace))

    def chunk(x):
        r, s, g, e, k = x
        return group(maps[r], s, g, e, k, radius)

    xs = tuple(a[idx].reshape((m, c) + a.shape[1:]) for a in (rows, start, goal, extent, keys))
    out = lax.map(chunk, xs)
    rev, plen, vis, nverts, extras = jax.tree.map(lambda a: a.reshape((m * c,) + a.shape[2:])[:b], out)
    path = reverse_paths(rev, plen)
    path = jnp.where((plen > 0)[:, None, None], path, start.astype(jnp.float32)[:, None, :])
    return path, plen, vis, nverts, extras


def _check_int(name: str, value, lo: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"planner 'sprm': {name} must be an int >= {lo}, got {value!r}")
    return int(value)


@dataclasses.dataclass(frozen=True)
class SPRMPlanner:
    """Batched sPRM (module docstring); built by ``pbjax.planners.make("sprm", ...)``.

    Attributes:
      n_samples: valid samples to draw (besides start and goal).
      radius: connection radius in cells; None = the PRM* radius.
      max_draws: uniform draws allowed per problem (rounded up to whole rounds of
        ``n_samples``); None = ``100 * n_samples``.
      lanes: problems planned side by side (memory ~ ``lanes * 3 * V**2 * 4`` bytes).
      edge_chunk: candidate pairs checked per step; None = about the expected number of pairs.
      search_space: compute ``visited`` (about 5x slower); False: ``visited`` is None and the
        search-space metric NaN.
      impl: ``"auto"`` (the compiled roadmap kernel on the CPU, unless ``search_space``; the
        JAX kernel elsewhere), ``"compiled"`` (CPU only, not with ``search_space``) or
        ``"jax"``; both give the same roadmaps and paths.
      threads: CPU threads (None = the number of cores): the compiled kernel splits each group
        of ``lanes`` problems over them; the JAX kernel cuts the batch into this many parts
        planned from as many host threads (at most one part per ``lanes`` problems).
      trace: also return the roadmap in order (module docstring; runs the JAX kernel).
    """

    name: str = "sprm"
    n_samples: int = 500
    radius: Optional[float] = None
    max_draws: Optional[int] = None
    lanes: int = 16
    edge_chunk: Optional[int] = None
    search_space: bool = False
    threads: Optional[int] = None
    impl: str = "auto"
    trace: bool = False

    @property
    def movement(self) -> MovementModel:
        """MovingAI: the paths are continuous and judged by the supercover rule."""
        return MOVINGAI

    def static_options(self, problems: Problems) -> dict:
        """The kernel's static options for ``problems`` (they depend on the shape only)."""
        nd = problems.ndim
        n = self.n_samples
        r_cap = float(prm_star_radius(n, float(np.prod(problems.shape)), nd))
        r_max = float(self.radius) if self.radius is not None else r_cap
        v = n + 2
        extent0 = float(problems.shape[0])
        # partners within r_max along the sorting axis at uniform density, with a margin
        window = int(min(max(v - 1, 1), 32 * math.ceil(1.3 * v * min(1.0, 2 * r_max / extent0) / 2 / 32 + 1e-9)))
        if self.edge_chunk is not None:
            chunk = self.edge_chunk
        else:  # pairs within the radius at the sampling density of free space (PRM*: 2^d (1 + 1/d) log n / 2 per vertex)
            unit_ball = math.pi ** (nd / 2) / math.gamma(nd / 2 + 1)
            per = 2**nd * (1 + 1 / nd) * math.log(max(n, 2)) if self.radius is None else n * unit_ball * r_max**nd / float(np.prod(problems.shape))
            chunk = int(min(v * (v - 1) // 2, 512 * math.ceil(0.9 * v * per / 2 / 512)))
        rounds = math.ceil((self.max_draws if self.max_draws is not None else 100 * n) / n)
        return dict(n=n, rounds=max(1, rounds), r_cap=r_cap, cap=crossing_cap(r_max), window=window, edge_chunk=chunk,
                    search_space=self.search_space, lanes=self.lanes, impl=self.kernel(), **trace_option(self.trace))

    def kernel(self) -> str:
        """The kernel ``plan`` runs: ``"compiled"`` or ``"jax"`` (``impl`` resolved)."""
        if self.impl == "jax" or self.search_space or self.trace:
            return "jax"
        if _ffi.load("pbjax.planners._sprm_ffi", "sprm", "sprm runs its JAX kernel on the CPU (slower)", what="sPRM kernel"):
            return "compiled" if self.impl == "compiled" or _ffi.cpu_only() else "jax"
        if self.impl == "compiled":
            raise RuntimeError("sprm: impl='compiled' but the compiled kernel is not available (see the warning)")
        return "jax"

    def plan(self, key: jax.Array, problems: Problems) -> PlanResult:
        """Plans every problem of the batch; problem ``i`` draws from ``fold_in(key, i)``."""
        if problems.ndim not in (2, 3):
            raise ValueError(f"sprm: only 2D and 3D maps are supported, got a {problems.ndim}D map")
        validate_problems(problems)
        b = problems.batch_size
        rows = jnp.arange(b, dtype=jnp.int32) if problems.map_index is None else problems.map_index
        maps = problems.maps
        radius = jnp.float32(-1.0 if self.radius is None else self.radius)
        opts = self.static_options(problems)
        threads = self.threads if self.threads is not None else (os.cpu_count() or 1)
        args = (rows, problems.start, problems.goal, problems.extent, problem_keys(key, b))
        if opts["impl"] == "compiled":  # the kernel threads each group itself: one traceable call
            path, plen, vis, nverts, extras = _sprm_kernel(maps, *args, radius, threads=max(1, min(threads, self.lanes)), **opts)
        else:
            def run(rows, start, goal, extent, keys):
                return _sprm_kernel(maps, rows, start, goal, extent, keys, radius, **opts)

            path, plen, vis, nverts, extras = run_split(run, b, max(1, min(threads, b // self.lanes)), args)
        if self.trace:
            extras.update(_roadmap_traces(extras.pop("weights"), extras["vertices"], nverts, problems.start))
        return PlanResult(path=path, path_len=plen.astype(jnp.int32), visited=vis if self.search_space else None,
                          expansions=nverts.astype(jnp.int32), extras=extras)


def _roadmap_traces(w, verts, nverts, start) -> dict:
    """The traces of a batch's roadmaps from their weight matrices (module docstring)."""
    w, verts, nverts = np.asarray(w), np.asarray(verts, np.float64), np.asarray(nverts)
    rows = []
    for i in range(len(w)):
        v = int(nverts[i])
        a, c = np.nonzero(np.triu(np.isfinite(w[i, :v, :v]), 1))  # a < c
        o = np.lexsort((a, c))
        rows.append(tree_trace(verts[i, :v], verts[i, a[o]], verts[i, c[o]], verts[i, :v]))
    tl = np.asarray([len(p) for p, _ in rows], np.int32)
    t = max(1, int(tl.max()) if len(rows) else 1)
    pts = np.zeros((len(rows), t, verts.shape[-1]), np.float32)
    par = np.full((len(rows), t), -1, np.int32)
    for i, (p, q) in enumerate(rows):
        pts[i, : tl[i]], par[i, : tl[i]] = p, q
        pts[i, tl[i] :] = p[-1] if tl[i] else np.asarray(start[i], np.float32)
    return {"trace_points": jnp.asarray(pts), "trace_parent": jnp.asarray(par), "trace_len": jnp.asarray(tl)}


@register("sprm", family="sampling", backend="jax", dims=(2, 3))
def make_sprm(n_samples: int = 500, radius: Optional[float] = None, max_draws: Optional[int] = None, lanes: int = 16,
              edge_chunk: Optional[int] = None, search_space: bool = False, threads: Optional[int] = None,
              impl: str = "auto", trace: bool = False) -> SPRMPlanner:
    """simplified PRM: n uniform samples, fixed connection radius, Dijkstra (batched JAX kernel)"""
    n_samples = _check_int("n_samples", n_samples, 1)
    if radius is not None:
        if isinstance(radius, (bool, np.bool_)) or not isinstance(radius, (int, float, np.integer, np.floating)) or not (
            math.isfinite(float(radius)) and radius > 0
        ):
            raise ValueError(f"planner 'sprm': radius must be a finite number of cells > 0 or None (the PRM* radius), got {radius!r}")
        radius = float(radius)
    if max_draws is not None:
        max_draws = _check_int("max_draws", max_draws, 1)
    lanes = _check_int("lanes", lanes, 1)
    if edge_chunk is not None:
        edge_chunk = _check_int("edge_chunk", edge_chunk, 1)
    if not isinstance(search_space, (bool, np.bool_)):
        raise TypeError(f"planner 'sprm': search_space must be a bool, got {search_space!r}")
    if threads is not None:
        threads = _check_int("threads", threads, 1)
    if impl not in ("auto", "compiled", "jax"):
        raise ValueError(f"planner 'sprm': impl must be 'auto', 'compiled' or 'jax', got {impl!r}")
    if impl == "compiled" and search_space:
        raise ValueError("planner 'sprm': impl='compiled' does not compute the search space; use search_space=False or impl='jax'")
    return SPRMPlanner(n_samples=n_samples, radius=radius, max_draws=max_draws, lanes=lanes, edge_chunk=edge_chunk,
                       search_space=bool(search_space), threads=threads, impl=impl, trace=bool(trace_option(trace)))
