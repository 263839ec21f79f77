"""The batched benchmark runner: every planner on every problem, one long-format DataFrame.

``benchmark(planners, problems, key=..., trials=..., out=...)``

- splits the batch into fixed-size chunks (the last one padded by repeating its final problem,
  so each planner compiles once per shape) and shards every chunk over all JAX devices with a
  1-D device mesh over the batch axis; a chunk of a batch that shares its maps
  (``Problems.map_index``) holds only the maps its problems use (replicated on every device),
  so its memory is about chunk x map, not batch x map;
- compiles each JAX planner ahead of time (``jit(...).lower(...).compile()``) so compile time is
  measured apart from planning time, and reads the peak memory from the compiled executable's
  memory analysis (arguments + outputs + temporaries);
- times the planning call after ``block_until_ready``;
- computes the nine metrics (:func:`pbjax.eval.metrics`) with the distance transform shared by
  all planners of a chunk and the optimum by all planners judged under the same movement model;
  each planner is judged under its own model (``pbjax.planners.registry.movement_of``) unless
  ``movement`` overrides it, and the rows say which (``movement``, ``planner_movement``);
- with ``out``, writes one CSV per (planner, trial, chunk) atomically (temp file +
  ``os.replace``) and skips finished ones when started again, so an interrupted run resumes
  without losing or duplicating rows; at the end it writes ``results.csv`` with
  ``results.provenance.json`` beside it.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import sys
import warnings
import weakref
from pathlib import Path
from typing import Any, Mapping, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from pbjax.eval.metrics import METRICS, clearance_field, metrics, optimal_lengths
from pbjax.eval.provenance import provenance, write_json
from pbjax.fileio import atomic_write_text
from pbjax.moves import MovementModel, as_movement
from pbjax.progress import Progress
from pbjax.timing import timed
from pbjax.types import Problems, validate_problems, validate_result

__all__ = ["benchmark", "resolve_planners", "Progress", "RESULT_COLUMNS"]

# columns added after the first results format; chunk files without them are still read
_ADDED_COLUMNS = ("path_cost", "movement", "planner_movement")

#: Columns of every results DataFrame, in order (metric columns as in DESIGN.md §5).
RESULT_COLUMNS = (
    ("planner", "trial", "problem", "family", "map_id", "map_name", "seed")
    + METRICS
    + ("optimal", "expansions", "path_waypoints", "batch_time_s", "batch_size", "compile_s", "load_s", "memory_batch_mb", "chunk")
    + _ADDED_COLUMNS
)

_MB = 1024.0 * 1024.0


# --------------------------------------------------------------------------------------------
# planners and keys


def resolve_planners(planners) -> list:
    """``[(label, planner)]`` from names, planner objects, ``(label, planner)`` pairs or a dict."""
    from pbjax import planners as registry

    if isinstance(planners, str):
        planners = [p for p in planners.split(",") if p]
    items = planners.items() if isinstance(planners, Mapping) else planners
    out = []
    for item in items:
        if isinstance(item, tuple):
            label, p = item
        elif isinstance(item, str):
            label, p = item, None
        else:
            label, p = getattr(item, "name", type(item).__name__), item
        if p is None or isinstance(p, str):
            p = registry.make(p or label)
        if not hasattr(p, "plan"):
            raise TypeError(f"planners: {label!r} has no plan(key, problems) method")
        out.append((str(label), p))
    labels = [lab for lab, _ in out]
    if len(set(labels)) != len(labels):
        raise ValueError(f"planners: labels must be unique, got {labels} (pass a dict to name them)")
    if not out:
        raise ValueError("planners: nothing to run")
    return out


def _key_and_seed(key) -> tuple:
    if isinstance(key, (int, np.integer)):
        return jax.random.key(int(key)), int(key)
    if not isinstance(key, jax.Array):
        raise TypeError(f"key: expected a jax PRNG key or an int seed, got {type(key).__name__}")
    data = np.asarray(jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) else key)
    seed = int(data.ravel()[-1]) if data.size else 0
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return key, seed
    return jax.random.wrap_key_data(key), seed


def _is_jax_planner(label: str, planner) -> bool:
    from pbjax.planners import registry

    name = getattr(planner, "name", label)
    try:
        return registry.info(name).backend == "jax"
    except KeyError:
        return getattr(planner, "backend", "jax") == "jax"


# --------------------------------------------------------------------------------------------
# placement and compilation


def _mesh() -> Optional[Mesh]:
    devices = jax.devices()
    return Mesh(np.asarray(devices), ("batch",)) if len(devices) > 1 else None


def _place(problems: Problems, mesh: Optional[Mesh]) -> Problems:
    """Puts a chunk on the devices, its per-problem arrays sharded over the batch; a shared map
    table (``map_index`` set) is replicated on every device instead."""
    if mesh is None:
        return jax.device_put(problems)
    sharding = NamedSharding(mesh, PartitionSpec("batch"))
    placed = jax.tree_util.tree_map(lambda a: jax.device_put(a, sharding), problems.replace(maps=None))
    if problems.map_index is None:
        return placed.replace(maps=jax.device_put(problems.maps, sharding))
    return placed.replace(maps=jax.device_put(problems.maps, NamedSharding(mesh, PartitionSpec())))


def _pad_batch(problems: Problems, size: int, n_maps: Optional[int] = None) -> Problems:
    """Pads a batch to ``size`` problems by repeating its last problem (rows dropped later), and
    a shared map table to ``n_maps`` rows by repeating its first (no problem reads those), so
    every chunk has one layout and each planner compiles once."""
    b = problems.batch_size
    if b != size:
        problems = problems[np.minimum(np.arange(size), b - 1)]
    if n_maps is not None and problems.num_maps < n_maps:
        extra = jnp.repeat(problems.maps[:1], n_maps - problems.num_maps, axis=0)
        problems = problems.replace(maps=jnp.concatenate([problems.maps, extra]))
    return problems


def _chunk_maps(problems: Problems, size: int, n_chunks: int) -> Optional[int]:
    """The most distinct maps a chunk of a shared batch uses (None: one map per problem)."""
    if problems.map_index is None:
        return None
    index = np.asarray(problems.map_index)
    return max(np.unique(index[c * size : (c + 1) * size]).size for c in range(n_chunks))


class _Compiled:
    """An ahead-of-time compiled ``planner.plan`` for one input layout."""

    def __init__(self, planner, key, problems):
        fn = jax.jit(lambda k, p: planner.plan(k, p))
        self.executable, self.compile_s = timed(lambda: fn.lower(key, problems).compile())
        self.memory_mb = _memory_mb(self.executable)

    def __call__(self, key, problems):
        return self.executable(key, problems)


def _memory_mb(executable) -> float:
    """Arguments + outputs + temporaries (less aliased buffers) of a compiled executable, in MB."""
    try:
        m = executable.memory_analysis()
    except Exception:  # noqa: BLE001 - not every backend implements it
        return float("nan")
    if m is None:
        return float("nan")
    total = m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes - m.alias_size_in_bytes
    return total / _MB


def _layout_key(tree) -> tuple:
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return (treedef, tuple((tuple(x.shape), str(x.dtype), str(getattr(x, "sharding", ""))) for x in leaves))


# Compiled executables per planner object and input layout, so that calling ``benchmark``
# again with the same planner objects does not recompile. Keyed by id with a weak reference
# (planners may be unhashable frozen dataclasses); an entry goes when its planner is collected.
_COMPILED: dict = {}


def _cache_for(planner) -> dict:
    pid = id(planner)
    entry = _COMPILED.get(pid)
    if entry is not None and entry[0]() is planner:
        return entry[1]
    try:
        ref = weakref.ref(planner)
    except TypeError:  # not weak-referenceable: cache for this call only
        return {}
    cache: dict = {}
    _COMPILED[pid] = (ref, cache)
    weakref.finalize(planner, _COMPILED.pop, pid, None)
    return cache


class _Runner:
    """Runs one planner: AOT-compiled for JAX planners (cached per layout), eager otherwise.

    ``own`` is the planner's movement model and ``judge`` the one its metrics use, both
    resolved for ``nd`` dimensions.
    """

    def __init__(self, label: str, planner, nd: int, movement: Optional[MovementModel]):
        from pbjax.planners.registry import movement_of

        self.label, self.planner = label, planner
        self.own = movement_of(planner).resolve(nd)
        self.judge = self.own if movement is None else movement.resolve(nd)
        self.jax = _is_jax_planner(label, planner)
        self._cache = _cache_for(planner)

    def __call__(self, key, problems) -> tuple:
        """Returns ``(result, seconds, compile_s, memory_mb_per_batch, time_s[B], memory_mb[B])``.

        JAX planners: time = batch time / B and memory = the executable's memory / B. Host-side
        planners (OMPL) may report ``extras["time"]`` and ``extras["rss_growth_mb"]`` (peak
        resident growth of the worker) per problem; those are used instead, and the batch
        memory is their maximum.
        """
        compile_s, mem = 0.0, float("nan")
        call = None
        if self.jax:
            lk = _layout_key((key, problems))
            if lk not in self._cache:
                try:
                    self._cache[lk] = _Compiled(self.planner, key, problems)
                    compile_s = self._cache[lk].compile_s
                except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError, jax.errors.TracerBoolConversionError):
                    self.jax = False  # a host-side planner that was not declared as such
            if self.jax:
                call = self._cache[lk]
                mem = call.memory_mb
        result, seconds = timed(call if call is not None else self.planner.plan, key, problems)
        b = result.batch_size
        per_time = np.full(b, seconds / b)
        per_mem = np.full(b, mem / b)
        extras = result.extras if isinstance(result.extras, dict) else {}
        if not self.jax:  # the Python side path reports its own per-problem figures
            for name in ("rss_growth_mb", "peak_memory_mb"):
                if name in extras:
                    per_mem = np.asarray(extras[name], np.float64).reshape(b)
                    mem = float(np.nanmax(per_mem)) if b else float("nan")
                    break
            if "time" in extras:
                per_time = np.asarray(extras["time"], np.float64).reshape(b)
        return result, seconds, compile_s, mem, per_time, per_mem


# --------------------------------------------------------------------------------------------
# rows, files, resume


def _safe(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", label)


def _chunk_path(out: Path, label: str, trial: int, chunk: int) -> Path:
    return out / "chunks" / f"{_safe(label)}__t{trial:03d}__c{chunk:05d}.csv"


def _names(problems: Problems, idx: np.ndarray, field: str) -> list:
    ids = np.asarray(getattr(problems, field))[idx]
    table = problems.families if field == "family_id" else problems.map_names
    if field == "family_id":
        return [table[i] if table else "" for i in ids]
    return [table[i] if table else f"map{i}" for i in ids]


def _rows(runner, trial, seed, chunk, lo, n_real, problems_chunk, result, m, seconds, compile_s, load_s, mem) -> pd.DataFrame:
    m = {k: np.asarray(v)[:n_real] for k, v in jax.device_get(m).items()}
    b = problems_chunk.batch_size
    idx = np.arange(n_real)
    cols: dict[str, Any] = {
        "planner": [runner.label] * n_real,
        "trial": np.full(n_real, trial, np.int64),
        "problem": lo + idx,
        "family": _names(problems_chunk, idx, "family_id"),
        "map_id": np.asarray(problems_chunk.map_id)[:n_real].astype(np.int64),
        "map_name": _names(problems_chunk, idx, "map_id"),
        "seed": np.full(n_real, seed, np.int64),
    }
    for name in METRICS + ("optimal",):
        cols[name] = m[name].astype(bool) if name == "success" else m[name].astype(np.float64)
    cols["expansions"] = np.asarray(result.expansions)[:n_real].astype(np.int64)
    cols["path_waypoints"] = np.asarray(result.path_len)[:n_real].astype(np.int64)
    cols["batch_time_s"] = np.full(n_real, seconds)
    cols["batch_size"] = np.full(n_real, b, np.int64)
    cols["compile_s"] = np.full(n_real, compile_s)
    cols["load_s"] = np.full(n_real, load_s)
    cols["memory_batch_mb"] = np.full(n_real, mem)
    cols["chunk"] = np.full(n_real, chunk, np.int64)
    cols["path_cost"] = m["path_cost"].astype(np.float64)
    cols["movement"] = [runner.judge.describe()] * n_real
    cols["planner_movement"] = [runner.own.describe()] * n_real
    return pd.DataFrame(cols, columns=list(RESULT_COLUMNS))


def _to_csv(df: pd.DataFrame) -> str:
    buf = io.StringIO()
    df.to_csv(buf, index=False, float_format="%.17g")
    return buf.getvalue()


def _read_csv(path) -> pd.DataFrame:
    text = {c: str for c in ("planner", "family", "map_name", "movement", "planner_movement")}
    df = pd.read_csv(path, keep_default_na=True, dtype=text)
    df["family"] = df["family"].fillna("")
    return df


def _fill_added(rows: str, runner) -> str:
    """Rows of a chunk file from before :data:`_ADDED_COLUMNS` with those columns appended:
    ``path_cost`` = ``path_length`` (those runs had Euclidean costs), ``movement`` and
    ``planner_movement`` = the runner's (the manifest check made sure the run judged under it).
    Every original field is kept as written."""
    at = RESULT_COLUMNS.index("path_length")
    buf = io.StringIO()
    tail = csv.writer(buf, lineterminator="")
    out = []
    for line in rows.splitlines():
        if not line:
            continue
        (fields,) = csv.reader([line])
        buf.seek(0)
        buf.truncate()
        tail.writerow([fields[at], runner.judge.describe(), runner.own.describe()])
        out.append(line + "," + buf.getvalue() + "\n")
    return "".join(out)


def _join_csv(units: list) -> str:
    """One CSV text from chunk files written by :func:`_to_csv`: the header of
    :data:`RESULT_COLUMNS`, then every file's rows as written (no parse and re-format:
    serialising is the slow part). ``units``: ``[(path, runner)]``; files of the format before
    :data:`_ADDED_COLUMNS` get those columns filled (:func:`_fill_added`)."""
    header = ",".join(RESULT_COLUMNS)
    old = ",".join(RESULT_COLUMNS[: -len(_ADDED_COLUMNS)])
    parts = []
    for path, runner in units:
        head, _, rows = path.read_text().partition("\n")
        if head == old:
            rows = _fill_added(rows, runner)
        elif head != header:
            raise ValueError(
                f"out: {path} has columns {head!r}, expected {header!r}; it holds results of another pbjax version "
                "(delete the folder or pick another)"
            )
        parts.append(rows)
    return header + "\n" + "".join(parts)


def _movement_config(runners) -> dict:
    """``{label: {"judged": model dict, "planner": model dict}}`` for the manifest."""
    return {r.label: {"judged": r.judge.to_dict(), "planner": r.own.to_dict()} for r in runners}


def _upgrade_config(old: dict, runners, nd: int) -> dict:
    """A manifest config of the first format (flat ``connectivity`` / ``corner_cutting``, every
    planner judged under them) in today's form; the planners' own models are the runners'."""
    if not isinstance(old, dict) or "movement" in old or "connectivity" not in old:
        return old
    old = dict(old)
    judged = MovementModel(connectivity=old.pop("connectivity"), corner_cutting=bool(old.pop("corner_cutting", False)))
    judged = judged.resolve(nd).to_dict()
    own = {r.label: r.own.to_dict() for r in runners}
    old["movement"] = {label: {"judged": judged, "planner": own.get(label)} for label in old.get("planners", [])}
    return old


