"""Speed of the classical JAX planners and of the distance-field kernel.

Prints, for each section, the compile time (first call) separately from the median over
``--repeats`` timed calls (after ``block_until_ready``), in ms per map, with the same run's
baseline:

1. distance field on ``3 x --n`` 64x64 maps (uniform / block / house, fixed seed) against a
   straightforward ``vmap`` of an 8-neighbour min-plus relaxation run until convergence;
2. every registered JAX classical planner (``--planners`` selects) on the same maps, with mean
   expansions and the fraction of problems with a path;
3. 512x512 MovingAI street maps: distance field and ``dijkstra`` per map, against scipy's
   Dijkstra (``scipy.sparse.csgraph``) on the same problems when scipy is installed;
4. 3D 28x28x28 maps: ms per map for every planner that handles 3D.

Example::

    python benchmarks/classical.py                       # the issue's sizes
    python benchmarks/classical.py --n 200 --repeats 3 --street-maps 2 --planners dijkstra,wavefront
"""

from __future__ import annotations

import argparse
import statistics

import jax
import jax.numpy as jnp
import numpy as np

import pbjax
import pbjax.maps as maps
import pbjax.planners as planners
from pbjax.data import data_dir
from pbjax.grid import distance_field
from pbjax.moves import move_costs, moves, sweep_offsets
from pbjax.timing import time_calls

FAMILIES = ("uniform", "block", "house")
CLASSICAL = ("graph", "sensor", "potential")


def timed(fn, repeats):
    """(compile+first-call seconds, median seconds over ``repeats`` further calls)."""
    t = time_calls(fn, repeats)
    return t.first, t.median


# ------------------------------------------------------------------------------ the baseline


def _baseline_one(occ, src):
    """Plain min-plus relaxation of one map (8-connected, no corner cutting) until no change."""
    mv = moves(2, 8)
    cost = move_costs(2, 8).astype(np.float32)
    h, w = occ.shape
    free = jnp.pad(~occ, 1, constant_values=False)

    def at(f, off):
        return f[1 + off[0] : 1 + off[0] + h, 1 + off[1] : 1 + off[1] + w]

    legal = []
    for m in mv:  # move from c - m into c
        ok = at(free, (0, 0)) & at(free, -m)
        for s in sweep_offsets(m):
            ok = ok & at(free, -m + s)
        legal.append(ok)
    d0 = jnp.full((h, w), jnp.inf, jnp.float32).at[src[0], src[1]].set(0.0)
    d0 = jnp.where(occ, jnp.inf, d0)

    def body(state):
        d, _ = state
        dp = jnp.pad(d, 1, constant_values=jnp.inf)
        new = d
        for m, c, ok in zip(mv, cost, legal):
            new = jnp.minimum(new, jnp.where(ok, at(dp, -m) + c, jnp.inf))
        return new, jnp.any(new < d)

    d, _ = jax.lax.while_loop(lambda s: s[1], body, (d0, jnp.array(True)))
    return d


baseline_field = jax.jit(jax.vmap(_baseline_one))


# ------------------------------------------------------------------------------ sections


def make_maps(n, shape, seed):
    key = jax.random.key(seed)
    keys = jax.random.split(key, len(FAMILIES))
    parts = [maps.generate(f, k, n, shape=shape) for f, k in zip(FAMILIES, keys)]
    occ = jnp.concatenate([p.occupancy for p in parts])
    st = jnp.concatenate([p.start for p in parts])
    gl = jnp.concatenate([p.goal for p in parts])
    fam = jnp.repeat(jnp.arange(len(FAMILIES), dtype=jnp.int32), n)
    return pbjax.make_problems(occ, st, gl, family_id=fam, families=FAMILIES, check_free=False)


def planner_list(arg, dims):
    names = [n for n in planners.names(backend="jax") if planners.info(n).family in CLASSICAL]
    if arg:
        want = [s.strip() for s in arg.split(",") if s.strip()]
        unknown = [w for w in want if w not in planners.names()]
        if unknown:
            raise SystemExit(f"--planners: unknown {unknown}; registered: {planners.names()}")
        names = want
    return [n for n in names if dims in planners.info(n).dims]


def bench_planners(p, names, repeats, label):
    b = p.batch_size
    key = jax.random.key(0)
    for name in names:
        pl = planners.make(name)
        try:
            first, med = timed(lambda: pl.plan(key, p), repeats)
        except Exception as e:  # a planner that rejects these maps is reported, not fatal
            print(f"  {label:>10} {name:<16} failed: {type(e).__name__}: {e}")
            continue
        r = pl.plan(key, p)
        exp = float(np.asarray(r.expansions, np.float64).mean())
        found = float((np.asarray(r.path_len) > 0).mean())
        print(
            f"  {label:>10} {name:<16} {med / b * 1e3:9.4f} ms/map  (batch {med:7.3f} s, compile+first {first:6.2f} s)"
            f"  mean expansions {exp:9.1f}  with path {found:.3f}"
        )


