"""``pbjax show`` (an animation of one planner's search to GIF/MP4) and ``pbjax view`` (the
browser viewer on 127.0.0.1)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pbjax.cliargs import UsageError, check_int, check_out_dir, parse_shape, parse_value

__all__ = ["add_parser"]


def _key_value(text: str) -> tuple:
    key, eq, value = text.partition("=")
    if not eq or not key.strip().isidentifier():
        raise argparse.ArgumentTypeError(f"--option: expected KEY=VALUE (e.g. connectivity=4), got {text!r}")
    return key.strip(), parse_value(value)


def _cmd_show(args) -> int:
    import jax

    from pbjax import maps, planners, viz

    check_int(args.seed, "--seed", lo=0)
    check_int(args.index, "--index", lo=0)
    for name in ("search_frames", "path_frames", "fps"):
        check_int(getattr(args, name), "--" + name.replace("_", "-"), lo=1)
    out = Path(args.out or f"{args.planner}.gif")
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise UsageError(f"--out: {str(out)!r}: use a .gif or .mp4 file name")
    if out.is_dir():
        raise UsageError(f"--out: {str(out)!r} is a folder")
    check_out_dir(out.parent, "--out")
    if args.planner not in planners.names():
        raise UsageError(f"--planner: unknown planner {args.planner!r}; `pbjax planners` lists them")
    from pbjax.viz.viewer import make_planner

    planner, _ = make_planner(args.planner, dict(args.option))  # with trace=True where the planner takes it
    if args.map:
        from pbjax.cli import _load_any

        path = Path(args.map)
        if not path.is_file():
            raise UsageError(f"--map: {str(path)!r}: no such file")
        problems, _ = _load_any(path, n=args.index + 1, seed=args.seed)
        if args.index >= problems.batch_size:
            raise UsageError(f"--index: {args.index} is out of range ({path} gives {problems.batch_size} problems)")
        problems = problems[args.index]
    else:
        shape = args.shape or (64, 64)
        problems = maps.generate(args.family, jax.random.key(args.seed), 1, shape=shape)
    t0 = time.perf_counter()
    result = jax.block_until_ready(planner.plan(jax.random.key(args.seed), problems))
    t1 = time.perf_counter()
    viz.animate(problems, 0, result, out, planner=args.planner, search_frames=args.search_frames, path_frames=args.path_frames,
                fps=args.fps)
    t2 = time.perf_counter()
    traced = any(k in result.extras for k in ("trace", "trace_points"))
    print(f"{args.planner}: {int(result.expansions[0])} expansions, path of {int(result.path_len[0])} waypoints "
          f"({t1 - t0:.2f} s planning, compilation included)" + ("" if traced else "; no search trace, visited cells shown at once"))
    print(f"animation: {out} ({t2 - t1:.2f} s)")
    return 0


def _cmd_view(args) -> int:
    from pbjax.data import data_dir
    from pbjax.viz.viewer import serve

    check_int(args.port, "--port", lo=0)
    if args.port > 65535:
        raise UsageError(f"--port: must be at most 65535, got {args.port}")
    data = Path(args.data) if args.data else data_dir()
    if args.data and not data.is_dir():
        raise UsageError(f"--data: {str(data)!r} is not a folder")
    try:
        serve(args.port, data if data.is_dir() else None)
    except OSError as e:
        raise UsageError(f"--port: cannot listen on 127.0.0.1:{args.port} ({e.strerror or e})") from None
    return 0


def add_parser(sub) -> None:
    s = sub.add_parser(
        "show",
        help="animate one planner's search and path to a GIF (or MP4)",
        description=("Plan one problem (a generated map, or a map file) with a planner, recording its search trace where "
                     "the planner has one, and write an animation: the search step by step, then the path."),
    )
    s.add_argument("--planner", required=True, help="planner name (see `pbjax planners`)")
    s.add_argument("--family", default="house", help="generated map family: uniform, block or house (default house)")
    s.add_argument("--shape", type=parse_shape, default=None, help="generated map size, e.g. 64x64 or 16x16x16 (default 64x64)")
    s.add_argument("--map", default=None, help="a map file (MovingAI .map, .3dmap, ROS .yaml, HouseExpo .json, dataset .npz) "
                                               "instead of a generated map")
    s.add_argument("--index", type=int, default=0, help="which problem of the map file (default 0)")
    s.add_argument("--seed", type=int, default=0, help="seed of the generated map and the planner (default 0)")
    s.add_argument("--option", action="append", type=_key_value, default=[], metavar="KEY=VALUE",
                   help="a planner option, e.g. --option connectivity=4 (repeatable)")
    s.add_argument("--search-frames", type=int, default=60, help="at most this many frames of search (default 60)")
    s.add_argument("--path-frames", type=int, default=20, help="at most this many frames drawing the path (default 20)")
    s.add_argument("--fps", type=int, default=15, help="frames per second (default 15)")
    s.add_argument("--out", default=None, help="the .gif or .mp4 to write (default PLANNER.gif)")
    s.set_defaults(func=_cmd_show)

    v = sub.add_parser(
        "view",
        help="the interactive viewer in a browser (served on 127.0.0.1)",
        description=("Serve the viewer on http://127.0.0.1:PORT/: pick a map and planners, click start and goal, watch "
                     "the search and read the nine metrics. Only this machine can connect."),
    )
    v.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 picks a free one)")
    v.add_argument("--data", default=None, help="folder of map files to offer (default: the benchmark data folder)")
    v.set_defaults(func=_cmd_view)
