"""Speed of A* (and Bug1/Bug2, the potential field) in ms per map on generated maps, against a
compiled sequential A* (numba) and ``dijkstra`` measured in the same run.

For every planner and map set it prints the compile time (first call) separately from the
median over ``--repeats`` timed calls (after ``block_until_ready``), the median process CPU
time, the mean expansions and the fraction of problems with a path, then the ratio of every
planner's median wall time to the numba A*'s (``benchmarks/numba_astar.py``: one thread, octile
heuristic, the same movement model, and the same output: paths, closed sets, expansions) and to
``dijkstra``'s. Ratios survive a noisy, shared CPU better than the times.

Planner names: any registered planner, plus ``astar_jax`` and ``dijkstra_jax`` (``astar`` /
``dijkstra`` forced onto their JAX kernels, ``impl="jax"``; ``astar`` and ``dijkstra`` run the
compiled search kernel on the CPU) and ``numba``
(the baseline; needs the ``bench`` extra: ``pip install -e '.[bench]'``).

Map sets (fixed seed): ``--n`` maps per family (uniform / block / house) at ``--shape``
(default 1000 each at 64x64, i.e. 3000 maps), ``--n-big`` block maps at ``--shape-big``
(default 30 at 512x512), and ``--n3d`` maps per family at ``--shape3d`` (default 0; e.g. 100
at 28x28x28; Bug1/Bug2 are 2D only).

Example::

    python benchmarks/astar.py                      # the issue's sizes
    python benchmarks/astar.py --n 100 --n-big 4 --repeats 1 --planners astar,numba
    python benchmarks/astar.py --planners astar,bug1,bug2,potential_field --n3d 100
"""

from __future__ import annotations

import argparse
import os
import sys

import jax
import numpy as np

import pbjax.maps as maps
import pbjax.planners as planners
from pbjax.grid.field import default_max_len
from pbjax.maps.io.common import stack_problems
from pbjax.timing import time_calls

FAMILIES = ("uniform", "block", "house")
EXTRA = ("astar_jax", "dijkstra_jax", "numba")


def problems_for(key, n, shape, families=FAMILIES):
    keys = jax.random.split(key, len(families))
    return stack_problems([maps.generate(f, k, n, shape=shape) for f, k in zip(families, keys)])


def planner_fn(name, problems):
    """``fn() -> (expansions, path_len)`` running planner ``name`` on ``problems``."""
    if name == "numba":
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        from numba_astar import NumbaAStar  # beside this script; needs the bench extra

        occ, start, goal = (np.asarray(a) for a in (problems.occupancy, problems.start, problems.goal))
        nb = NumbaAStar()
        L = default_max_len(problems.shape)

        def run():
            out = nb.plan(occ, start, goal, L)
            return out["expansions"], out["path_len"]

        return run
    p = planners.make(name[: -len("_jax")], impl="jax") if name.endswith("_jax") else planners.make(name)

    def run():
        r = p.plan(jax.random.key(0), problems)
        jax.block_until_ready(r)
        return r.expansions, r.path_len

    return run


def run(name, problems, repeats):
    """Times one planner; prints a line and returns its median (wall, CPU) seconds per map."""
    t = time_calls(planner_fn(name, problems), repeats)
    b = problems.batch_size
    exp, n = (np.asarray(a) for a in t.out)
    print(
        f"  {name:16s} {t.median / b * 1e3:9.4f} ms/map wall, {t.cpu_median / b * 1e3:9.4f} ms/map CPU  "
        f"(batch {t.median:8.3f} s, compile+first {t.first:6.1f} s)  mean expansions {float(np.mean(exp)):9.1f}"
        f"  with path {float(np.mean(n > 0)):.3f}",
        flush=True,
    )
    return t.median / b, t.cpu_median / b


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1000, help="2D maps per family")
    ap.add_argument("--shape", type=str, default="64x64")
    ap.add_argument("--n-big", type=int, default=30, help="large block maps")
    ap.add_argument("--shape-big", type=str, default="512x512")
    ap.add_argument("--n3d", type=int, default=0, help="3D maps per family")
    ap.add_argument("--shape3d", type=str, default="28x28x28")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--planners", type=str, default="astar,astar_jax,dijkstra,dijkstra_jax,numba")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    names = [s for s in args.planners.split(",") if s]
    for name in names:
        if name not in EXTRA and name not in planners.names():
            ap.error(f"--planners: unknown planner {name!r}; choose from {sorted(planners.names()) + list(EXTRA)}")
    k2, kb, k3 = jax.random.split(jax.random.key(args.seed), 3)
    print(f"jax {jax.__version__} on {jax.devices()[0].device_kind}; median of {args.repeats} calls")
    sets = [
        (k2, args.n, args.shape, FAMILIES),
        (kb, args.n_big, args.shape_big, ("block",)),
        (k3, args.n3d, args.shape3d, FAMILIES),
    ]
    table = []
    for key, n, shape, families in sets:
        if n <= 0:
            continue
        shape = tuple(int(s) for s in shape.split("x"))
        problems = problems_for(key, n, shape, families)
        label = f"{problems.batch_size} maps of {'x'.join(map(str, shape))} ({', '.join(families)})"
        print(f"{label}, seed {args.seed}", flush=True)
        times = {}
        for name in names:
            base = "astar" if name in EXTRA else name
            if len(shape) not in planners.info(base).dims:
                print(f"  {name:16s} ({len(shape)}D not supported)")
                continue
            times[name] = run(name, problems, args.repeats)
        table.append((label, times))
    print("\nms per map (median wall, median process CPU) and their ratios to the numba A* and to dijkstra, same run:")
    for label, times in table:
        print(label)
        for name, (wall, cpu) in times.items():
            cols = [f"{wall * 1e3:10.4f} wall {cpu * 1e3:10.4f} CPU"]
            for ref in ("numba", "dijkstra"):
                if ref in times:
                    cols.append(f"{wall / times[ref][0]:6.2f} / {cpu / times[ref][1]:6.2f} x {ref}")
            print(f"  {name:16s} " + "   ".join(cols))

if __name__ == "__main__":
    main()
