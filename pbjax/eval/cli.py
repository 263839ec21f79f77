"""``pbjax bench``: benchmark planners on generated or external maps, print the table, write
results, plots and an OMPL benchmark log.

    pbjax bench --planners astar,dijkstra,wavefront --families uniform,block,house --n 100 --out results/
    pbjax bench --maps ../shared/data/movingai/street --pairs 10 --n 30 --out results-street/
    pbjax bench --maps map.yaml plan.json --pairs 10 --planners rrt --option rrt.time_limit=0.5
    pbjax bench --dims 3 --n 20 --out results-3d/
    pbjax bench --planners gppn,astar --corner-cutting --unit-cost --out results-paper/  # judged in moves, corners cut

With ``--maps``, ``--n`` counts maps (the first N of the list: the arguments in order, each folder's
map files sorted by path) and ``--pairs K`` takes K start/goal pairs per map: a seeded choice
among its scenario lines when it has a scenario file (so the optimum is known), else K seeded
random connected pairs (:mod:`pbjax.maps.select`). Only the chosen maps are read, and the
problems on a map share it.

Each planner is judged under its own movement model unless --connectivity / --corner-cutting /
--unit-cost name one for all; results.csv says which (columns movement, planner_movement).
Every argument is checked before any map is generated or read; a bad one exits with status 2
and a message naming it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pbjax.cliargs import UsageError, add_movement_args, check_int, check_out_dir, movement_from_args, parse_option, planner_options
from pbjax.cliargs import parse_shape as _shape
from pbjax.timing import stopwatch

__all__ = ["add_parser", "run", "load_maps"]

_DEFAULT_SHAPE = {2: (64, 64), 3: (28, 28, 28)}
_MAPS_ARGS = {"paths": "--maps", "n": "--n", "pairs": "--pairs"}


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
    p.add_argument("--n", type=int, default=100,
                   help="generated maps per family; with --maps, how many maps: the first N of the list (default 100)")
    p.add_argument("--maps", nargs="+", default=None, metavar="DIR_OR_FILE",
                   help="external maps instead of generated ones: files or folders (searched recursively, sorted by path) of "
                        "MovingAI .map (with the .map.scen beside it), .3dmap (with .3dmap.3dscen), ROS .yaml, HouseExpo .json "
                        "or pbjax .npz datasets")
    p.add_argument("--pairs", type=int, default=0,
                   help="start/goal pairs per map: a seeded choice among the map's scenario lines (optimum known), else seeded "
                        "random connected pairs; 0 = the pairs the maps bring (default; maps without a scenario need --pairs)")
    p.add_argument("--option", action="append", type=parse_option, default=[], metavar="PLANNER.KEY=VALUE",
                   help="a planner parameter for pbjax.planners.make, e.g. astar.connectivity=4 or rrt.time_limit=0.5 "
                        "(repeatable; values are read as bool, int, float, JSON or text; recorded in the provenance)")
    p.add_argument("--dims", type=int, choices=(2, 3), default=2, help="2D (64x64) or 3D (28x28x28) generated maps")
    p.add_argument("--shape", type=_shape, default=None, help="generated map size, e.g. 64x64 or 16x16x16 (overrides --dims)")
    p.add_argument("--seed", type=int, default=0, help="seed (>= 0) for maps, pairs and planners (default 0)")
    p.add_argument("--trials", type=int, default=1, help="runs per planner and problem (default 1)")
    p.add_argument("--chunk-size", type=int, default=None, help="problems per planner call, >= 1 (default: all at once)")
    p.add_argument("--timing", choices=("batch", "per_problem"), default="batch",
                   help="JAX planners' time column: the call's seconds / batch size (batch, default) or each "
                        "problem planned alone after the compile (per_problem; slower); the amortised figure "
                        "is kept in amortised_time_s either way")
    add_movement_args(p, what="(judge every planner under this model; default: each planner under its own)")
    p.add_argument("--table", default=None, choices=("II", "III", "IV", "full"), help="table layout (default II in 2D, IV in 3D)")
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def load_maps(paths, *, n: int | None = None, pairs: int = 0, seed: int = 0, movement=None):
    """Loads the first ``n`` maps named by files or folders with ``pairs`` start/goal pairs per
    map (0 = the maps' own) into one :class:`pbjax.Problems` batch; see :mod:`pbjax.maps.select`.

    Returns ``(problems, info)``; errors name ``--maps``, ``--n`` and ``--pairs``.
    """
    from pbjax.maps import select

    files = select.map_files(paths, argname="--maps")
    return select.load_selected(files, n=n, pairs=pairs, seed=seed, movement=movement, argnames=_MAPS_ARGS)


def _make_planners(names, options, nd) -> dict:
    """``{label: planner}`` built with their ``--option`` values; errors name the argument."""
    from pbjax import planners as registry

    out = {}
    for name in names:
        opts = options.get(name, {})
        try:
            entry = registry.info(name)
        except KeyError as e:
            raise UsageError(f"--planners: {e.args[0]}") from None
        if nd is not None and nd not in entry.dims:
            raise UsageError(f"--planners: {name!r} plans {' or '.join(f'{d}D' for d in entry.dims)} maps, these maps are {nd}D")
        try:
            out[name] = registry.make(name, **opts)
        except (TypeError, ValueError, KeyError) as e:
            given = " ".join(f"{name}.{k}={v!r}" for k, v in opts.items())
            where = f"--option {given}" if opts else "--planners"
            raise UsageError(f"{where}: {e.args[0] if e.args else e}") from None
    return out


def _check(args):
    """Checks every argument before any work: ``(out, map files or None, planners, options)``."""
    from pbjax.maps import select

    check_int(args.n, "--n", lo=1)
    check_int(args.trials, "--trials", lo=1)
    check_int(args.pairs, "--pairs", lo=0)
    check_int(args.seed, "--seed", lo=0)
    if args.chunk_size is not None:
        check_int(args.chunk_size, "--chunk-size", lo=1)
    out = check_out_dir(args.out, "--out")
    names = [p.strip() for p in args.planners.split(",") if p.strip()]
    if not names:
        raise UsageError(f"--planners: no planner named in {args.planners!r}")
    if len(set(names)) != len(names):
        raise UsageError(f"--planners: a planner is named twice in {args.planners!r}")
    options = planner_options(names, getattr(args, "option", None))
    files = None
    if args.maps:
        try:
            files = select.map_files(args.maps, argname="--maps")
            select.check_selection(files, n=args.n, pairs=args.pairs, argnames=_MAPS_ARGS)
        except ValueError as e:
            raise UsageError(str(e)) from None
        dims = {f.ndim for f in files[: args.n]} - {None}
        nd = dims.pop() if len(dims) == 1 else None
    else:
        nd = len(args.shape) if args.shape else args.dims
    planners = _make_planners(names, options, nd)
    from pbjax.eval.benchmark import check_out

    settings = {"maps": [str(m) for m in args.maps], "n": args.n} if args.maps else {"n_per_family": args.n}
    settings.update(pairs=args.pairs, planner_options=options)
    try:  # a folder holding another run is refused before the maps load
        check_out(out, planners=names, trials=args.trials, timing=args.timing, generator=settings)
    except ValueError as e:
        raise UsageError(str(e)) from None
    return out, files, planners, options


def run(args) -> int:
    """Runs ``pbjax bench`` for parsed ``args``; returns the exit status."""
    import jax

    from pbjax import eval as ev
    from pbjax.maps import select

    out, files, planners, options = _check(args)
    movement = movement_from_args(args)
    key = jax.random.key(args.seed)
    map_key, pair_key, plan_key = jax.random.split(key, 3)
    with stopwatch() as load:
        if files is not None:
            problems, info = select.load_selected(files, n=args.n, pairs=args.pairs, seed=args.seed, movement=movement,
                                                  argnames=_MAPS_ARGS)
            settings = {"maps": [str(m) for m in args.maps], "n": args.n, "pairs": args.pairs, "seed": args.seed,
                        "selection": info}
        else:
            shape = args.shape or _DEFAULT_SHAPE[args.dims]
            problems, settings, _ = ev.generate_families(args.families, map_key, args.n, shape=shape)
            if args.pairs:
                problems = ev.random_pairs(problems, pair_key, args.pairs, movement=movement)
            settings["pairs"] = args.pairs
        settings["planner_options"] = options
        jax.block_until_ready(problems.maps)
    load_s = load.seconds
    print(f"{problems.batch_size} problems on {problems.num_maps} maps of shape {problems.shape} ready in {load_s:.1f} s; "
          f"planners: {','.join(planners)}")
    with stopwatch() as run_time:
        try:
            df = ev.benchmark(
                planners,
                problems,
                key=plan_key,
                trials=args.trials,
                out=out,
                chunk_size=args.chunk_size,
                timing=args.timing,
                movement=movement,
                progress=not args.quiet,
                generator=settings,
                load_time=load_s,
            )
        except (KeyError, ValueError) as e:  # --out holds a different run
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
        picture = _picture(problems, df, planners, plan_key, out / "plots" / "run")
        if picture is not None:
            written.append(picture)
    compile_s = df.drop_duplicates(["planner"])["compile_s"].sum()
    print(f"benchmark: {run_s:.1f} s for {len(df)} runs (compile {compile_s:.1f} s, see results.csv for per-run times)")
    print("wrote:")
    for w in written:
        print(f"  {w}")
    return 0


def _picture(problems, df, planners, key, stem):
    """The first planner's run on the problem with the median search space (median path length
    for planners without one)."""
    from pbjax.eval.plots import plot_run, save_figure

    name = df["planner"].iloc[0]
    sub = df[(df.planner == name) & df.success.astype(bool)]
    if sub.empty:
        return None
    i = int(sub.sort_values("path_length").iloc[len(sub) // 2]["problem"]) if sub.search_space.isna().all() else int(
        sub.sort_values("search_space").iloc[len(sub) // 2]["problem"]
    )
    one = problems[i]
    result = planners[name].plan(key, one)
    fig = plot_run(one, result, 0, title=f"{name}: problem {i} ({problems.family_of(i) or problems.map_name_of(i)})")
    return save_figure(fig, stem, ("png", "pdf"))[0]
