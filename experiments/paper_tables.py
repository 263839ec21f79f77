"""The PathBench paper's Tables II, III and IV (and its figure), one command each.

    python experiments/paper_tables.py --table II            # classical 2D: 64x64, city, video game
    python experiments/paper_tables.py --table III           # every trained learned planner, same maps
    python experiments/paper_tables.py --table IV            # classical 3D: 28x28x28
    python experiments/paper_tables.py --table all --quick   # a small subset of each (for tests)

Each map set is benchmarked by :func:`pbjax.eval.benchmark` in batched calls (all of a table's
planners, chunked, resumable), summarised by :func:`pbjax.eval.summary_table` (means with 95 %
bootstrap intervals) and written beside the paper's numbers as ``table_<T>.{csv,md,tex}`` under
``--out`` (default ``experiments/results/``), with the per-problem rows
(``table_<T>_<set>.csv.gz``), the bar and violin plots of every metric
(``figures/table_<T>_<set>/``) and the provenance (``table_<T>.provenance.json``: versions,
commit, device, seeds, planner settings, wall times and the machine's load). The benchmark's
own resumable folders go to ``<out>/runs/``: a run started again with the same arguments
reuses every verified chunk.

Map sets (seeded, so the same seed gives the same problems):

- ``64x64``: 1000 generated maps of each family (uniform, block, house), one connected
  start/goal pair each (``pbjax.maps.generate``).
- ``city``: the 30 MovingAI street maps (512 x 512) with 10 start/goal pairs per map drawn
  from their scenario files (:mod:`pbjax.maps.select`), so every optimum is known.
- ``game``: the MovingAI video-game maps that are 800 cells wide or more (the paper's
  800-1200 category; 13 in the shared data, see :data:`GAME_MAPS`), 10 scenario pairs each.
- ``28x28x28``: 1000 generated 3D maps of each family.

Planners: Table II runs the paper's seven classical 2D planners, Table IV its five 3D ones,
Table III every registered planner whose registry family is ``learned`` and that plans 2D maps
and builds with its shipped weights (a learned planner without weights is listed as skipped),
so a newly registered trained planner joins the table without a change here. OMPL planners run
with the adapter's defaults (stop at the first solution, the per-planner collision-check
budget, a 10 s time limit) unless ``--time-limit`` or ``--option`` say otherwise; the settings
used are recorded in the provenance.
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Optional

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "experiments" / "results"

#: The planners of the classical tables, in the paper's row order.
CLASSICAL_2D = ("astar", "wavefront", "dijkstra", "sprm", "rrt", "rrt_star", "rrt_connect")
CLASSICAL_3D = ("astar", "wavefront", "dijkstra", "sprm", "rrt_connect")

#: The paper's planner names -> pbjax planner ids (learned planners that are not registered yet
#: keep the id they are expected under).
PAPER_NAMES = {
    "A*": "astar",
    "Wavefront": "wavefront",
    "Dijkstra": "dijkstra",
    "SPRM": "sprm",
    "RRT": "rrt",
    "RRT*": "rrt_star",
    "RRT-Connect": "rrt_connect",
    "VIN": "vin",
    "MPNet": "mpnet",
    "GPPN": "gppn",
    "Online LSTM": "online_lstm",
    "CAE-LSTM": "cae_lstm",
    "Bagging LSTM": "bagging_lstm",
    "WPN": "wpn",
}

# The paper's rows (Toma et al.; transcribed in ../shared/paper_tables.md): per table and map
# set, planner -> (path deviation %, distance left if failed, time s, success %) for II / III
# and (success %, path length, deviation %, time s, smoothness) for IV.
_PAPER_II = {
    "64x64": {"A*": (0.00, 0.00, 0.103, 100.0), "Wavefront": (0.34, 0.00, 0.334, 100.0), "Dijkstra": (0.00, 0.00, 0.578, 100.0),
              "SPRM": (30.24, 1.87, 0.596, 95.0), "RRT": (13.11, 1.83, 7.334, 97.6), "RRT*": (6.29, 1.46, 9.412, 94.3),
              "RRT-Connect": (17.77, 0.18, 0.137, 99.5)},
    "city": {"A*": (0.00, 0.00, 3.816, 100.0), "Wavefront": (1.08, 0.00, 8.468, 100.0), "Dijkstra": (0.00, 0.00, 9.928, 100.0),
             "SPRM": (123.64, 13.68, 5.377, 93.6), "RRT": (54.98, 3.43, 39.248, 95.7), "RRT*": (32.71, 4.11, 43.464, 95.1),
             "RRT-Connect": (65.08, 5.35, 3.489, 96.6)},
    "game": {"A*": (0.00, 0.00, 31.567, 100.0), "Wavefront": (1.65, 0.00, 43.517, 100.0), "Dijkstra": (0.00, 0.00, 42.366, 100.0),
             "SPRM": (287.21, 0.00, 44.498, 100.0), "RRT": (128.90, 64.38, 64.881, 42.6), "RRT*": (104.30, 56.21, 68.971, 36.7),
             "RRT-Connect": (112.90, 25.92, 30.84, 95.30)},
}
_PAPER_III = {
    "64x64": {"VIN": (76.31, 21.80, 0.583, 28.7), "MPNet": (28.17, 32.60, 0.988, 21.4), "GPPN": (5.81, 26.11, 5.813, 35.7),
              "Online LSTM": (0.45, 7.65, 0.172, 67.6), "CAE-LSTM": (0.50, 9.27, 0.216, 61.3),
              "Bagging LSTM": (1.63, 1.41, 1.052, 92.3), "WPN": (1.86, 0.00, 0.617, 100.0)},
    "city": {"VIN": (100.00, 184.21, 32.612, 0.0), "GPPN": (100.00, 184.21, 57.633, 0.0), "Online LSTM": (1.05, 87.51, 3.328, 16.7),
             "CAE-LSTM": (4.49, 91.20, 4.241, 10.0), "Bagging LSTM": (31.67, 45.06, 20.268, 43.3), "WPN": (8.44, 0.00, 13.816, 100.0)},
    "game": {"VIN": (100.00, 276.30, 42.19, 0.0), "GPPN": (100.00, 276.30, 65.877, 0.0), "Online LSTM": (0.00, 217.10, 16.380, 8.3),
             "CAE-LSTM": (3.05, 199.60, 27.330, 5.3), "Bagging LSTM": (0.41, 155.89, 123.901, 20.6), "WPN": (10.55, 0.00, 110.307, 100.0)},
}
_PAPER_IV = {
    "28x28x28": {"A*": (100.0, 20.69, 0.00, 0.475, 0.28), "Wavefront": (100.0, 21.27, 0.51, 6.118, 0.11),
                 "Dijkstra": (100.0, 20.69, 0.00, 8.453, 0.13), "SPRM": (100.0, 36.87, 16.18, 0.248, 0.37),
                 "RRT-Connect": (99.7, 38.22, 17.56, 0.097, 0.41)},
}
#: ``{table: (column metrics in order, {map set: {paper planner name: values}})}``.
PAPER = {
    "II": (("path_deviation", "distance_left", "time", "success"), _PAPER_II),
    "III": (("path_deviation", "distance_left", "time", "success"), _PAPER_III),
    "IV": (("success", "path_length", "path_deviation", "time", "smoothness"), _PAPER_IV),
}

#: The MovingAI video-game maps 800 cells wide or more (the shared data's 800-1200 category).
GAME_MAPS = (
    "dao/lak400d.map", "dao/lak405d.map", "dao/orz700d.map", "dao/orz701d.map", "dao/orz800d.map", "dao/ost100d.map",
    "sc1/Aurora.map", "sc1/Cauldron.map", "sc1/Expedition.map", "sc1/Nightshade.map", "sc1/Octopus.map",
    "sc1/SpringThaw.map", "sc1/TheFrozenSea.map",
)


@dataclasses.dataclass(frozen=True)
class MapSet:
    """One map set of a table: generated families or MovingAI files with scenario pairs.

    ``n`` counts maps per family (generated) or maps (files); ``pairs`` start/goal pairs per
    map file; ``chunk_size`` problems per planner call.
    """

    name: str
    label: str  # as the tables print it
    shape: tuple = ()  # generated maps
    families: tuple = ("uniform", "block", "house")  # of generated maps
    files: tuple = ()  # map files under the data folder
    n: int = 0
    pairs: int = 0
    chunk_size: Optional[int] = None


FULL_SETS = {
    "64x64": MapSet("64x64", "PathBench 64x64 (uniform, block, house)", shape=(64, 64), n=1000, chunk_size=1000),
    "city": MapSet("city", "City 512x512 (MovingAI street)", files=("movingai/street",), n=30, pairs=10, chunk_size=100),
    "game": MapSet("game", "Video game 800-1260 wide (MovingAI dao, sc1)", files=tuple(f"movingai/games/{g}" for g in GAME_MAPS),
                   n=len(GAME_MAPS), pairs=10, chunk_size=65),
    "28x28x28": MapSet("28x28x28", "PathBench 28x28x28 (uniform, block, house)", shape=(28, 28, 28), n=1000, chunk_size=1000),
}
# --quick: the same pipeline on a few problems (generated sets of one family: each generator
# compiles once per shape)
QUICK_SETS = {
    "64x64": dataclasses.replace(FULL_SETS["64x64"], label="PathBench 64x64 (quick: block)", families=("block",), n=4,
                                 chunk_size=2),
    "city": dataclasses.replace(FULL_SETS["city"], files=("movingai/street/Boston_0_512.map",), n=1, pairs=2, chunk_size=None),
    "game": dataclasses.replace(FULL_SETS["game"], label="Video game (quick: bg512/AR0011SR, 512x512)",
                                files=("movingai/games/bg512/AR0011SR.map",), n=1, pairs=2, chunk_size=None),
    "28x28x28": dataclasses.replace(FULL_SETS["28x28x28"], shape=(12, 12, 12), families=("block",), n=4, chunk_size=None,
                                    label="PathBench 3D (quick: block, 12x12x12)"),
}
SETS_OF = {"II": ("64x64", "city", "game"), "III": ("64x64", "city", "game"), "IV": ("28x28x28",)}
# --quick runs Table III on its 64x64 set only: a learned planner's forward pass over a 512x512
# map takes seconds to tens of seconds on a CPU (GPPN: 160 recurrent steps over every cell)
QUICK_SETS_OF = {"II": ("64x64", "city"), "III": ("64x64",), "IV": ("28x28x28",)}
# --quick runs one planner of each kind (compiled grid search, exact distance field, batched JAX
# sampling, OMPL) and plots two metrics: most of a small run's time is compiling
QUICK_PLANNERS = {"II": ("astar", "dijkstra", "sprm", "rrt_connect"), "IV": ("astar", "dijkstra", "rrt_connect")}
#: --quick's Table III: one planner of each kind (dense network, sequence network, waypoints)
QUICK_LEARNED = ("vin", "gppn", "online_lstm", "wpn")
QUICK_PLOTS = ("success", "path_deviation")
OMPL_TIME_LIMIT_NOTE = "the adapter's default (mode first, per-planner collision-check budget, time_limit 10 s)"

# per-problem columns kept in the committed table_<T>_<set>.csv.gz
_ROW_COLUMNS = ("planner", "problem", "family", "map_name", "seed", "success", "path_length", "distance_left", "time",
                "path_deviation", "search_space", "max_memory", "obstacle_clearance", "smoothness", "optimal", "expansions",
                "batch_time_s", "batch_size", "compile_s", "chunk", "time_kind", "memory_kind", "movement")
_TIME_COLUMNS = ("time", "batch_time_s", "compile_s", "load_s", "amortised_time_s", "max_memory", "memory_batch_mb")


def table_planners(table: str, quick: bool = False) -> tuple:
    """``(planner ids, {skipped id: why})`` of a table (``quick``: its --quick subset); Table III
    asks the registry for the learned 2D planners with shipped weights (``--quick``: those of
    :data:`QUICK_LEARNED`)."""
    from pbjax import planners as registry

    if quick and table in QUICK_PLANNERS:
        return QUICK_PLANNERS[table], {}
    if table == "II":
        return CLASSICAL_2D, {}
    if table == "IV":
        return CLASSICAL_3D, {}
    if table != "III":
        raise ValueError(f"table: expected II, III or IV, got {table!r}")
    ids, skipped = [], {}
    for name in registry.names(family="learned"):
        if 2 not in registry.info(name).dims:
            skipped[name] = "plans no 2D maps"
            continue
        try:
            registry.make(name)
        except FileNotFoundError as e:  # registered, but no trained weights ship
            skipped[name] = f"no shipped weights ({e})"
            continue
        if quick and name not in QUICK_LEARNED:
            skipped[name] = "left out of --quick"
            continue
        ids.append(name)
    return tuple(ids), skipped


def load_set(ms: MapSet, seed: int, data: Path):
    """``(problems, settings)`` of a map set: generated with ``key(seed)`` folded with the set's
    dimension (the 2D tables share their 64x64 maps), or read from ``data``."""
    import jax

    from pbjax import eval as ev
    from pbjax.maps import select

    if ms.shape:
        key = jax.random.fold_in(jax.random.key(seed), len(ms.shape))
        problems, settings, _ = ev.generate_families(ms.families, key, ms.n, shape=ms.shape)
        return problems, {**settings, "seed": seed}
    files = select.map_files([data / f for f in ms.files], argname="data")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "skipped N scenario problems with a blocked start": recorded in info
        problems, info = select.load_selected(files, n=ms.n, pairs=ms.pairs, seed=seed)
    return problems, {"maps": list(ms.files), "n": ms.n, "pairs": ms.pairs, "seed": seed, "selection": info}


def make_planners(ids, options: dict) -> dict:
    """``{id: planner}`` built with ``options[id]``."""
    from pbjax import planners as registry

    return {name: registry.make(name, **options.get(name, {})) for name in ids}


def _loadavg() -> list:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - not on Linux
        return []


def run_set(table: str, ms: MapSet, planners: dict, seed: int, out: Path, data: Path, quiet: bool, options: Optional[dict] = None) -> tuple:
    """Benchmarks one map set: ``(results DataFrame, record)``; resumes from ``out/runs``.

    Planner ``options`` (given ones only) go into the run's settings, so a folder computed with
    other options is refused rather than mixed."""
    import jax

    from pbjax import eval as ev

    t0 = time.perf_counter()
    problems, settings = load_set(ms, seed, data)
    if options:
        settings["planner_options"] = options
    jax.block_until_ready(problems.maps)
    load_s = time.perf_counter() - t0
    run_dir = out / "runs" / f"table_{table}_{ms.name}"
    before = {p.name for p in run_dir.glob("chunks/*.csv")}
    load_before = _loadavg()
    t1, cpu1 = time.perf_counter(), time.process_time()
    df = ev.benchmark(planners, problems, key=seed, out=run_dir, chunk_size=ms.chunk_size,
                      progress=not quiet and sys.stderr.isatty(), generator=settings, load_time=load_s)
    wall, cpu = time.perf_counter() - t1, time.process_time() - cpu1
    after = {p.name for p in run_dir.glob("chunks/*.csv")}
    if before and before >= after:  # every chunk came from an earlier run: keep that run's timing
        old = _earlier_record(run_dir, out / f"table_{table}.provenance.json", ms.name)
        if old is not None:
            return df, old
    record = {
        "map_set": ms.name,
        "label": ms.label,
        "problems": int(problems.batch_size),
        "maps": int(problems.num_maps),
        "shape": list(problems.shape),
        "chunk_size": ms.chunk_size,
        "planners": list(planners),
        "load_s": round(load_s, 3),
        "benchmark_wall_s": round(wall, 3),
        "benchmark_cpu_s": round(cpu, 3),  # this process only (OMPL solves run in worker processes)
        "chunks_reused": len(before & after),
        "compile_s": round(float(df.drop_duplicates(["planner", "chunk"])["compile_s"].sum()), 3),
        "planner_wall_s": {p: round(float(g.drop_duplicates("chunk")["batch_time_s"].sum()), 3) for p, g in df.groupby("planner", sort=False)},
        "loadavg_before": load_before,
        "loadavg_after": _loadavg(),
        "benchmark_provenance": json.loads((run_dir / "results.provenance.json").read_text()),
    }
    from pbjax.eval.provenance import write_json

    write_json(run_dir / "timing.json", record)
    if not quiet:
        print(f"table {table}, {ms.name}: {problems.batch_size} problems x {len(planners)} planners in {wall:.1f} s "
              f"(maps ready in {load_s:.1f} s; load average {load_before})", flush=True)
    return df, record


def _earlier_record(run_dir: Path, table_provenance: Path, set_name: str) -> Optional[dict]:
    """The record (wall times, load) of the run that computed ``run_dir``'s chunks: its
    ``timing.json``, else the map set's entry in the table's provenance file."""
    for path in (run_dir / "timing.json", table_provenance):
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if path.name != "timing.json":
            rec = next((r for r in rec.get("map_sets", []) if r.get("map_set") == set_name), None)
        if isinstance(rec, dict) and rec.get("map_set") == set_name:
            return rec
    return None


def _paper_rows(table: str, set_name: str) -> dict:
    """``{planner id: {metric: paper value}}`` of a table's map set."""
    metrics, rows = PAPER[table]
    return {PAPER_NAMES[p]: dict(zip(metrics, vals)) for p, vals in rows.get(set_name, {}).items()}


