"""Evaluation speed: metric time for N maps x 3 planners, and the runner's overhead.

    python benchmarks/eval.py                      # the issue's sizes: 3000 maps, astar/dijkstra/wavefront
    python benchmarks/eval.py --n 600 --repeats 3  # a lighter run on a shared CPU

Prints (medians over --repeats, after compilation; compile times apart):
- metric time: the nine-metric kernel for every planner's results (target < 1 s for
  3000 maps x 3 planners), plus the shared optimum (Dijkstra distance field) and distance
  transform that the runner computes once per chunk for all planners;
- runner overhead: ``pbjax.eval.benchmark`` wall time (compiled planners reused), in memory and
  writing a results folder, against the sum of the bare ``planner.plan`` calls plus the metric
  time, measured in the same run (target < 10%). The metric time has its own target, so the
  overhead is what the runner adds beyond planning and metrics (placement, timing, rows, files);
  the overhead over the bare calls alone is printed too.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

import jax


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=3000, help="maps (split over the families; default 3000)")
    ap.add_argument("--shape", default="64x64", help="map shape (default 64x64)")
    ap.add_argument("--families", default="uniform,block,house")
    ap.add_argument("--planners", default="astar,dijkstra,wavefront")
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats per figure (median)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from pbjax import eval as ev
    from pbjax import planners as registry
    from pbjax.eval.metrics import clearance_field, metrics, optimal_lengths
    from pbjax.timing import median_seconds, time_calls, timed

    shape = tuple(int(x) for x in args.shape.split("x"))
    families = args.families.split(",")
    per = max(1, args.n // len(families))
    key = jax.random.key(args.seed)
    map_key, plan_key = jax.random.split(key)
    (problems, _, _), gen_s = timed(ev.generate_families, families, map_key, per, shape=shape)
    print(f"device: {jax.devices()[0].device_kind} x{jax.device_count()}; {problems.batch_size} maps {shape} "
          f"({', '.join(families)}) generated in {gen_s:.1f} s")
    planners = {name: registry.make(name) for name in args.planners.split(",")}

    # bare planner calls (warm-up = compile, then timed)
    results, bare = {}, {}
    for name, p in planners.items():
        t = time_calls(lambda p=p: p.plan(plan_key, problems), args.repeats)
        results[name], bare[name] = t.out, t.median
        print(f"  bare {name:<10} {bare[name]:8.3f} s/batch  (first call incl. compile {t.first:.1f} s)")

    # metrics: shared fields once, the kernel per planner
    fields = time_calls(lambda: (optimal_lengths(problems), clearance_field(problems)), args.repeats)
    (opt, edt), fields_first, t_fields = fields.out, fields.first, fields.median

    def all_metrics():
        return [metrics(problems, r, optimal=opt, clearance=edt) for r in results.values()]

    timed_metrics = time_calls(all_metrics, args.repeats)
    metrics_first, t_metrics = timed_metrics.first, timed_metrics.median
    n, m = problems.batch_size, len(planners)
    work = t_metrics + t_fields
    print(f"metric kernel, {n} maps x {m} planners: {t_metrics:.3f} s (median of {args.repeats}; "
          f"first call incl. compile {metrics_first:.1f} s)")
    print(f"shared optimum + distance transform (once per batch): {t_fields:.3f} s (first call {fields_first:.1f} s)")
    print(f"metric time (kernel + optimum + distance transform): {work:.3f} s  "
          f"target < 1 s -> {'OK' if work < 1 else 'MISSED'}")

    # runner overhead: first run compiles (cached per planner object), then timed runs, in
    # memory and writing its results folder (a fresh one per run)
    ev.benchmark(planners, problems, key=plan_key, progress=False)
    t_runner = median_seconds(lambda: ev.benchmark(planners, problems, key=plan_key, progress=False), args.repeats)
    tmp = Path(tempfile.mkdtemp(prefix="pbjax-eval-bench-"))
    runs = iter(range(args.repeats))
    try:
        t_runner_out = median_seconds(
            lambda: ev.benchmark(planners, problems, key=plan_key, progress=False, out=tmp / f"run{next(runs)}"), args.repeats
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    t_bare = sum(bare.values())
    print(f"bare planner calls: {t_bare:.3f} s; bare calls + metric time: {t_bare + work:.3f} s")
    for what, t in (("in memory", t_runner), ("writing results/", t_runner_out)):
        over = (t - t_bare - work) / t_bare * 100
        print(f"runner ({what}): {t:.3f} s -> overhead over bare calls + metric time {over:+.1f}% "
              f"(target < 10% -> {'OK' if over < 10 else 'MISSED'}); over bare calls alone {(t - t_bare) / t_bare * 100:+.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
