"""Speed of the batched sPRM and RT kernels (``sprm``, ``rt``) against their OMPL-RNG versions
(``sprm_ompl``, ``rt_ompl``) on generated maps, with success rates.

Maps (fixed seed): ``--n`` per family (uniform / block / house) at ``--shape`` (default 1000
each at 64x64, the 64x64 block of the paper's Table II), planned by the JAX kernels in one
call each (compile time printed apart, then the median of ``--repeats`` timed calls, wall and
process CPU seconds), and the first ``--n-ompl`` maps of every family by the OMPL-RNG versions
(2 workers). Success is judged by the reference checker
(``pbjax.moves.continuous_path_is_legal``), never taken from the planner.

``--planners`` takes ``sprm_jax`` too: ``sprm`` forced onto its JAX kernel (``impl="jax"``;
``sprm`` itself runs the compiled roadmap kernel on the CPU), the same-run baseline.

Usage::

    python benchmarks/sampling.py                         # the issue's sizes
    python benchmarks/sampling.py --planners sprm,sprm_jax --n-ompl 0
    python benchmarks/sampling.py --n 100 --n-ompl 10     # quick look
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

import pbjax  # noqa: E402
from pbjax.maps import generate  # noqa: E402
from pbjax.moves import continuous_path_is_legal  # noqa: E402
from pbjax.planners import make  # noqa: E402


def _problems(n, shape, key):
    fams = ("uniform", "block", "house")
    ps = [generate(f, k, n, shape=shape) for f, k in zip(fams, jax.random.split(key, 3))]
    cat = lambda field: np.concatenate([np.asarray(getattr(p, field)) for p in ps])  # noqa: E731
    fam_id = np.repeat(np.arange(3), n).astype(np.int32)
    return pbjax.make_problems(cat("occupancy"), cat("start"), cat("goal"), family_id=fam_id, families=fams)


def _success(p, res):
    occ, st, go = (np.asarray(a) for a in (p.occupancy, p.start, p.goal))
    path, plen = np.asarray(res.path), np.asarray(res.path_len)
    return np.array([plen[i] > 0 and continuous_path_is_legal(occ[i], path[i], plen[i], start=st[i], goal=go[i]) for i in range(len(plen))])


def _timed(fn, repeats):
    t, c = time.perf_counter(), time.process_time()
    out = jax.block_until_ready(fn(0))
    first = time.perf_counter() - t
    walls, cpus = [], []
    for i in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = jax.block_until_ready(fn(i + 1))
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return out, first, float(np.median(walls)), float(np.median(cpus))


def _report(name, p, res, seconds, cpu=None, first=None):
    ok = _success(p, res)
    fam = np.asarray(p.family_id)
    per = "  ".join(f"{f} {ok[fam == k].mean():.3f}" for k, f in enumerate(p.families))
    extra = "" if first is None else f"  (first call {first:.1f} s incl. compile; cpu {cpu:.1f} s)"
    print(f"{name:10s} {p.batch_size:5d} maps  {seconds:7.2f} s  {seconds / p.batch_size * 1e3:8.2f} ms/map  success {ok.mean():.3f} ({per}){extra}", flush=True)
    return ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="maps per family for the JAX kernels")
    ap.add_argument("--n-ompl", type=int, default=34, help="maps per family for the OMPL-RNG versions")
    ap.add_argument("--shape", type=int, nargs="+", default=[64, 64])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--planners", default="sprm,rt")
    args = ap.parse_args(argv)
    if args.n < 1 or args.n_ompl < 0 or args.repeats < 1:
        ap.error("--n and --repeats must be >= 1, --n-ompl >= 0")
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    p = _problems(args.n, tuple(args.shape), jax.random.key(0))
    for name in args.planners.split(","):
        planner = make(name[: -len("_jax")], impl="jax") if name.endswith("_jax") else make(name)
        res, first, wall, cpu = _timed(lambda i: planner.plan(jax.random.key(i), p), args.repeats)
        _report(name, p, res, wall, cpu, first)
        if args.n_ompl and not name.endswith("_jax"):
            sub = p[np.concatenate([np.arange(args.n_ompl) + k * args.n for k in range(3)])]
            ompl = make(f"{name}_ompl", workers=2)
            ompl.plan(jax.random.key(0), sub[:2])  # start the worker pool outside the timing
            t = time.perf_counter()
            res_o = jax.block_until_ready(ompl.plan(jax.random.key(0), sub))
            _report(f"{name}_ompl", sub, res_o, time.perf_counter() - t)
            res_j = jax.block_until_ready(planner.plan(jax.random.key(0), sub))
            _report(f"{name} (sub)", sub, res_j, float("nan"))


if __name__ == "__main__":
    main()
