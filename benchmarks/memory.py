"""Memory of the problems of one MovingAI street map: loading them, and benchmarking on them.

Loads every problem of one street map's scenario file (``--map``, about 1,900 problems on one
512x512 map) and prints, for two stages each run in a fresh process (peak RSS only grows):

- ``load``: ``pbjax.maps.load_movingai`` on the map: the bytes of the ``Problems`` arrays
  (every leaf of the pytree) and the process's peak resident set size;
- ``run``: the same, then ``pbjax.eval.benchmark`` with ``dijkstra`` on the first ``--n`` of
  them (all with ``--n 0``) in chunks of ``--chunk-size``: peak RSS, the executable's memory per
  chunk (``memory_batch_mb``) and the wall time.

On a CPU backend device arrays live in host memory, so the peak RSS counts them. The script
uses only names that exist before and after the map table of issue #26, so it runs on an older
tree too (``PYTHONPATH=/path/to/old/tree python benchmarks/memory.py``) for a before/after pair.

Example::

    python benchmarks/memory.py                                   # Boston_0_512, 300 problems
    python benchmarks/memory.py --map Berlin_1_512.map --n 0 --chunk-size 128
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

_MB = 1024.0 * 1024.0


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _stage(args) -> dict:
    import jax
    import numpy as np

    import pbjax
    from pbjax import maps
    from pbjax.data import data_dir

    path = data_dir() / "movingai" / "street" / args.map
    t0 = time.perf_counter()
    problems = maps.load_movingai(path)
    jax.block_until_ready(jax.tree_util.tree_leaves(problems))
    out = {
        "stage": args.stage,
        "tree": os.path.dirname(os.path.dirname(os.path.abspath(pbjax.__file__))),
        "problems": problems.batch_size,
        "shape": list(problems.shape),
        "problems_mb": sum(int(np.asarray(a).nbytes) for a in jax.tree_util.tree_leaves(problems)) / _MB,
        "load_s": time.perf_counter() - t0,
    }
    if args.stage == "run":
        from pbjax.eval import benchmark

        n = problems.batch_size if args.n <= 0 else min(args.n, problems.batch_size)
        sub = problems[:n]
        del problems
        t0 = time.perf_counter()
        df = benchmark(["dijkstra"], sub, key=0, chunk_size=args.chunk_size, progress=False)
        out.update(
            run_problems=n,
            chunk_size=args.chunk_size,
            run_s=time.perf_counter() - t0,
            success=float(df["success"].mean()),
            mean_path_length=float(df["path_length"].mean()),
            memory_batch_mb=float(df["memory_batch_mb"].max()),
        )
    out["peak_rss_mb"] = _peak_rss_mb()
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", default="Boston_0_512.map", help="street map file name (default %(default)s)")
    ap.add_argument("--n", type=int, default=300, help="problems to benchmark (0 = all; default %(default)s)")
    ap.add_argument("--chunk-size", type=int, default=100, help="problems per planner call (default %(default)s)")
    ap.add_argument("--stage", choices=("load", "run"), help=argparse.SUPPRESS)  # one stage, in this process
    args = ap.parse_args(argv)
    if args.stage:
        print(json.dumps(_stage(args)))
        return
    rows = []
    for stage in ("load", "run"):
        cmd = [sys.executable, os.path.abspath(__file__), "--stage", stage, "--map", args.map,
               "--n", str(args.n), "--chunk-size", str(args.chunk_size)]
        done = subprocess.run(cmd, check=True, capture_output=True, text=True)
        rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
    load, run = rows
    print(f"pbjax from {load['tree']}")
    print(f"{args.map}: {load['problems']} problems, shape {tuple(load['shape'])}")
    print(f"(a) load:      Problems arrays {load['problems_mb']:9.1f} MB   peak RSS {load['peak_rss_mb']:8.1f} MB"
          f"   ({load['load_s']:.1f} s)")
    print(f"(b) benchmark: dijkstra on {run['run_problems']} problems in chunks of {run['chunk_size']}: "
          f"peak RSS {run['peak_rss_mb']:.1f} MB, executable {run['memory_batch_mb']:.1f} MB per chunk, "
          f"{run['run_s']:.1f} s; success {run['success']:.3f}, mean length {run['mean_path_length']:.4f}")


if __name__ == "__main__":
    main()
