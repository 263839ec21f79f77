"""Time to generate a batch of maps with connected start/goal pairs, per family.

Prints, per family: compile time (first call minus a warm call), the median and min of the
warm ``generate`` wall time over repeats (end to end: kernel, host checks, ``Problems``), its
median process CPU time (all threads; less sensitive than wall time to other load on a shared
machine), the map-only time (``map_batch``, no start/goal) as the same-run baseline, and maps
per second.

    python benchmarks/generate.py                      # 3000 maps of 64x64, 5 repeats
    python benchmarks/generate.py --n 200 --shape 28 28 28 --repeats 3
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics

import jax

import pbjax
import pbjax.maps as maps
from pbjax.timing import time_calls, timed


def _timed(fn, repeats: int) -> tuple[list[float], list[float]]:
    """Wall and process-CPU seconds of ``fn(r)`` for ``r < repeats``."""
    t = time_calls(fn, repeats, warmup=False, index=True)
    return list(t.wall), list(t.cpu)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3000, help="maps per batch (default 3000)")
    ap.add_argument("--shape", type=int, nargs="+", default=[64, 64], help="map shape (default 64 64)")
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats after compilation (default 5)")
    ap.add_argument("--families", nargs="*", default=None, help="families (default: all registered)")
    ap.add_argument("--min-distance", type=float, default=0.0)
    args = ap.parse_args(argv)
    shape = tuple(args.shape)
    families = args.families or maps.generator_names()
    print(f"pbjax {pbjax.__version__}, jax {jax.__version__}, device {jax.devices()[0].device_kind}, "
          f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}")
    print(f"n={args.n} shape={shape} repeats={args.repeats} min_distance={args.min_distance}")
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print(f"{'family':10s} {'compile_s':>9s} {'gen_median_s':>12s} {'gen_min_s':>9s} {'gen_cpu_s':>9s} "
          f"{'maps_only_s':>11s} {'maps/s':>9s}")
    for fam in families:
        key = jax.random.key(0)

        def gen(r, fam=fam):
            p = maps.generate(fam, jax.random.fold_in(key, r), args.n, shape=shape, min_distance=args.min_distance)
            return p.occupancy

        def only(r, fam=fam):
            return maps.map_batch(fam, jax.random.fold_in(key, r), args.n, shape=shape)

        _, first = timed(gen, 1000)
        jax.block_until_ready(only(1000))
        times, cpu = _timed(gen, args.repeats)
        base, _ = _timed(only, args.repeats)
        med = statistics.median(times)
        print(f"{fam:10s} {first - med:9.2f} {med:12.3f} {min(times):9.3f} {statistics.median(cpu):9.3f} "
              f"{statistics.median(base):11.3f} {args.n / med:9.0f}")
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
