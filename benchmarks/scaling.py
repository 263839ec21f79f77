"""How the planners scale: ms per map against map size and against batch size, with a compiled
sequential A* (numba) and scipy's Dijkstra measured in the same run.

Two sweeps, every planner on the same generated block maps (fixed seed):

1. map size: 2D squares ``--sizes`` (default 32 to 1024) and 3D cubes ``--sizes3d`` (16 to
   64), ``--batch`` maps each (fewer for the largest: at most ``--cells`` cells in a batch);
2. batch size: ``--batches`` maps of 64x64 (1 to 1024).

Planners: ``--planners`` (default astar, dijkstra, wavefront, sprm, vin), plus the baselines
``numba`` (``benchmarks/numba_astar.py``: one thread, the same movement model and outputs; the
``bench`` extra) and ``scipy`` (``scipy.sparse.csgraph.dijkstra`` from the start on the map's
8- or 26-neighbour graph without corner cutting, one map after another; the graph is built
outside the timing). Each figure is the median over ``--repeats`` calls after a first call that
compiles. A planner that takes longer than ``--max-seconds`` for one call is not run at larger
sizes of that sweep.

Writes ``benchmarks/results/scaling.md`` (the tables with the ratios to numba) and
``benchmarks/results/scaling.png`` (log-log plots), and prints the tables.

Example::

    python benchmarks/scaling.py                                  # the full sweep (about 30 min)
    python benchmarks/scaling.py --sizes 32,64,128 --sizes3d 16 --batches 1,16,256 --repeats 2
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np

import pbjax.maps as maps
import pbjax.planners as planners
from pbjax.grid.field import default_max_len
from pbjax.moves import move_costs, moves, sweep_offsets
from pbjax.timing import time_calls

HERE = Path(__file__).resolve().parent
BASELINES = ("numba", "scipy")


def block_maps(key, n, shape):
    return maps.generate("block", key, n, shape=shape)


def _scipy_graph(occ):
    """The map's move graph (no corner cutting, Euclidean costs) as a CSR matrix."""
    from scipy.sparse import csr_matrix

    nd = occ.ndim
    shape = occ.shape
    conn = 8 if nd == 2 else 26
    free = np.pad(~occ, 1, constant_values=False)
    idx = np.arange(occ.size).reshape(shape)
    inner = tuple(slice(1, 1 + s) for s in shape)
    rows, cols, wts = [], [], []
    for m, c in zip(moves(nd, conn), move_costs(nd, conn)):
        ok = free[inner].copy()
        for s in [tuple(m)] + [tuple(x) for x in sweep_offsets(m)]:
            ok &= free[tuple(slice(1 + o, 1 + o + n) for o, n in zip(s, shape))]
        src = np.nonzero(ok)
        dst = tuple(a + o for a, o in zip(src, m))
        rows.append(idx[src])
        cols.append(idx[dst])
        wts.append(np.full(len(src[0]), c))
    return csr_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(occ.size, occ.size))


def runner(name, problems):
    """``fn()`` that plans every problem of ``problems`` with ``name`` (blocking)."""
    if name == "numba":
        sys.path.insert(0, str(HERE))
        from numba_astar import NumbaAStar  # beside this script; needs the bench extra

        occ, start, goal = (np.asarray(a) for a in (problems.occupancy, problems.start, problems.goal))
        nb, L = NumbaAStar(), default_max_len(problems.shape)
        return lambda: nb.plan(occ, start, goal, L)
    if name == "scipy":
        from scipy.sparse.csgraph import dijkstra

        occ = np.asarray(problems.occupancy)
        starts = np.asarray(problems.start)
        graphs = [_scipy_graph(o) for o in occ]
        flat = [int(np.ravel_multi_index(tuple(s), o.shape)) for s, o in zip(starts, occ)]
        return lambda: [dijkstra(g, indices=i) for g, i in zip(graphs, flat)]
    p = planners.make(name)
    key = jax.random.key(0)
    return lambda: jax.block_until_ready(p.plan(key, problems))


def measure(name, problems, repeats):
    """Median seconds per map, or None when the planner does not take these maps."""
    if name not in BASELINES and problems.ndim not in planners.info(name).dims:
        return None
    t = time_calls(runner(name, problems), repeats)
    return t.median / problems.batch_size, t.first


