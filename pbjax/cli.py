"""The ``pbjax`` command.

    pbjax maps generate --family house --n 3000 --seed 0 --out DIR
    pbjax maps show FILE [--out PNG]
    pbjax planners
    pbjax bench ...        (see ``pbjax bench --help``)
    pbjax train MODEL ...  (see ``pbjax train --help``)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from pbjax.cliargs import UsageError, check_int, check_number, check_out_dir, parse_shape, png_path

__all__ = ["main", "build_parser"]


def _cmd_maps_generate(args) -> int:
    import jax

    from pbjax import maps, viz
    from pbjax.moves import MOVINGAI

    check_int(args.n, "--n", lo=1)
    check_int(args.seed, "--seed", lo=0)
    check_number(args.min_distance, "--min-distance", lo=0.0)
    out = check_out_dir(args.out, "--out")
    shape = args.shape or ((64, 64) if args.dims == 2 else (28, 28, 28))
    key = jax.random.key(args.seed)
    t0 = time.perf_counter()
    problems = maps.generate(args.family, key, args.n, shape=shape, movement=MOVINGAI, min_distance=args.min_distance)
    jax.block_until_ready(problems.maps)
    dt = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    name = f"{args.family}_{'x'.join(map(str, shape))}_n{args.n}_seed{args.seed}"
    settings = {"family": args.family, "n": args.n, "seed": args.seed, "shape": list(shape), "min_distance": args.min_distance,
                "movement": MOVINGAI.to_dict()}
    data_path = out / f"{name}.npz"
    maps.save_problems(data_path, problems, metadata={"generator": settings})
    png = viz.save_png(viz.render_grid(problems, n=min(16, args.n)), out / f"{name}.png")
    print(f"generated {args.n} {args.family} maps of shape {shape} in {dt:.2f} s (including compilation)")
    print(f"dataset: {data_path}")
    print(f"samples: {png}")
    return 0


def _load_any(path: Path, *, n: int, seed: int):
    """Loads a dataset or an external map file into Problems (for ``maps show``).

    MovingAI files bring their scenario problems; ROS and HouseExpo maps have none, so ``n``
    solvable start/goal pairs are drawn with ``seed``.
    """
    import jax

    from pbjax import maps

    name = path.name
    if name.endswith(".npz"):
        return maps.load_problems(path)
    if name.endswith(".map.scen"):
        path, name = path.with_suffix(""), path.with_suffix("").name
    if name.endswith(".3dmap.3dscen"):
        path, name = path.with_suffix(""), path.with_suffix("").name
    if name.endswith(".map"):
        return maps.load_movingai(path, max_problems=n, skip_blocked=True), {}
    if name.endswith(".3dmap"):
        return maps.load_voxel(path, max_problems=n, skip_blocked=True), {}
    key = jax.random.key(seed)
    if name.endswith((".yaml", ".yml")):
        occ, meta = maps.load_ros(path)
        p = maps.sample_problems_on_map(key, occ, n, resolution=meta["resolution"], family="ros", map_name=path.stem)
        return p, {k: v for k, v in meta.items() if k != "values"}
    if name.endswith(".json"):
        occ, meta = maps.read_houseexpo(path)
        p = maps.sample_problems_on_map(key, occ, n, resolution=meta["resolution"], family="houseexpo", map_name=meta["name"])
        return p, meta
    raise UsageError(f"FILE: {str(path)!r}: unknown file type (expected .npz, .map, .map.scen, .3dmap, .yaml or .json)")


def _cmd_maps_show(args) -> int:
    import numpy as np

    from pbjax import viz

    path = Path(args.file)
    if not path.is_file():
        raise UsageError(f"FILE: {str(path)!r}: no such file")
    check_int(args.n, "--n", lo=1)
    check_int(args.seed, "--seed", lo=0)
    if args.index is not None:
        check_int(args.index, "--index", lo=0)
    out = png_path(args.out, path.with_suffix(".png"), "--out")
    problems, meta = _load_any(path, n=args.n, seed=args.seed)
    if args.index is not None and args.index >= problems.batch_size:
        raise UsageError(f"--index: {args.index} is out of range: {path} gives {problems.batch_size} problems here "
                         f"(indices 0 to {problems.batch_size - 1}; map files give at most --n {args.n})")
    maps = np.asarray(problems.maps)
    fill = maps.reshape(maps.shape[0], -1).mean(axis=1)  # per map of the table, then per problem
    fill = fill if problems.map_index is None else fill[np.asarray(problems.map_index)]
    fams = sorted({problems.family_of(i) for i in range(problems.batch_size)})
    print(f"{path}: {problems.batch_size} problems, shape {problems.shape}, families {fams}")
    print(f"fill rate: mean {fill.mean():.3f}, min {fill.min():.3f}, max {fill.max():.3f}")
    if meta:
        print("metadata: " + json.dumps(meta, default=str)[:2000])
    if args.index is not None:
        fig = viz.render(problems, args.index)
    else:
        fig = viz.render_grid(problems, n=min(args.n, problems.batch_size))
    print(f"picture: {viz.save_png(fig, out)}")
    return 0


def _cmd_planners(args) -> int:
    from pbjax import planners

    rows = [planners.info(n) for n in planners.names()]
    width = max([len(r.name) for r in rows] + [4])
    print(f"{'name':<{width}}  {'family':<9} {'backend':<7} dims  description")
    for r in rows:
        dims = ",".join(map(str, r.dims))
        print(f"{r.name:<{width}}  {r.family:<9} {r.backend:<7} {dims:<5} {r.description}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pbjax",
        description="Generate maps, run and benchmark 2D/3D path planners in batched JAX calls.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p_maps = sub.add_parser("maps", help="generate, convert and look at maps", description="Generate and inspect maps.")
    maps_sub = p_maps.add_subparsers(dest="maps_command", metavar="ACTION")
    maps_sub.required = True
    g = maps_sub.add_parser(
        "generate",
        help="generate a batch of maps with start/goal pairs",
        description=(
            "Generate N maps of one family in a single compiled call and write them as a pbjax dataset "
            "(.npz, loadable with pbjax.maps.load_problems) plus a PNG of samples. Every start/goal pair is "
            "connected under the movement model (8-connected, no corner cutting)."
        ),
    )
    g.add_argument("--family", required=True, help="map family: uniform, block or house")
    g.add_argument("--n", type=int, default=100, help="number of maps (default 100)")
    g.add_argument("--seed", type=int, default=0, help="PRNG seed; the same seed gives the same maps (default 0)")
    g.add_argument("--dims", type=int, choices=(2, 3), default=2, help="2D (64x64) or 3D (28x28x28) default shape")
    g.add_argument("--shape", type=parse_shape, default=None, help="map size, e.g. 64x64 or 16x16x16 (overrides --dims)")
    g.add_argument("--min-distance", type=float, default=0.0, help="minimum Euclidean start-goal distance in cells")
    g.add_argument("--out", required=True, help="output folder (created if missing)")
    g.set_defaults(func=_cmd_maps_generate)

    s = maps_sub.add_parser(
        "show",
        help="summarise a dataset or map file and draw it to PNG",
        description=(
            "Print a summary of a pbjax dataset (.npz) or an external map (MovingAI .map/.scen, .3dmap, ROS "
            ".yaml, HouseExpo .json) and write a PNG of it (no screen needed)."
        ),
    )
    s.add_argument("file", help="dataset or map file")
    s.add_argument("--out", default=None,
                   help="PNG to write (.png is added to a name without a suffix; an existing folder gets FILE's name "
                        "with .png inside it; default: next to FILE)")
    s.add_argument("--n", type=int, default=16, help="how many problems to draw in the grid (default 16)")
    s.add_argument("--index", type=int, default=None, help="draw only this problem (0 to the count - 1), larger")
    s.add_argument("--seed", type=int, default=0, help="seed for start/goal pairs on ROS / HouseExpo maps")
    s.set_defaults(func=_cmd_maps_show)

    pl = sub.add_parser("planners", help="list the registered planners")
    pl.set_defaults(func=_cmd_planners)

    from pbjax.eval import cli as eval_cli
    from pbjax.train import cli as train_cli

    eval_cli.add_parser(sub)
    train_cli.add_parser(sub)
    from pbjax.ros import cli as ros_cli  # imports no ROS: rospy loads only when `pbjax ros ...` runs

    ros_cli.add_parser(sub)
    from pbjax.viz import cli as viz_cli  # pbjax show, pbjax view

    viz_cli.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UsageError as e:  # a bad argument, found before any work
        parser.exit(2, f"pbjax: error: {e}\n")
    except (ValueError, KeyError, TypeError, FileNotFoundError) as e:
        # bad input: one clear line naming the argument or file, not a traceback
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        parser.exit(2, f"pbjax: error: {msg}\n")


if __name__ == "__main__":
    sys.exit(main())