def compare_table(table: str, frames: dict, *, labels: dict, n_boot: int = 1000, seed: int = 0) -> pd.DataFrame:
    """Our summary (mean and 95 % bootstrap interval, :func:`pbjax.eval.summary_table`) beside
    the paper's value per column, indexed by ``(map set, planner)``.

    ``frames``: ``{map set name: results DataFrame}``; ``labels``: map set name -> printed label,
    for every map set to show (a set without a frame gets the paper's rows only).
    Paper rows of planners we did not run get our columns empty (NaN) and ``runs`` 0. A paper
    column is ``"<label> (paper)"`` with lo = hi = its value (so the formatters print the value
    alone).
    """
    from pbjax.eval import summary_table
    from pbjax.eval.tables import TABLES

    spec = TABLES[table]
    parts, order = [], []
    for set_name in labels:
        df = frames.get(set_name)
        if df is None:  # not run: the paper's rows alone
            ours = pd.DataFrame({"runs": pd.Series(dtype=float)})
            ours.index.name = "planner"
            ours.attrs["labels"] = []
        else:
            ours = summary_table(df, table, by=["planner"], n_boot=n_boot, seed=seed)
        ours_labels = ours.attrs["labels"]
        paper = _paper_rows(table, set_name)
        planners = list(ours.index) + [p for p in paper if p not in ours.index]
        ours = ours.reindex(planners)
        ours["runs"] = ours["runs"].fillna(0).astype(int)
        cols = []
        for label, metric, _, _ in spec:
            mine = [lab for lab in ours_labels if lab == label or lab.startswith(label[:-1] + ",")]
            cols += mine
            plab = f"{label} (paper)"
            vals = [paper.get(p, {}).get(metric, np.nan) for p in planners]
            ours[plab] = ours[f"{plab} lo"] = ours[f"{plab} hi"] = vals
            cols.append(plab)
        ours.index = pd.MultiIndex.from_tuples([(labels[set_name], p) for p in planners], names=["maps", "planner"])
        parts.append(ours)
        order += [c for c in cols if c not in order]
    out = pd.concat(parts)
    out.attrs["labels"] = order
    return out