def sweep(label, cases, names, repeats, max_seconds):
    """``{name: {x: s_per_map}}`` over ``cases = [(x, problems)]``."""
    out = {n: {} for n in names}
    stopped = set()
    for x, make in cases:
        problems = make()
        print(f"{label} {x}: {problems.batch_size} maps of {'x'.join(map(str, problems.shape))}", flush=True)
        for name in names:
            if name in stopped:
                continue
            try:
                got = measure(name, problems, repeats)
            except Exception as e:  # noqa: BLE001 - a planner that fails here is reported, not fatal
                print(f"  {name:10s} failed: {type(e).__name__}: {str(e)[:200]}", flush=True)
                stopped.add(name)
                continue
            if got is None:
                continue
            per, first = got
            out[name][x] = per
            print(f"  {name:10s} {per * 1e3:10.4f} ms/map   (first call {first:6.1f} s)", flush=True)
            if per * problems.batch_size > max_seconds:
                stopped.add(name)
    return out


def table(title, xlabel, res, ref="numba"):
    xs = sorted({x for r in res.values() for x in r}, key=lambda v: (len(str(v)), str(v)))
    names = [n for n in res if res[n]]
    lines = [f"### {title}", "", f"ms per map (ratio to {ref} in brackets)", "",
             "| " + xlabel + " | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 1)]
    for x in xs:
        cells = []
        for n in names:
            v = res[n].get(x)
            if v is None:
                cells.append("")
                continue
            r = res.get(ref, {}).get(x)
            cells.append(f"{v * 1e3:.4g}" + (f" ({v / r:.2g}x)" if r and n != ref else ""))
        lines.append(f"| {x} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(panels, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4))
    names = list(dict.fromkeys(n for _, _, res, _ in panels for n in res))
    colour = {n: f"C{i % 10}" for i, n in enumerate(names)}  # one colour per planner in every panel
    for ax, (title, xlabel, res, xval) in zip(np.atleast_1d(axes), panels):
        for name, r in res.items():
            if not r:
                continue
            xs = sorted(r, key=xval)
            ax.loglog([xval(x) for x in xs], [r[x] * 1e3 for x in xs], marker="o", label=name, color=colour[name],
                      linestyle="--" if name in BASELINES else "-")
        ax.set_title(title)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("ms per map")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _ints(s):
    return [int(v) for v in s.split(",") if v]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--planners", default="astar,dijkstra,wavefront,sprm,vin")
    ap.add_argument("--sizes", default="32,64,128,256,512,1024", help="2D square sides")
    ap.add_argument("--sizes3d", default="16,32,64", help="3D cube sides")
    ap.add_argument("--batch", type=int, default=64, help="maps per size (fewer where --cells caps it)")
    ap.add_argument("--cells", type=int, default=1 << 23, help="most cells of one size's batch")
    ap.add_argument("--batches", default="1,4,16,64,256,1024", help="batch sizes of the 64x64 sweep")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-seconds", type=float, default=60.0, help="stop a planner's sweep after a call this long")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(HERE / "results"), help="folder for scaling.md and scaling.png")
    args = ap.parse_args(argv)
    names = [s for s in args.planners.split(",") if s]
    for n in names:
        if n not in planners.names():
            ap.error(f"--planners: unknown planner {n!r}")
    names += list(BASELINES)
    key = jax.random.key(args.seed)
    k2, k3, kb = jax.random.split(key, 3)

    def sized(k, side, nd):
        n = max(1, min(args.batch, args.cells // side**nd))
        return lambda: block_maps(jax.random.fold_in(k, side), n, (side,) * nd)

    t0 = time.time()
    by_size = sweep("2D", [(s, sized(k2, s, 2)) for s in _ints(args.sizes)], names, args.repeats, args.max_seconds)
    by_size3 = sweep("3D", [(s, sized(k3, s, 3)) for s in _ints(args.sizes3d)], names, args.repeats, args.max_seconds)
    big = max(_ints(args.batches))
    pool = block_maps(kb, big, (64, 64))
    by_batch = sweep("batch", [(b, (lambda b=b: pool[:b])) for b in _ints(args.batches)], names, args.repeats, args.max_seconds)

    head = (f"jax {jax.__version__} on {jax.devices()[0].device_kind} ({os.cpu_count()} CPUs, {platform.processor() or platform.machine()}); "
            f"block maps, seed {args.seed}, median of {args.repeats} calls; {time.time() - t0:.0f} s in all\n\n"
            f"Command: `python benchmarks/scaling.py {' '.join(argv if argv is not None else sys.argv[1:])}`\n\n")
    text = (head + table("2D map size", "side", by_size) + "\n" + table("3D map size", "side", by_size3) + "\n"
            + table("batch size (64x64)", "maps", by_batch))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "scaling.md").write_text("# Scaling\n\n" + text)
    plot([("2D maps", "cells", by_size, lambda s: s * s), ("3D maps", "cells", by_size3, lambda s: s**3),
          ("64x64, batch size", "maps per call", by_batch, lambda b: b)], out / "scaling.png")
    print("\n" + text)
    print(f"wrote {out / 'scaling.md'} and {out / 'scaling.png'}")


if __name__ == "__main__":
    main()
