"""Export of results to OMPL's benchmark log format.

The written file is read by OMPL's ``ompl_benchmark_statistics.py`` (``ompl.tools.readBenchmarkLog``)
into the SQLite database that Planner Arena loads. Layout (one experiment per file)::

    pbjax version 0.1.0
    Experiment <name>
    <k> experiment properties
    <name> <TYPE> = <value>
    Running on <hostname>
    Starting at <date>
    <<<|
    <setup text>
    |>>>
    <<<|
    <cpu info>
    |>>>
    <seed> is the random seed
    <t> seconds per run
    <m> MB per run
    <n> runs per planner
    <total> seconds spent to collect the data
    0 enum types
    <p> planners
    <planner name>
    0 common properties
    <q> properties for each run
    <property name> <TYPE>
    <r> runs
    v1; v2; ...; vq;
    .

OMPL's run fields map to pbjax metrics: time, memory (max memory), solved (a path was
returned), approximate solution (returned but not a success), solution difference (distance
left), solution length, smoothness (mean turning angle, degrees; OMPL's own smoothness
is a different formula), clearance, segments, correct solution (pbjax success), graph states
(expansions); pbjax adds path deviation, search space, problem, trial, family and map id.
"""

from __future__ import annotations

import json
import math
import re
import socket
from pathlib import Path
from typing import Optional

import numpy as np
import pandas as pd

from pbjax.eval.provenance import provenance as make_provenance
from pbjax.fileio import atomic_write_text

__all__ = ["RUN_PROPERTIES", "to_ompl_log"]

#: (OMPL property name, type, function of a results row)
RUN_PROPERTIES = (
    ("time", "REAL", lambda r: r["time"]),
    ("memory", "REAL", lambda r: r["max_memory"]),
    ("solved", "BOOLEAN", lambda r: r["path_waypoints"] > 0),
    ("approximate solution", "BOOLEAN", lambda r: r["path_waypoints"] > 0 and not r["success"]),
    ("solution difference", "REAL", lambda r: r["distance_left"]),
    ("solution length", "REAL", lambda r: r["path_length"]),
    ("solution smoothness", "REAL", lambda r: r["smoothness"]),
    ("solution clearance", "REAL", lambda r: r["obstacle_clearance"]),
    ("solution segments", "INTEGER", lambda r: max(int(r["path_waypoints"]) - 1, 0)),
    ("correct solution", "BOOLEAN", lambda r: r["success"]),
    ("graph states", "INTEGER", lambda r: r["expansions"]),
    ("path deviation", "REAL", lambda r: r["path_deviation"]),
    ("search space", "REAL", lambda r: r["search_space"]),
    ("optimal length", "REAL", lambda r: r["optimal"]),
    ("problem", "INTEGER", lambda r: r["problem"]),
    ("trial", "INTEGER", lambda r: r["trial"]),
    ("map id", "INTEGER", lambda r: r["map_id"]),
    ("family", "STRING", lambda r: r["family"]),
)


def _value(v, typ: str) -> str:
    if typ == "BOOLEAN":
        return "1" if bool(v) else "0"
    if typ == "STRING":
        s = re.sub(r"[;\s]+", "_", str(v))
        return s or "-"
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "nan"
    if typ == "INTEGER":
        return str(int(v))
    return repr(float(v))


def _token(s: str) -> str:
    return re.sub(r"\s+", "_", str(s).strip()) or "pbjax"


def to_ompl_log(
    df: pd.DataFrame,
    path,
    *,
    experiment: str = "pbjax",
    provenance: Optional[dict] = None,
    time_limit: float = 0.0,
    memory_limit: float = 0.0,
) -> Path:
    """Writes ``df`` (results of :func:`pbjax.eval.benchmark`) as an OMPL benchmark log.

    Args:
      df: the long-format results.
      path: the ``.log`` file to write.
      experiment: experiment name (spaces become underscores; OMPL reads one token).
      provenance: the run's provenance record (default: a fresh one); it is stored in the
        log's setup block, its seed and host in the preamble.
      time_limit, memory_limit: the limits to record (0 = none).

    Returns:
      The path written.
    """
    prov = provenance or make_provenance()
    import pbjax

    seeds = prov.get("seeds")
    seed = seeds.get("seed", 0) if isinstance(seeds, dict) else (seeds if seeds is not None else 0)
    host = (prov.get("host") or {}).get("hostname") or socket.gethostname()
    cpu = (prov.get("host") or {}).get("cpu", "")
    planners = list(dict.fromkeys(df["planner"]))
    runs_per = int(df.groupby("planner").size().max()) if len(df) else 0
    total = float(np.nansum(df.drop_duplicates(["planner", "trial", "chunk"])["batch_time_s"])) if len(df) else 0.0
    props = {"problems": ("INTEGER", df["problem"].nunique()), "trials": ("INTEGER", df["trial"].nunique())}
    lines = [
        f"pbjax version {pbjax.__version__}",
        f"Experiment {_token(experiment)}",
        f"{len(props)} experiment properties",
    ]
    lines += [f"{k} {t} = {v}" for k, (t, v) in props.items()]
    lines += [
        f"Running on {_token(host)}",
        f"Starting at {prov.get('date', '')}",
        "<<<|",
        json.dumps(prov, sort_keys=True, default=str),
        "|>>>",
        "<<<|",
        str(cpu),
        "|>>>",
        f"{int(seed)} is the random seed",
        f"{float(time_limit)!r} seconds per run",
        f"{float(memory_limit)!r} MB per run",
        f"{runs_per} runs per planner",
        f"{total!r} seconds spent to collect the data",
        "0 enum types",
        f"{len(planners)} planners",
    ]
    for name in planners:
        sub = df[df["planner"] == name]
        lines += [_token(name), "0 common properties", f"{len(RUN_PROPERTIES)} properties for each run"]
        lines += [f"{prop} {typ}" for prop, typ, _ in RUN_PROPERTIES]
        lines.append(f"{len(sub)} runs")
        for _, row in sub.iterrows():
            lines.append("".join(_value(fn(row), typ) + "; " for _, typ, fn in RUN_PROPERTIES))
        lines.append(".")
    return atomic_write_text(path, "\n".join(lines) + "\n")
