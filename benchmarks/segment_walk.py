"""The OMPL adapter's exact segment test: the compiled walk (pbjax.planners._segment) against
the Python reference walk of ExactGrid, in the same process on the same problems.

Prints, per walk, the wall time of RRT-Connect (``workers=1``, the default collision-check
budget) on generated 3D house maps, the median of ``--repeats`` runs, the ratio, and whether
both walks gave the same paths and expansion counts (they must: the same operations).

Usage::

    python benchmarks/segment_walk.py                 # 12 house maps of 28^3, 3 repeats
    python benchmarks/segment_walk.py --n 24 --family block
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# benchmarks/ holds an ompl.py: keep this folder off sys.path so `import ompl` finds the library
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.getcwd()) != _here]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=12, help="maps (default 12)")
    ap.add_argument("--family", default="house")
    ap.add_argument("--size", type=int, default=28, help="cube side (default 28)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=123)
    args = ap.parse_args(argv)

    import jax
    import numpy as np

    from pbjax.maps import generate
    from pbjax.planners import _grid, make

    if _grid._free2_c is None:
        raise SystemExit("pbjax.planners._segment is not built (pip install -e .)")
    p = generate(args.family, jax.random.key(args.seed), args.n, shape=(args.size,) * 3)
    planner = make("rrt_connect", workers=1)
    planner.plan(jax.random.key(0), p[:1])  # warm up: imports, the result's compiles
    compiled = (_grid._free2_c, _grid._free3_c)
    times, outs = {}, {}
    for _ in range(args.repeats):
        for name, fns in (("python", (None, None)), ("compiled", compiled)):
            _grid._free2_c, _grid._free3_c = fns  # ExactGrid picks the walk when it is built
            t = time.perf_counter()
            r = planner.plan(jax.random.key(0), p)
            times.setdefault(name, []).append(time.perf_counter() - t)
            outs[name] = (np.asarray(r.path).tobytes(), np.asarray(r.expansions).tolist())
    _grid._free2_c, _grid._free3_c = compiled
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"rrt_connect on {args.n} {args.family} maps of {args.size}^3, median of {args.repeats}:")
    for k, v in med.items():
        print(f"  {k:<8} {v:7.2f} s")
    print(f"  ratio    {med['python'] / med['compiled']:7.2f}x; same paths and expansions: {outs['python'] == outs['compiled']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