def _manifest(out: Path, config: dict, runners, nd: int) -> None:
    path = out / "manifest.json"
    if path.exists():
        old = json.loads(path.read_text())
        if _upgrade_config(old.get("config"), runners, nd) != json.loads(json.dumps(config, default=str)):
            raise ValueError(
                f"out: {str(out)!r} holds results of a different run ({path} differs: "
                f"{old.get('config')} vs {config}); pick another folder or delete it"
            )
        return
    write_json(path, {"config": config, "provenance": provenance(seeds=config.get("seed"), generator=config.get("generator"))})


# --------------------------------------------------------------------------------------------
# the runner


def benchmark(
    planners,
    problems: Problems,
    *,
    key,
    trials: int = 1,
    out: Union[str, Path, None] = None,
    chunk_size: Optional[int] = None,
    movement: Optional[MovementModel] = None,
    progress: Optional[bool] = None,
    generator: Any = None,
    load_time: Optional[float] = None,
    shard: bool = True,
) -> pd.DataFrame:
    """Runs every planner on every problem ``trials`` times and evaluates the nine metrics.

    Args:
      planners: planner names (``"astar,dijkstra"`` or a list), planner objects, or a dict
        ``{label: planner or name}``.
      problems: the batch (``occupancy: bool[B, *S]``; True = blocked).
      key: a JAX PRNG key or an int seed. Trial ``t``, chunk ``c`` uses
        ``fold_in(fold_in(key, t), c)``.
      trials: runs per (planner, problem); deterministic planners repeat the same path.
      out: folder for incremental results (``chunks/*.csv``, ``manifest.json``, ``results.csv``,
        ``results.provenance.json``); started again with the same arguments, a run resumes.
      chunk_size: problems per planner call (default: the whole batch); the last chunk is
        padded to this size so every planner compiles once.
      movement: the :class:`pbjax.moves.MovementModel` (or its dict) every planner is judged
        under (DESIGN.md §3). Default: each planner under its own model
        (``pbjax.planners.registry.movement_of``, MovingAI for planners without one). A planner
        judged under another model than its own gets a warning.
      progress: show a progress bar (default: when stderr is a terminal).
      generator: map generator / loader settings, stored in the provenance.
      load_time: seconds spent generating or loading ``problems``, stored in the provenance.
      shard: shard each chunk over all JAX devices (a mesh over the batch axis).

    Returns:
      A long-format DataFrame, one row per planner x problem x trial, with the columns of
      :data:`RESULT_COLUMNS`: ``time`` is seconds per problem (batch time / batch size),
      ``batch_time_s`` the whole call, ``compile_s`` the compile time (0 when reused),
      ``load_s`` the time to place the chunk on the devices, ``max_memory`` MB per problem and
      ``memory_batch_mb`` per call; ``path_cost`` the cost the deviation compares
      (:func:`pbjax.eval.metrics`), ``movement`` the model the metrics used and
      ``planner_movement`` the planner's own (``MovementModel.describe()`` strings).
    """
    validate_problems(problems)
    judge = None if movement is None else as_movement(movement)
    runners = [_Runner(label, p, problems.ndim, judge) for label, p in resolve_planners(planners)]
    for r in runners:
        if r.judge != r.own:
            warnings.warn(
                f"benchmark: planner {r.label!r} follows {r.own.describe()} but is judged under {r.judge.describe()}",
                stacklevel=2,
            )
    if int(trials) < 1:
        raise ValueError(f"trials: must be at least 1, got {trials}")
    key, seed = _key_and_seed(key)
    b = problems.batch_size
    if b == 0:
        raise ValueError("problems: the batch is empty")
    mesh = _mesh() if shard else None
    ndev = 1 if mesh is None else mesh.size
    size = int(chunk_size or b)
    if size < 1:
        raise ValueError(f"chunk_size: must be at least 1, got {chunk_size}")
    size = int(math.ceil(min(size, b) / ndev) * ndev)  # every chunk divides over the devices
    n_chunks = int(math.ceil(b / size))
    n_maps = _chunk_maps(problems, size, n_chunks)  # rows of every chunk's map table
    out = Path(out) if out is not None else None
    config = {
        "planners": [r.label for r in runners],
        "n_problems": b,
        "shape": list(problems.shape),
        "chunk_size": size,
        "trials": int(trials),
        "seed": seed,
        "movement": _movement_config(runners),
        "generator": generator,
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        _manifest(out, config, runners, problems.ndim)
    units = [(c, r, t) for c in range(n_chunks) for r in runners for t in range(int(trials))]
    bar = Progress(len(units), enabled=sys.stderr.isatty() if progress is None else progress)
    frames: dict = {}
    for c in range(n_chunks):
        todo = [(r, t) for r in runners for t in range(int(trials)) if out is None or not _chunk_path(out, r.label, t, c).exists()]
        if not todo:
            bar.update(len(runners) * int(trials), f"chunk {c + 1}/{n_chunks} (done before)")
            continue
        lo, hi = c * size, min((c + 1) * size, b)
        chunk, load_s = timed(lambda: _place(_pad_batch(problems[lo:hi], size, n_maps), mesh))
        optimal = {}  # per judging model
        clear = clearance_field(chunk)
        if len(todo) < len(runners) * int(trials):
            bar.update(len(runners) * int(trials) - len(todo), f"chunk {c + 1}/{n_chunks} (partly done before)")
        for r, t in todo:
            k = jax.random.fold_in(jax.random.fold_in(key, t), c)
            result, seconds, compile_s, mem, per_time, per_mem = r(k, chunk)
            validate_result(result, chunk)
            if r.judge not in optimal:
                optimal[r.judge] = optimal_lengths(chunk, movement=r.judge)
            m = metrics(
                chunk,
                result,
                movement=r.judge,
                optimal=optimal[r.judge],
                clearance=clear,
                time_s=per_time,
                memory_mb=per_mem,
            )
            df = _rows(r, t, seed, c, lo, hi - lo, chunk, result, m, seconds, compile_s, load_s, mem)
            if out is not None:
                atomic_write_text(_chunk_path(out, r.label, t, c), _to_csv(df))
            else:
                frames[(r.label, t, c)] = df
            bar.update(1, f"{r.label} trial {t} chunk {c + 1}/{n_chunks}")
    order = [(r, t, c) for r in runners for t in range(int(trials)) for c in range(n_chunks)]
    if out is None:
        return pd.concat([frames[(r.label, t, c)] for r, t, c in order], ignore_index=True)
    text = _join_csv([(_chunk_path(out, r.label, t, c), r) for r, t, c in order])
    atomic_write_text(out / "results.csv", text)
    df = _read_csv(io.StringIO(text))
    prov = provenance(seeds={"seed": seed, "trials": int(trials)}, generator=generator, extra={"config": config, "load_time_s": load_time})
    write_json(out / "results.provenance.json", prov)
    return df
