"""Speed of A*, Bug1/Bug2 and the potential field, in ms per map, on generated maps.

For every planner and map set it prints the compile time (first call) separately from the
median over ``--repeats`` timed calls (after ``block_until_ready``), the mean expansions and
the fraction of problems with a path. The same run's baseline is ``dijkstra`` (the exact
distance-field planner) on the same maps, so ratios survive a noisy, shared CPU.

Map sets: ``--n`` maps per family (uniform / block / house, fixed seed) at ``--shape``
(default 1000 each at 64x64, i.e. 3000 maps), and ``--n3d`` maps per family at ``--shape3d``
(default 100 each at 28x28x28; Bug1/Bug2 are 2D only).

Example::

    python benchmarks/astar.py                      # the issue's sizes
    python benchmarks/astar.py --n 100 --n3d 10 --repeats 1 --planners astar
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

import pbjax.maps as maps
import pbjax.planners as planners
from pbjax.maps.io.common import stack_problems
from pbjax.timing import time_calls

FAMILIES = ("uniform", "block", "house")


def timed(fn, repeats):
    """(compile+first-call s, median wall s and median process CPU s over ``repeats`` calls, result).

    The CPU time (all threads of this process) is less disturbed than the wall time when other
    jobs share the machine.
    """
    t = time_calls(fn, repeats)
    return t.first, t.median, t.cpu_median, t.out


def problems_for(key, n, shape):
    keys = jax.random.split(key, len(FAMILIES))
    return stack_problems([maps.generate(f, k, n, shape=shape) for f, k in zip(FAMILIES, keys)])


def run(name, problems, repeats, **options):
    p = planners.make(name, **options)
    first, med, cpu, r = timed(lambda: p.plan(jax.random.key(0), problems), repeats)
    b = problems.batch_size
    exp = float(np.mean(np.asarray(r.expansions)))
    found = float(np.mean(np.asarray(r.path_len) > 0))
    print(
        f"  {name:16s} {med / b * 1e3:8.3f} ms/map wall, {cpu / b * 1e3:8.3f} ms/map CPU  (batch {med:7.3f} s, "
        f"compile+first {first:6.1f} s)  mean expansions {exp:8.1f}  with path {found:.3f}"
    )
    return med / b


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1000, help="2D maps per family")
    ap.add_argument("--shape", type=str, default="64x64")
    ap.add_argument("--n3d", type=int, default=100, help="3D maps per family")
    ap.add_argument("--shape3d", type=str, default="28x28x28")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--planners", type=str, default="astar,bug1,bug2,potential_field")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    names = [s for s in args.planners.split(",") if s]
    k2, k3 = jax.random.split(jax.random.key(args.seed))
    print(f"jax {jax.__version__} on {jax.devices()[0].device_kind}")
    for key, n, shape in ((k2, args.n, args.shape), (k3, args.n3d, args.shape3d)):
        if n <= 0:
            continue
        shape = tuple(int(s) for s in shape.split("x"))
        problems = problems_for(key, n, shape)
        print(f"{problems.batch_size} maps of {'x'.join(map(str, shape))} ({', '.join(FAMILIES)}, seed {args.seed})")
        base = run("dijkstra", problems, args.repeats) if "dijkstra" in planners.names() else None
        for name in names:
            if len(shape) not in planners.info(name).dims:
                print(f"  {name:16s} (2D only)")
                continue
            t = run(name, problems, args.repeats)
            if base:
                print(f"  {'':16s} {t / base:8.2f} x the dijkstra baseline")


if __name__ == "__main__":
    main()
