"""``pbjax bench``: benchmark planners on generated or external maps, print the table, write
results, plots and an OMPL benchmark log.

    pbjax bench --planners astar,dijkstra,wavefront --families uniform,block,house --n 100 --out results/
    pbjax bench --maps ../shared/data/movingai/street --n 200 --out results-street/
    pbjax bench --dims 3 --n 20 --out results-3d/
    pbjax bench --planners gppn,astar --corner-cutting --unit-cost --out results-paper/  # judged in moves, corners cut

Each planner is judged under its own movement model unless --connectivity / --corner-cutting /
--unit-cost name one for all; results.csv says which (columns movement, planner_movement).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pbjax.cliargs import add_movement_args, movement_from_args
from pbjax.cliargs import parse_shape as _shape
from pbjax.timing import stopwatch

__all__ = ["add_parser", "run", "load_maps"]

_DEFAULT_SHAPE = {2: (64, 64), 3: (28, 28, 28)}


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Adds the ``bench`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser(
        "bench",
        help="benchmark planners: table, results, plots",
        description=(
            "Run every planner on every map (batched, compiled once per planner and shape), evaluate the nine "
            "metrics, print the paper's summary table with 95% bootstrap intervals, and write results.csv "
            "(with provenance), table.md/.tex, bar and violin plots (PNG+PDF), a picture of one run and an "
            "OMPL benchmark log. Started again with the same arguments, an interrupted run resumes."
        ),
    )
    p.add_argument("--planners", default="astar,dijkstra,wavefront", help="comma-separated planner names (see `pbjax planners`)")
    p.add_argument("--families", default="uniform,block,house", help="generated map families (ignored with --maps)")
    p.add_argument("--n", type=int, default=100, help="maps per family, or at most this many problems from --maps (default 100)")
    p.add_argument("--maps", nargs="+", default=None, metavar="DIR_OR_FILE",
                   help="external maps instead of generated ones: a pbjax .npz dataset, MovingAI .map (with .scen), .3dmap, or folders of them")
    p.add_argument("--pairs", type=int, default=0, help="random start/goal pairs per map (complex analysis); 0 = the maps' own pairs")
    p.add_argument("--dims", type=int, choices=(2, 3), default=2, help="2D (64x64) or 3D (28x28x28) generated maps")
    p.add_argument("--shape", type=_shape, default=None, help="generated map size, e.g. 64x64 or 16x16x16 (overrides --dims)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed for maps and planners (default 0)")
    p.add_argument("--trials", type=int, default=1, help="runs per planner and problem (default 1)")
    p.add_argument("--chunk-size", type=int, default=None, help="problems per planner call (default: all at once)")
    add_movement_args(p, what="(judge every planner under this model; default: each planner under its own)")
    p.add_argument("--table", default=None, choices=("II", "III", "IV", "full"), help="table layout (default II in 2D, IV in 3D)")
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def load_maps(paths, *, limit: int | None = None):
    """Loads external maps named by files or folders into one :class:`pbjax.Problems` batch."""
    from pbjax import maps

    if hasattr(maps, "load_any"):
        batches = [maps.load_any(Path(p)) for p in paths]
    else:
        batches = []
        for p in map(Path, paths):
            if not p.exists():
                raise SystemExit(f"--maps: {p}: no such file or folder")
            if p.suffix == ".npz":
                batches.append(maps.load_problems(p)[0])
            elif p.suffix == ".3dmap" or (p.is_dir() and any(p.rglob("*.3dmap"))):
                batches.append(maps.load_voxel(p, max_problems=limit))
            elif p.suffix == ".map" or (p.is_dir() and any(p.rglob("*.map"))):
                batches.append(maps.load_movingai(p, max_problems=limit))
            else:
                raise SystemExit(f"--maps: {p}: expected a .npz dataset, a .map or .3dmap file, or a folder of them")
    problems = batches[0] if len(batches) == 1 else maps.stack_problems(batches)
    if limit is not None and problems.batch_size > limit:
        problems = problems[:limit]
    return problems


def run(args) -> int:
    """Runs ``pbjax bench`` for parsed ``args``; returns the exit status."""
    import jax

    from pbjax import eval as ev

    if args.n < 1:
        raise SystemExit("--n: must be at least 1")
    if args.trials < 1:
        raise SystemExit("--trials: must be at least 1")
    out = Path(args.out)
    key = jax.random.key(args.seed)
    map_key, pair_key, plan_key = jax.random.split(key, 3)
    movement = movement_from_args(args)
    with stopwatch() as load:
        if args.maps:
            problems = load_maps(args.maps, limit=None if args.pairs else args.n)
            if args.pairs:
                problems = ev.random_pairs(problems[: args.n], pair_key, args.pairs, movement=movement)
            settings = {"maps": [str(m) for m in args.maps], "n": args.n, "pairs": args.pairs}
        else:
            shape = args.shape or _DEFAULT_SHAPE[args.dims]
            problems, settings, _ = ev.generate_families(args.families, map_key, args.n, shape=shape)
            if args.pairs:
                problems = ev.random_pairs(problems, pair_key, args.pairs, movement=movement)
            settings["pairs"] = args.pairs
        jax.block_until_ready(problems.maps)
    load_s = load.seconds
    print(f"{problems.batch_size} problems of shape {problems.shape} ready in {load_s:.1f} s; planners: {args.planners}")
    with stopwatch() as run_time:
        try:
            df = ev.benchmark(
                args.planners,
                problems,
                key=plan_key,
                trials=args.trials,
                out=out,
                chunk_size=args.chunk_size,
                movement=movement,
                progress=not args.quiet,
                generator=settings,
                load_time=load_s,
            )
        except (KeyError, ValueError) as e:  # unknown planner, or --out holds a different run
            raise SystemExit(f"pbjax bench: {e.args[0] if e.args else e}") from None
    run_s = run_time.seconds
    table_name = args.table or ("IV" if problems.ndim == 3 else "II")
    by = ["family", "planner"] if df["family"].nunique() > 1 else ["planner"]
    overall = ev.summary_table(df, table_name, by=["planner"])
    md = "## All maps\n\n" + ev.to_markdown(overall)
    tex = ev.to_latex(overall, caption=f"pbjax benchmark (Table {table_name} layout), all maps")
    if by != ["planner"]:
        per = ev.summary_table(df, table_name, by=by)
        md += "\n## Per family\n\n" + ev.to_markdown(per)
        tex += "\n" + ev.to_latex(per, caption=f"pbjax benchmark (Table {table_name} layout), per family")
    (out / "table.md").write_text(md)
    (out / "table.tex").write_text(tex)
    print()
    print(md)
    written = [out / "results.csv", out / "results.provenance.json", out / "table.md", out / "table.tex"]
    prov_path = out / "results.provenance.json"
    import json

    log = ev.to_ompl_log(df, out / "ompl.log", experiment=f"pbjax_{table_name}", provenance=json.loads(prov_path.read_text()))
    written.append(log)
    if not args.no_plots:
        plots = ev.plot_metrics(df, out / "plots")
        written += [p for p in plots if p.suffix == ".png"]
        picture = _picture(problems, df, args, plan_key, out / "plots" / "run")
        if picture is not None:
            written.append(picture)
    compile_s = df.drop_duplicates(["planner"])["compile_s"].sum()
    print(f"benchmark: {run_s:.1f} s for {len(df)} runs (compile {compile_s:.1f} s, see results.csv for per-run times)")
    print("wrote:")
    for w in written:
        print(f"  {w}")
    return 0


def _picture(problems, df, args, key, stem):
    """The first planner's run on the problem with the largest A*-style search space."""
    from pbjax import planners as registry
    from pbjax.eval.plots import plot_run, save_figure

    name = df["planner"].iloc[0]
    sub = df[(df.planner == name) & df.success.astype(bool)]
    if sub.empty:
        return None
    i = int(sub.sort_values("path_length").iloc[len(sub) // 2]["problem"]) if sub.search_space.isna().all() else int(
        sub.sort_values("search_space").iloc[len(sub) // 2]["problem"]
    )
    one = problems[i]
    result = registry.make(name).plan(key, one)
    fig = plot_run(one, result, 0, title=f"{name}: problem {i} ({problems.family_of(i) or problems.map_name_of(i)})")
    return save_figure(fig, stem, ("png", "pdf"))[0]