def section_64(args):
    print(f"== 1. distance field, {len(FAMILIES)} x {args.n} maps 64x64 (seed {args.seed}) ==")
    p = make_maps(args.n, (64, 64), args.seed)
    b = p.batch_size
    occ, src = p.occupancy, p.start
    first, med = timed(lambda: distance_field(occ, src), args.repeats)
    print(f"  distance_field     {med / b * 1e3:9.4f} ms/map  (batch {med:7.3f} s, compile+first {first:6.2f} s)")
    for i, fam in enumerate(FAMILIES):
        sl = slice(i * args.n, (i + 1) * args.n)
        o, s = occ[sl], src[sl]
        _, m = timed(lambda: distance_field(o, s), args.repeats)
        print(f"    {fam:<16} {m / args.n * 1e3:9.4f} ms/map")
    bfirst, bmed = timed(lambda: baseline_field(occ, src), max(1, args.repeats // 2))
    print(f"  baseline (vmap min-plus) {bmed / b * 1e3:9.4f} ms/map  (compile+first {bfirst:6.2f} s)  -> speed-up x{bmed / med:.1f}")
    d, ref = np.asarray(distance_field(occ, src)), np.asarray(baseline_field(occ, src))
    fin = np.isfinite(ref)
    assert np.array_equal(fin, np.isfinite(d)) and np.allclose(d[fin], ref[fin], rtol=1e-5), "field != baseline"
    print(f"== 2. planners on the same {b} maps ==")
    bench_planners(p, planner_list(args.planners, 2), args.repeats, "64x64")


def _scipy_times(occ, st, gl, repeats):
    try:
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra
    except ImportError:
        return None
    h, w = occ.shape
    free = np.pad(~occ, 1, constant_values=False)
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, wts = [], [], []
    for m, c in zip(moves(2, 8), move_costs(2, 8)):
        ok = free[1 : 1 + h, 1 : 1 + w].copy()
        for s in [tuple(m)] + [tuple(x) for x in sweep_offsets(m)]:
            ok &= free[1 + s[0] : 1 + s[0] + h, 1 + s[1] : 1 + s[1] + w]
        r, cc = np.nonzero(ok)
        rows.append(idx[r, cc])
        cols.append(idx[r + m[0], cc + m[1]])
        wts.append(np.full(len(r), c))
    g = csr_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w))
    return time_calls(lambda i: dijkstra(g, indices=int(idx[tuple(st[i])])), len(st), warmup=False, index=True).median


def section_street(args):
    from pbjax.maps import read_movingai_map, read_movingai_scen

    root = data_dir(required=True) / "movingai" / "street"
    files = sorted(root.glob("*_512.map"))[: args.street_maps]
    print(f"== 3. 512x512 street maps: {len(files)} maps x {args.street_problems} problems (longest of each file) ==")
    field_ms, plan_ms, scipy_ms = [], [], []
    pl = planners.make("dijkstra")
    for f in files:
        occ = np.asarray(read_movingai_map(f))
        sc = read_movingai_scen(str(f) + ".scen")
        k = args.street_problems
        st, gl = np.asarray(sc.start)[-k:], np.asarray(sc.goal)[-k:]
        o = jnp.broadcast_to(jnp.asarray(occ), (k,) + occ.shape)
        p = pbjax.make_problems(o, st, gl, check_free=False)
        f1, m1 = timed(lambda: distance_field(o, p.start), args.repeats)
        f2, m2 = timed(lambda: pl.plan(None, p), args.repeats)
        s = _scipy_times(occ, st, gl, 1)
        field_ms.append(m1 / k * 1e3)
        plan_ms.append(m2 / k * 1e3)
        line = f"  {f.stem:<16} field {m1 / k * 1e3:8.2f} ms/map  dijkstra {m2 / k * 1e3:8.2f} ms/map  (compile+first {f1:5.2f} / {f2:5.2f} s)"
        if s is not None:
            scipy_ms.append(s * 1e3)
            line += f"  scipy {s * 1e3:8.2f} ms/map"
        print(line)
    msg = f"  median over maps: field {statistics.median(field_ms):.2f} ms/map, dijkstra {statistics.median(plan_ms):.2f} ms/map"
    if scipy_ms:
        msg += f", scipy Dijkstra {statistics.median(scipy_ms):.2f} ms/map"
    print(msg)


def section_3d(args):
    n = args.n3d
    print(f"== 4. 3D 28x28x28: {len(FAMILIES)} x {n} maps ==")
    p = make_maps(n, (28, 28, 28), args.seed + 1)
    first, med = timed(lambda: distance_field(p.occupancy, p.start), args.repeats)
    print(f"  distance_field     {med / p.batch_size * 1e3:9.4f} ms/map  (compile+first {first:6.2f} s)")
    bench_planners(p, planner_list(args.planners, 3), args.repeats, "28^3")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000, help="64x64 maps per family (default 1000)")
    ap.add_argument("--n3d", type=int, default=100, help="28^3 maps per family (default 100)")
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats after the first call")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--street-maps", type=int, default=3, help="number of 512x512 street maps (0 = skip)")
    ap.add_argument("--street-problems", type=int, default=8, help="problems per street map")
    ap.add_argument("--planners", default="", help="comma-separated planner names (default: every JAX classical planner)")
    ap.add_argument("--skip", default="", help="comma-separated sections to skip: 64, street, 3d")
    args = ap.parse_args(argv)
    skip = set(args.skip.split(","))
    print(f"pbjax {pbjax.__version__}, jax {jax.__version__}, device {jax.devices()[0].device_kind}, {jax.device_count()} device(s)")
    if "64" not in skip:
        section_64(args)
    if "street" not in skip and args.street_maps > 0:
        section_street(args)
    if "3d" not in skip:
        section_3d(args)


if __name__ == "__main__":
    main()
