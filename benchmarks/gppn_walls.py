"""GPPN's compiled recurrence on large maps with walls: skipping the all-blocked tiles against
computing every tile, in the same run.

For each MovingAI map (default: three of Table III's game maps), the shipped GPPN's
``infer`` runs on ``--problems`` goals of the map, once with ``skip_blocked=False`` (every
16-cell tile computed) and once with the default (tiles whose cells are all blocked skipped),
alternately, ``--repeats`` times after a compile call; it prints the map, its share of
all-blocked tiles, both median times per map and their ratio, and whether the logits are
equal bit for bit (they must be). The last line is the median ratio over the maps.

Example::

    python benchmarks/gppn_walls.py
    python benchmarks/gppn_walls.py --maps movingai/street/Boston_0_512.map --repeats 3
"""

from __future__ import annotations

import argparse
import time

import numpy as np

DEFAULT_MAPS = ("movingai/games/dao/orz701d.map", "movingai/games/dao/lak405d.map", "movingai/games/sc1/Nightshade.map")
TILE = 16  # the kernel's tile width (pbjax/nets/_csrc/gppn_ffi.cc)


def blocked_tiles(occ: np.ndarray) -> float:
    """The share of the kernel's 16-cell row tiles whose cells are all blocked (padding columns blocked)."""
    h, w = occ.shape
    wc = -(-w // TILE) * TILE
    padded = np.ones((h, wc), bool)
    padded[:, :w] = occ
    return float(padded.reshape(h, wc // TILE, TILE).all(-1).mean())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--maps", default=",".join(DEFAULT_MAPS), help="comma-separated map files under the data folder")
    p.add_argument("--data", default=None, help="the shared data folder (default $PBJAX_DATA or ../shared/data)")
    p.add_argument("--problems", type=int, default=2, help="goals per map, one forward pass (default 2)")
    p.add_argument("--repeats", type=int, default=1, help="timed calls of each variant (default 1)")
    args = p.parse_args(argv)
    if args.problems < 1 or args.repeats < 1:
        p.error("--problems and --repeats: integers >= 1")

    import jax
    import jax.numpy as jnp
    from flax import nnx

    from pbjax.data import data_dir
    from pbjax.maps.io import read_movingai_map
    from pbjax.nets import gppn
    from pbjax.planners.learned import load_model

    if not gppn.compiled_is_fast():
        p.error("the compiled GPPN recurrence is not built or not fast on this CPU (pbjax.nets.gppn.compiled_is_fast)")
    data = data_dir(required=True) if args.data is None else args.data
    model, _ = load_model("gppn")
    run = nnx.jit(lambda m, o, g, skip: m.infer(o, g, skip_blocked=skip), static_argnums=3)
    ratios = []
    print(f"{'map':40s} {'shape':>11s} {'blocked tiles':>13s} {'every tile s/map':>16s} {'skipping s/map':>14s} {'ratio':>6s} same")
    for name in [m for m in args.maps.split(",") if m]:
        occ = np.asarray(read_movingai_map(f"{data}/{name}"))
        free = np.argwhere(~occ)
        goals = free[np.random.default_rng(0).choice(len(free), args.problems)]
        o, g = jnp.asarray(np.repeat(occ[None], args.problems, 0)), jnp.asarray(goals, jnp.int32)
        times = {False: [], True: []}
        out = {skip: np.asarray(run(model, o, g, skip)) for skip in (False, True)}  # compiles
        for _ in range(args.repeats):
            for skip in (False, True):
                t = time.perf_counter()
                jax.block_until_ready(run(model, o, g, skip))
                times[skip].append((time.perf_counter() - t) / args.problems)
        every, skipping = np.median(times[False]), np.median(times[True])
        ratios.append(every / skipping)
        same = np.array_equal(out[False], out[True])
        print(f"{name:40s} {str(occ.shape):>11s} {100 * blocked_tiles(occ):12.1f}% {every:16.2f} {skipping:14.2f} "
              f"{every / skipping:5.2f}x {same}", flush=True)
    print(f"median speed-up over {len(ratios)} maps: {np.median(ratios):.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