def _markdown(table: str, comparison: pd.DataFrame, records: list, skipped: dict, options: dict, quick: bool, extra_md: str) -> str:
    from pbjax.eval import to_markdown

    lines = [f"# Table {table}{' (--quick subset)' if quick else ''}: pbjax beside the PathBench paper", "",
             "Ours: mean [95 % bootstrap interval] (the value alone where it does not vary); (paper): the paper's figure.", ""]
    lines.append(to_markdown(comparison))
    lines.append("Wall times (this run, including compilation; load average = 1/5/15-minute `uptime` figures):\n")
    for r in records:
        lines.append(f"- {r['label']}: {r['problems']} problems on {r['maps']} maps, {len(r['planners'])} planners: "
                     f"{r['benchmark_wall_s']:.1f} s (compile {r['compile_s']:.1f} s, maps ready in {r['load_s']:.1f} s; "
                     f"load average {r['loadavg_before']} before, {r['loadavg_after']} after"
                     + (f"; {r['chunks_reused']} chunk files reused from an interrupted run" if r.get("chunks_reused") else "")
                     + "); per planner (planning calls): "
                     + ", ".join(f"{p} {s:.1f} s" for p, s in r["planner_wall_s"].items()))
    if skipped:
        lines.append("\nRegistered but not run: " + "; ".join(f"`{k}` ({v})" for k, v in skipped.items()))
    lines.append("\nOMPL planners: " + (json.dumps(options) if options else OMPL_TIME_LIMIT_NOTE))
    if extra_md:
        lines += ["", extra_md]
    return "\n".join(lines) + "\n"


