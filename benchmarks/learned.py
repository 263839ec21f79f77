"""Inference speed of the learned planners (shipped VIN and GPPN) on generated 64x64 maps.

Prints, per planner, the compile time (first call) apart from the median over ``--repeats``
timed ``plan`` calls (network forward pass in batches + batched greedy rollout, after
``block_until_ready``) in ms per map, with the split between forward pass and rollout, and
the success rate judged by ``pbjax.eval.metrics`` (never by the planner). The same-run
baseline is ``astar`` on the same maps.

Example::

    python benchmarks/learned.py                     # 100 maps per family, shipped weights
    python benchmarks/learned.py --n 1000 --planners vin
"""

from __future__ import annotations

import argparse

import jax
import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="maps per family (default 100)")
    ap.add_argument("--families", default="uniform,block,house")
    ap.add_argument("--planners", default="vin,gppn")
    ap.add_argument("--batch-size", type=int, default=64, help="maps per forward pass (default 64)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from pbjax import eval as ev
    from pbjax import planners as registry
    from pbjax.timing import median_seconds, timed
    from pbjax.planners.learned import rollout

    families = args.families.split(",")
    map_key, plan_key = jax.random.split(jax.random.key(args.seed))
    problems, _, _ = ev.generate_families(families, map_key, args.n, shape=(64, 64))
    b = problems.batch_size
    print(f"device: {jax.devices()[0].device_kind}; {b} maps 64x64 ({', '.join(families)}), batch {args.batch_size}")

    base = registry.make("astar")
    _, first = timed(base.plan, plan_key, problems)
    t_base = median_seconds(lambda: base.plan(plan_key, problems), args.repeats)
    print(f"  {'astar':<6} {1e3 * t_base / b:9.3f} ms/map (first call incl. compile {first:.1f} s)  [baseline]")

    for name in args.planners.split(","):
        p = registry.make(name, batch_size=args.batch_size)
        res, first = timed(p.plan, plan_key, problems)
        t_plan = median_seconds(lambda: p.plan(plan_key, problems), args.repeats)
        t_fwd = median_seconds(lambda: p.policy(problems), args.repeats)
        logits, legal = p.policy(problems)
        cap = p.cap(problems.shape)

        def roll():
            return rollout(logits, legal, problems.start, problems.goal, max_steps=cap, movement=p.movement)

        jax.block_until_ready(roll())  # its own compile (a call outside plan's batching)
        t_roll = median_seconds(roll, args.repeats)
        m = ev.metrics(problems, res, movement=p.movement)  # judged under the model it was trained under
        fam = np.asarray(problems.family_id)
        ok = np.asarray(m["success"])
        per = ", ".join(f"{f} {100 * ok[fam == i].mean():.1f}" for i, f in enumerate(families))
        print(f"  {name:<6} {1e3 * t_plan / b:9.3f} ms/map (forward {1e3 * t_fwd / b:.3f} + rollout {1e3 * t_roll / b:.3f}; "
              f"first call incl. compile {first:.1f} s) = {t_plan / t_base:.1f}x astar | success {100 * ok.mean():.1f} % ({per})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
