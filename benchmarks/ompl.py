"""OMPL side-path benchmark: RRT, RRT*, RRT-Connect and PRM on generated 64x64 maps.

Prints per planner: total wall time, median solve time, success rate, path length, the
adapter's overhead over OMPL's bare solve time (per problem, inside the worker, and end to end
including the process pool), and the speed-up of 2 workers over 1 on a subset.

Success is re-judged here with the independent reference checker
(``pbjax.moves.continuous_path_is_legal``: starts at the start, ends within 0.5 cell of the
goal, every segment's supercover free), never taken from the planner.

Usage (the issue's sizes are the defaults; keep your own runs small on a shared machine)::

    python benchmarks/ompl.py                       # 1000 maps per family, 2 workers
    python benchmarks/ompl.py --n 50 --speedup-n 40 # quick look
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing
import os
import sys
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# This file is named ompl.py: keep its folder off sys.path so `import ompl` finds the library.
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.getcwd()) != _here]

import jax  # noqa: E402
import numpy as np  # noqa: E402

import pbjax  # noqa: E402
from pbjax.moves import continuous_path_is_legal, path_cost  # noqa: E402
from pbjax.planners import make  # noqa: E402
from pbjax.timing import timed  # noqa: E402


def _problems(families, n, shape, key):
    try:
        from pbjax.maps import generate
    except ImportError:
        sys.exit("pbjax.maps.generate is not available yet (the generators work has not landed); nothing to benchmark")
    out = []
    for fam, k in zip(families, jax.random.split(key, len(families))):
        p, seconds = timed(generate, fam, k, n, shape=shape)
        print(f"generated {n} {fam} maps {shape} in {seconds:.1f} s (incl. compile)")
        out.append(p)
    occ = np.concatenate([np.asarray(p.occupancy) for p in out])
    start = np.concatenate([np.asarray(p.start) for p in out])
    goal = np.concatenate([np.asarray(p.goal) for p in out])
    fam_id = np.repeat(np.arange(len(out)), [p.batch_size for p in out]).astype(np.int32)
    return pbjax.make_problems(occ, start, goal, family_id=fam_id, families=tuple(families))


def _judge(problems, result):
    occ = np.asarray(problems.occupancy)
    start = np.asarray(problems.start)
    goal = np.asarray(problems.goal)
    path = np.asarray(result.path)
    plen = np.asarray(result.path_len)
    ok = np.array([plen[i] > 0 and continuous_path_is_legal(occ[i], path[i], plen[i], start=start[i], goal=goal[i]) for i in range(len(plen))])
    length = np.array([path_cost(path[i], plen[i]) for i in range(len(plen))])
    return ok, length


def _import_worker():
    import pbjax.planners.ompl  # noqa: F401  (jax, pbjax and ompl imported once per worker)


def _pool(n):
    """A spawn pool whose n workers are all started and have imported the adapter."""
    pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"), initializer=_import_worker)
    for f in [pool.submit(time.sleep, 1.0) for _ in range(n)]:
        f.result()
    return pool


def _timed_plan(planner, key, problems, executor):
    planner.plan(key, problems[:4], executor=executor)  # warm the workers (imports, first OMPL use)
    return timed(planner.plan, key, problems, executor=executor)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="maps per family (default 1000)")
    ap.add_argument("--families", default="uniform,block,house")
    ap.add_argument("--planners", default="rrt,rrt_star,rrt_connect,prm")
    ap.add_argument("--size", type=int, default=64, help="map side (default 64)")
    ap.add_argument("--time-limit", type=float, default=1.0, help="seconds per problem (default 1.0)")
    ap.add_argument("--mode", default="first", choices=("first", "full"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--speedup-n", type=int, default=300, help="problems for the 1-vs-2-worker comparison (default 300)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    key = jax.random.key(args.seed)
    k_maps, k_plan = jax.random.split(key)
    families = [f for f in args.families.split(",") if f]
    problems = _problems(families, args.n, (args.size, args.size), k_maps)
    b = problems.batch_size
    print(f"\n{b} problems, time limit {args.time_limit} s, mode {args.mode!r}, {args.workers} workers, {os.cpu_count()} cores, "
          f"ompl {__import__('importlib.metadata').metadata.version('ompl')}")
    sub = problems[: min(args.speedup_n, b)]
    rows = []
    with _pool(args.workers) as pool_n, _pool(1) as pool_1:
        for name in args.planners.split(","):
            planner = make(name, time_limit=args.time_limit, mode=args.mode, workers=args.workers)
            res, wall = _timed_plan(planner, k_plan, problems, pool_n)
            ok, length = _judge(problems, res)
            solve = np.asarray(res.extras["solve_time"], np.float64)
            per = np.asarray(res.extras["time"], np.float64)
            # speed-up of N workers over 1 on the same subset, both pools warm
            _, w1 = _timed_plan(planner, k_plan, sub, pool_1)
            _, wn = _timed_plan(planner, k_plan, sub, pool_n)
            rows.append(dict(
                planner=name, wall=wall, med_solve_ms=1e3 * np.median(solve), success=100 * ok.mean(),
                len_mean=length[ok].mean() if ok.any() else np.nan, len_med=np.median(length[ok]) if ok.any() else np.nan,
                ovh_med=np.median(per / np.maximum(solve, 1e-9)), ovh_sum=per.sum() / solve.sum(),
                ovh_e2e=wall * args.workers / solve.sum(), speedup=w1 / wn,
                approx=100 * np.asarray(res.extras["approximate"]).mean(), fam_ok={f: 100 * ok[np.asarray(problems.family_id) == i].mean() for i, f in enumerate(families)},
            ))
            r = rows[-1]
            print(f"{name:12s} wall {wall:7.1f} s | median solve {r['med_solve_ms']:7.2f} ms | success {r['success']:5.1f} % "
                  f"({', '.join(f'{f} {v:.1f}' for f, v in r['fam_ok'].items())}) | length mean {r['len_mean']:6.2f} median {r['len_med']:6.2f} | "
                  f"overhead x{r['ovh_sum']:.3f} (per-problem median x{r['ovh_med']:.3f}, end-to-end x{r['ovh_e2e']:.3f}) | "
                  f"{args.workers} vs 1 worker x{r['speedup']:.2f} ({sub.batch_size} problems: {w1:.1f} s vs {wn:.1f} s)", flush=True)
    print("\noverhead = adapter time per problem in the worker (build space, planner, exact checker; solve; read path and "
          "planner data; visited cells) / OMPL solve time, summed over problems; end-to-end = wall x workers / summed solve time.")
    print(f"{'planner':12s} {'wall s':>8s} {'med solve ms':>12s} {'success %':>9s} {'length':>7s} {'overhead':>8s} {'e2e':>6s} {'speed-up':>8s}")
    for r in rows:
        print(f"{r['planner']:12s} {r['wall']:8.1f} {r['med_solve_ms']:12.2f} {r['success']:9.1f} {r['len_mean']:7.2f} {r['ovh_sum']:8.3f} {r['ovh_e2e']:6.3f} {r['speedup']:8.2f}")


if __name__ == "__main__":
    main()