def write_table(table: str, frames: dict, records: list, skipped: dict, options: dict, out: Path, *, quick: bool,
                plots: bool = True, argv=None) -> list:
    """Writes ``table_<T>.{csv,md,tex}``, the per-problem rows, the figures and the provenance."""
    from pbjax import eval as ev

    # before anything is written: its git status is the checkout's, not that of the table files it rewrites
    prov = ev.provenance(seeds={"seed": records[0]["benchmark_provenance"]["seeds"]["seed"]} if records else None,
                         extra={"table": table, "quick": quick, "command": " ".join(argv or sys.argv), "map_sets": records,
                                "planner_options": options, "skipped_planners": skipped})
    labels = {r["map_set"]: r["label"] for r in records}
    labels.update({s: f"{FULL_SETS[s].label} (not run)" for s in SETS_OF[table] if s not in labels and not quick})
    labels = {s: labels[s] for s in SETS_OF[table] if s in labels}
    comparison = compare_table(table, frames, labels=labels)
    written = []
    csv_path = out / f"table_{table}.csv"
    comparison.reset_index().to_csv(csv_path, index=False, float_format="%.6g")
    extra = ""
    if "64x64" in frames or "28x28x28" in frames:
        name = "64x64" if "64x64" in frames else "28x28x28"
        per = ev.summary_table(frames[name], table, by=["family", "planner"])
        extra = f"Per family ({labels[name]}):\n\n" + ev.to_markdown(per)
    md = _markdown(table, comparison, records, skipped, options, quick, extra)
    (out / f"table_{table}.md").write_text(md)
    tex = ev.to_latex(comparison, caption=f"Table {table}: pbjax (mean, 95% bootstrap interval) beside the PathBench paper",
                      label=f"tab:pbjax_{table}")
    (out / f"table_{table}.tex").write_text(tex)
    written += [csv_path, out / f"table_{table}.md", out / f"table_{table}.tex"]
    for set_name, df in frames.items():
        rows = out / f"table_{table}_{set_name}.csv.gz"
        with gzip.GzipFile(rows, "wb", mtime=0) as f:  # mtime 0: the same rows give the same bytes
            f.write(df[[c for c in _ROW_COLUMNS if c in df.columns]].to_csv(index=False, float_format="%.6g").encode())
        written.append(rows)
        if plots:
            written += ev.plot_metrics(df, out / "figures" / f"table_{table}_{set_name}", formats=("png",), dpi=90,
                                       metrics=QUICK_PLOTS if quick else None)
    from pbjax.eval.provenance import write_json

    written.append(write_json(out / f"table_{table}.provenance.json", prov))
    return written


def _parse(argv):
    from pbjax.cliargs import parse_option

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--table", required=True, choices=("II", "III", "IV", "all"), help="which table (all: II, III and IV)")
    p.add_argument("--quick", action="store_true",
                   help="a small subset (for tests): a few problems of the 64x64 / 3D and city sets, one planner of each kind")
    p.add_argument("--out", default=None, help="output folder (default experiments/results/, with --quick experiments/runs/quick/)")
    p.add_argument("--data", default=None, help="the shared data folder (default $PBJAX_DATA or ../shared/data)")
    p.add_argument("--seed", type=int, default=0, help="seed (>= 0) of maps, scenario pairs and planners (default 0)")
    p.add_argument("--sets", default=None, help="comma-separated map sets of the table to run (default all of them)")
    p.add_argument("--time-limit", type=float, default=None,
                   help="time_limit in seconds for every OMPL planner of the table (default: the adapter's 10 s)")
    p.add_argument("--option", action="append", type=parse_option, default=[], metavar="PLANNER.KEY=VALUE",
                   help="a planner parameter for pbjax.planners.make (repeatable), e.g. rrt_star.mode=full")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p, p.parse_args(argv)


def main(argv=None) -> int:
    from pbjax import planners as registry
    from pbjax.cliargs import planner_options
    from pbjax.data import data_dir

    parser, args = _parse(argv)
    if args.seed < 0:
        parser.error(f"--seed: must be >= 0, got {args.seed}")
    if args.time_limit is not None and not (args.time_limit > 0 and np.isfinite(args.time_limit)):
        parser.error(f"--time-limit: must be a positive number of seconds, got {args.time_limit}")
    tables = ("II", "III", "IV") if args.table == "all" else (args.table,)
    sets_def = QUICK_SETS if args.quick else FULL_SETS
    out = Path(args.out) if args.out else (ROOT / "experiments" / "runs" / "quick" if args.quick else DEFAULT_OUT)
    if out.exists() and not out.is_dir():
        parser.error(f"--out: {str(out)!r} is a file, not a folder")
    data = Path(args.data) if args.data else data_dir(required=True)
    if not data.is_dir():
        parser.error(f"--data: {str(data)!r} is not a folder")
    plans = []
    for t in tables:
        ids, skipped = table_planners(t, args.quick)
        if not ids:
            parser.error(f"--table {t}: no planner to run ({skipped})")
        default = (QUICK_SETS_OF if args.quick else SETS_OF)[t]
        wanted = default if args.sets is None else tuple(s.strip() for s in args.sets.split(",") if s.strip())
        bad = [s for s in wanted if s not in SETS_OF[t]]
        if bad or not wanted:
            parser.error(f"--sets: table {t} has map sets {', '.join(SETS_OF[t])}, got {args.sets!r}")
        try:
            options = planner_options(ids, args.option)
        except SystemExit as e:
            parser.error(str(e))
        if args.time_limit is not None:
            for name in ids:
                if registry.info(name).backend == "ompl":
                    options.setdefault(name, {}).setdefault("time_limit", args.time_limit)
        try:
            planners = make_planners(ids, options)
        except (TypeError, ValueError, KeyError) as e:
            parser.error(f"--option: {e.args[0] if e.args else e}")
        plans.append((t, wanted, planners, skipped, options))
    out.mkdir(parents=True, exist_ok=True)
    for t, wanted, planners, skipped, options in plans:
        frames, records = {}, []
        for s in wanted:
            try:
                df, rec = run_set(t, sets_def[s], planners, args.seed, out, data, args.quiet, options)
            except ValueError as e:  # the run folder holds another run's results
                if "different run" not in str(e):
                    raise
                parser.error(f"--out: {e}")
            frames[s] = df
            records.append(rec)
        written = write_table(t, frames, records, skipped, options, out, quick=args.quick, plots=not args.no_plots,
                              argv=["experiments/paper_tables.py"] + list(sys.argv[1:] if argv is None else argv))
        if not args.quiet:
            print((out / f"table_{t}.md").read_text())
            print(f"wrote {len(written)} files under {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
