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
- times the planning call after ``block_until_ready``; with ``timing="per_problem"`` it also
  plans each problem of the chunk alone (a batch of one, compiled once and warmed up) and
  records that call's wall time as the problem's ``time``;
- computes the nine metrics (:func:`pbjax.eval.metrics`) with the distance transform shared by
  all planners of a chunk and the optimum by all planners judged under the same movement model;
  each planner is judged under its own model (``pbjax.planners.registry.movement_of``) unless
  ``movement`` overrides it, and the rows say which (``movement``, ``planner_movement``);
- with ``out``, writes one CSV per (planner, trial, chunk) atomically (temp file +
  ``os.replace``) and after it a record (``chunks/<name>.json``: the run, planner, trial,
  chunk, row count and the sha256 of the file's bytes). Started again, it reuses a chunk
  file only when it matches its record (a file without one, from before records, only when it
  parses, has the expected columns, row count, planner, trial, chunk, problems and seed; its
  record is written then); any other chunk file is recomputed with a warning naming it. So an
  interrupted run resumes without losing or duplicating rows, and ``results.csv`` (with
  ``results.provenance.json`` beside it) is written, atomically, from verified chunks only.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import re
import sys
import warnings
import weakref
from pathlib import Path
from typing import Any, Mapping, NamedTuple, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from pbjax.eval.metrics import METRICS, clearance_field, metrics, optimal_lengths
from pbjax.eval.provenance import provenance, write_json
from pbjax.fileio import atomic_path, atomic_write_text
from pbjax.moves import MovementModel, as_movement
from pbjax.planners.budget import compiled_mb
from pbjax.progress import Progress
from pbjax.timing import timed
from pbjax.types import PER_PROBLEM, Problems, validate_problems, validate_result

__all__ = ["benchmark", "check_out", "resolve_planners", "Progress", "RESULT_COLUMNS", "TIME_KINDS", "MEMORY_KINDS", "TIMINGS"]

# columns added after the first results format, in the order they came; chunk files that end
# before either group are still read (the missing columns filled, see _fill_added)
_MOVEMENT_COLUMNS = ("path_cost", "movement", "planner_movement")
_TIMING_COLUMNS = ("amortised_time_s", "time_kind", "memory_kind")
_ADDED_COLUMNS = _MOVEMENT_COLUMNS + _TIMING_COLUMNS

#: Columns of every results DataFrame, in order (metric columns as in DESIGN.md §5).
RESULT_COLUMNS = (
    ("planner", "trial", "problem", "family", "map_id", "map_name", "seed")
    + METRICS
    + ("optimal", "expansions", "path_waypoints", "batch_time_s", "batch_size", "compile_s", "load_s", "memory_batch_mb", "chunk")
    + _ADDED_COLUMNS
)

#: What the ``time`` column holds (``time_kind``): the planning call's seconds / batch size, or
#: the problem's own seconds (planned alone, or timed per problem by a host-side planner).
TIME_KINDS = ("batch/B", "per problem")
#: What ``max_memory`` holds (``memory_kind``): a JAX planner's compiled executable memory /
#: batch size, a host-side planner's heap growth during the solve (glibc's allocator, measured
#: in the worker), the peak resident growth of its worker (results of older versions), or
#: "none" (NaN).
MEMORY_KINDS = ("compiled/B", "heap per solve", "worker RSS", "none")
TIMINGS = ("batch", "per_problem")

# the header of each chunk-file format read -> its number of columns
_FORMATS = {
    ",".join(RESULT_COLUMNS[:n]): n
    for n in (len(RESULT_COLUMNS) - len(_ADDED_COLUMNS), len(RESULT_COLUMNS) - len(_TIMING_COLUMNS), len(RESULT_COLUMNS))
}
_INT_COLUMNS = ("trial", "problem", "map_id", "seed", "expansions", "path_waypoints", "batch_size", "chunk")
_TEXT_COLUMNS = ("planner", "family", "map_name", "movement", "planner_movement", "time_kind", "memory_kind")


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
        self.memory_mb = compiled_mb(self.executable)

    def __call__(self, key, problems):
        return self.executable(key, problems)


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


class _Call(NamedTuple):
    """What one :class:`_Runner` call measured."""

    result: Any
    seconds: float  # the planning call on the whole (padded) chunk
    compile_s: float  # compile time of this call (0 when reused)
    memory_mb: float  # per call: compiled memory, or the host-side workers' peak growth
    time_s: np.ndarray  # [B] seconds per problem, as time_kind says
    memory_per_mb: np.ndarray  # [B] MB per problem, as memory_kind says
    time_kind: str
    memory_kind: str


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

    def _compiled(self, key, problems) -> tuple:
        """``(callable, compile_s, memory_mb)``; the planner's ``plan`` when it is host-side."""
        if self.jax:
            lk, compile_s = _layout_key((key, problems)), 0.0
            if lk not in self._cache:
                try:
                    self._cache[lk] = _Compiled(self.planner, key, problems)
                    compile_s = self._cache[lk].compile_s
                except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError, jax.errors.TracerBoolConversionError,
                        jax.errors.UnexpectedTracerError):  # e.g. sprm's plan splits large batches over host threads
                    self.jax = False  # a host-side planner that was not declared as such
            if self.jax:
                return self._cache[lk], compile_s, self._cache[lk].memory_mb
        return self.planner.plan, 0.0, float("nan")

    def __call__(self, key, problems, singles: Optional[list] = None) -> _Call:
        """Plans the chunk ``problems``; with ``singles`` (each real problem of the chunk as a
        batch of one) it also plans each alone and times that call.

        Time per problem: batch time / B (``"batch/B"``), or with ``singles`` the problem's own
        call (``"per problem"``; a JAX planner's batch-of-one executable is compiled and called
        once untimed first). Host-side planners (OMPL) that report ``extras["time"]`` per problem
        give that instead. Memory per problem: a JAX planner's executable memory / B
        (``"compiled/B"``); host-side planners report ``extras["peak_memory_mb"]`` (the heap
        the solve allocated, ``"heap per solve"``; ``extras["rss_growth_mb"]``, the worker's
        resident growth, is ``"worker RSS"``), and the batch memory is its maximum.
        """
        call, compile_s, mem = self._compiled(key, problems)
        result, seconds = timed(call, key, problems)
        b = result.batch_size
        per_time, time_kind = np.full(b, seconds / b), "batch/B"
        per_mem = np.full(b, mem / b)
        memory_kind = "compiled/B" if self.jax and np.isfinite(mem) else "none"
        extras = result.extras if isinstance(result.extras, dict) else {}
        if not self.jax:  # the Python side path reports its own per-problem figures
            for name, kind in (("peak_memory_mb", "heap per solve"), ("rss_growth_mb", "worker RSS")):
                if name in extras:
                    per_mem = np.asarray(extras[name], np.float64).reshape(b)
                    mem = float(np.nanmax(per_mem)) if b else float("nan")
                    memory_kind = kind
                    break
            if "time" in extras:
                per_time, time_kind = np.asarray(extras["time"], np.float64).reshape(b), "per problem"
        if singles and time_kind == "batch/B":
            one, one_compile_s, _ = self._compiled(key, singles[0])
            if one_compile_s:
                compile_s += one_compile_s
                timed(one, key, singles[0])  # the first call of a new executable is not timed
            per_time = per_time.copy()
            for i, single in enumerate(singles):
                per_time[i] = timed(one, key, single)[1]
            time_kind = "per problem"
        return _Call(result, seconds, compile_s, mem, per_time, per_mem, time_kind, memory_kind)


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


def _rows(runner, trial, seed, chunk, lo, n_real, problems_chunk, call: _Call, m, load_s) -> pd.DataFrame:
    m = {k: np.asarray(v)[:n_real] for k, v in jax.device_get(m).items()}
    result = call.result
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
    cols["batch_time_s"] = np.full(n_real, call.seconds)
    cols["batch_size"] = np.full(n_real, b, np.int64)
    cols["compile_s"] = np.full(n_real, call.compile_s)
    cols["load_s"] = np.full(n_real, load_s)
    cols["memory_batch_mb"] = np.full(n_real, call.memory_mb)
    cols["chunk"] = np.full(n_real, chunk, np.int64)
    cols["path_cost"] = m["path_cost"].astype(np.float64)
    cols["movement"] = [runner.judge.describe()] * n_real
    cols["planner_movement"] = [runner.own.describe()] * n_real
    cols["amortised_time_s"] = np.full(n_real, call.seconds / b)
    cols["time_kind"] = [call.time_kind] * n_real
    cols["memory_kind"] = [call.memory_kind] * n_real
    return pd.DataFrame(cols, columns=list(RESULT_COLUMNS))


def _to_csv(df: pd.DataFrame) -> str:
    buf = io.StringIO()
    df.to_csv(buf, index=False, float_format="%.17g")
    return buf.getvalue()


def _read_csv(path) -> pd.DataFrame:
    df = pd.read_csv(path, keep_default_na=True, dtype={c: str for c in _TEXT_COLUMNS})
    df["family"] = df["family"].fillna("")
    return df


def _number(field: str) -> float:
    return float(field) if field else math.nan


def _added_fields(fields: list, have: int, runner) -> list:
    """The fields a row of a chunk file with the first ``have`` columns lacks: ``path_cost`` =
    ``path_length`` (runs before it had Euclidean costs), ``movement`` and ``planner_movement``
    = the runner's (the manifest check made sure the run judged under it), the amortised time
    from the batch columns, ``time_kind`` "batch/B" where ``time`` is that figure (float32
    rounding allowed) and "per problem" otherwise (a host-side planner's own times), and
    ``memory_kind`` from the runner's backend where ``max_memory`` is known."""
    col = dict(zip(RESULT_COLUMNS[:have], fields))
    amortised = _number(col["batch_time_s"]) / int(col["batch_size"])
    time = _number(col["time"])
    known = math.isfinite(_number(col["max_memory"]))
    added = {
        "path_cost": col.get("path_length"),
        "movement": runner.judge.describe(),
        "planner_movement": runner.own.describe(),
        "amortised_time_s": repr(amortised),
        "time_kind": "batch/B" if math.isclose(time, amortised, rel_tol=1e-6) else "per problem",
        "memory_kind": ("compiled/B" if runner.jax else "worker RSS") if known else "none",
    }
    return [added[name] for name in RESULT_COLUMNS[have:]]


def _fill_added(rows: str, runner, have: int) -> str:
    """Rows of a chunk file with the first ``have`` of :data:`RESULT_COLUMNS`, with the rest
    appended (:func:`_added_fields`). Every original field is kept as written."""
    buf = io.StringIO()
    tail = csv.writer(buf, lineterminator="")
    out = []
    for line in rows.splitlines():
        if not line:
            continue
        (fields,) = csv.reader([line])
        buf.seek(0)
        buf.truncate()
        tail.writerow(_added_fields(fields, have, runner))
        out.append(line + "," + buf.getvalue() + "\n")
    return "".join(out)


def _join_csv(units: list) -> str:
    """One CSV text from verified chunk files written by :func:`_to_csv`: the header of
    :data:`RESULT_COLUMNS`, then every file's rows as written (no parse and re-format:
    serialising is the slow part). ``units``: ``[(text, runner)]``; files of an earlier
    format (:data:`_ADDED_COLUMNS` missing) get those columns filled (:func:`_fill_added`)."""
    parts = []
    for text, runner in units:
        head, _, rows = text.partition("\n")
        have = _FORMATS[head]
        parts.append(rows if have == len(RESULT_COLUMNS) else _fill_added(rows, runner, have))
    return ",".join(RESULT_COLUMNS) + "\n" + "".join(parts)


# --------------------------------------------------------------------------------------------
# verifying chunk files on resume


def _record_path(path: Path) -> Path:
    return path.with_suffix(".json")


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _fingerprint(problems: Problems) -> str:
    """sha256 of every array and name table of ``problems`` (which problems a run planned)."""
    h = hashlib.sha256()
    for name in ("maps", "map_index") + PER_PROBLEM:
        a = getattr(problems, name)
        a = None if a is None else np.ascontiguousarray(np.asarray(a))
        h.update(f"{name}:{None if a is None else (str(a.dtype), a.shape)};".encode())
        if a is not None:
            h.update(a.tobytes())
    h.update(json.dumps([list(problems.families), list(problems.map_names)]).encode())
    return h.hexdigest()


def _run_id(config: dict, problems: Problems) -> str:
    """Names one run: its manifest config and the problems it planned."""
    text = json.dumps(config, sort_keys=True, default=str) + _fingerprint(problems)
    return _sha256(text.encode())[:32]


class _Unit(NamedTuple):
    """One chunk file: a (planner, trial, chunk) and the problems ``lo:hi`` it holds."""

    runner: Any
    trial: int
    chunk: int
    lo: int
    hi: int


def _record(unit: _Unit, run: str, data: bytes) -> dict:
    return {
        "run": run,
        "planner": unit.runner.label,
        "trial": unit.trial,
        "chunk": unit.chunk,
        "problems": [unit.lo, unit.hi],
        "rows": unit.hi - unit.lo,
        "sha256": _sha256(data),
    }


def _check_record(path: Path, data: bytes, unit: _Unit, run: str) -> Optional[str]:
    """Why the chunk file ``path`` (bytes ``data``) does not match its record, or None."""
    rec_path = _record_path(path)
    try:
        rec = json.loads(rec_path.read_text())
    except (OSError, ValueError) as e:
        return f"has an unreadable record {rec_path.name} ({e})"
    want = _record(unit, run, data)
    if not isinstance(rec, dict):
        return f"has an unreadable record {rec_path.name}"
    if rec.get("run") != run:
        return f"was written by another run (its record {rec_path.name} names run {rec.get('run')!r}, this run is {run!r})"
    for name in ("planner", "trial", "chunk", "problems", "rows"):
        if rec.get(name) != want[name]:
            return f"is recorded as {name} {rec.get(name)!r} in {rec_path.name}, expected {want[name]!r}"
    if rec.get("sha256") != want["sha256"]:
        return f"does not match the sha256 recorded in {rec_path.name} (the file was changed or cut)"
    return None


def _check_rows(data: bytes, unit: _Unit, seed: int) -> Optional[str]:
    """Why a chunk file without a record is not this unit's rows, or None: it must parse as a
    results chunk of a known format, with one well-formed row per problem ``lo:hi`` of this
    planner, trial, chunk and seed."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        return f"is not UTF-8 text ({e})"
    head, _, rows = text.partition("\n")
    have = _FORMATS.get(head)
    if have is None:
        return f"has columns {head[:300]!r}, not those of a results chunk of this pbjax version or an earlier one"
    n = 0
    for lineno, line in enumerate(rows.splitlines(), start=2):
        if not line:
            continue
        try:
            (fields,) = csv.reader([line])
        except (csv.Error, ValueError) as e:
            return f"line {lineno} is not a CSV row ({e})"
        if len(fields) != have:
            return f"line {lineno} has {len(fields)} fields, expected {have}"
        n += 1
    if n != unit.hi - unit.lo:
        return f"has {n} rows, expected {unit.hi - unit.lo} (problems {unit.lo}..{unit.hi - 1})"
    try:
        df = _read_csv(io.StringIO(text))
    except (ValueError, pd.errors.ParserError) as e:
        return f"does not parse ({e})"
    for name in df.columns:
        col = df[name]
        if name == "success":
            ok = pd.api.types.is_bool_dtype(col)
        elif name in _INT_COLUMNS:
            ok = pd.api.types.is_integer_dtype(col)
        elif name in _TEXT_COLUMNS:
            ok = True
        else:
            ok = pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col)
        if not ok:
            return f"column {name!r} holds values of the wrong type ({col.dtype})"
    expect = {
        "planner": unit.runner.label,
        "trial": unit.trial,
        "chunk": unit.chunk,
        "seed": seed,
    }
    for name, value in expect.items():
        if not (df[name] == value).all():
            return f"holds rows of another {name} (expected {value!r})"
    if not np.array_equal(df["problem"].to_numpy(), np.arange(unit.lo, unit.hi)):
        return f"does not hold problems {unit.lo}..{unit.hi - 1} in order"
    return None


def _reusable(out: Path, units: list, run: str, seed: int) -> dict:
    """``{unit: sha256}`` of the chunk files that may be reused. A file that matches its record
    is reused; a file without a record is checked row by row (:func:`_check_rows`) and, if it
    passes, gets one. Any other file gets a warning naming it and is left to be recomputed."""
    ok = {}
    for u in units:
        path = _chunk_path(out, u.runner.label, u.trial, u.chunk)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            continue
        if _record_path(path).exists():
            why = _check_record(path, data, u, run)
        else:
            why = _check_rows(data, u, seed)
            if why is None:
                write_json(_record_path(path), _record(u, run, data))
        if why is None:
            ok[u] = _sha256(data)
        else:
            warnings.warn(f"benchmark: chunk file {path} {why}; recomputing it", stacklevel=3)
    return ok


def _movement_config(runners) -> dict:
    """``{label: {"judged": model dict, "planner": model dict}}`` for the manifest."""
    return {r.label: {"judged": r.judge.to_dict(), "planner": r.own.to_dict()} for r in runners}


def _upgrade_config(old: dict, runners, nd: int) -> dict:
    """A manifest config of an earlier format in today's form: the first format had flat
    ``connectivity`` / ``corner_cutting`` (every planner judged under them; the planners' own
    models are the runners'), and configs before ``timing`` timed batches."""
    if not isinstance(old, dict):
        return old
    old = dict(old)
    if "movement" not in old and "connectivity" in old:
        judged = MovementModel(connectivity=old.pop("connectivity"), corner_cutting=bool(old.pop("corner_cutting", False)))
        judged = judged.resolve(nd).to_dict()
        own = {r.label: r.own.to_dict() for r in runners}
        old["movement"] = {label: {"judged": judged, "planner": own.get(label)} for label in old.get("planners", [])}
    old.setdefault("timing", "batch")
    return old


def check_out(out, **expected) -> None:
    """Checks, before any maps are loaded or planned, that folder ``out`` is empty of results
    or holds those of a run with the ``expected`` manifest config entries (e.g.
    ``planners=[...]``, ``trials=1``, ``timing="batch"``; ``generator={...}`` compares only the
    keys given). :func:`benchmark` checks the whole config again when it starts.

    Raises:
      ValueError naming ``out``, the manifest and the entry that differs.
    """
    path = Path(out) / "manifest.json"
    if not path.exists():
        return
    try:
        old = json.loads(path.read_text()).get("config") or {}
    except (OSError, ValueError, AttributeError) as e:
        raise ValueError(f"out: {str(out)!r} holds a manifest that cannot be read ({path}: {e}); pick another folder or delete it") from None
    old.setdefault("timing", "batch")
    for k, want in expected.items():
        have = old.get(k)
        if isinstance(want, Mapping) and isinstance(have, Mapping):
            diff = {j: (have.get(j), v) for j, v in json.loads(json.dumps(want, default=str)).items() if have.get(j) != v}
        else:
            want_j = json.loads(json.dumps(want, default=str))
            diff = {} if have == want_j else {k: (have, want_j)}
        if diff:
            said = "; ".join(f"{j}: {a!r} there, {b!r} now" for j, (a, b) in diff.items())
            raise ValueError(f"out: {str(out)!r} holds results of a different run ({path}: {said}); pick another folder or delete it")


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
    timing: str = "batch",
) -> pd.DataFrame:
    """Runs every planner on every problem ``trials`` times and evaluates the nine metrics.

    Args:
      planners: planner names (``"astar,dijkstra"`` or a list), planner objects, or a dict
        ``{label: planner or name}``.
      problems: the batch (``occupancy: bool[B, *S]``; True = blocked).
      key: a JAX PRNG key or an int seed. Trial ``t``, chunk ``c`` uses
        ``fold_in(fold_in(key, t), c)``.
      trials: runs per (planner, problem); deterministic planners repeat the same path.
      out: folder for incremental results (``chunks/*.csv`` with a ``chunks/*.json`` record
        each, ``manifest.json``, ``results.csv``, ``results.provenance.json``); started again
        with the same arguments, a run resumes, reusing only chunk files that match their
        record (others are recomputed with a warning naming them).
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
      timing: what ``time`` holds. ``"batch"``: the chunk's planning call / its batch size
        (one figure for every problem of a chunk), or a host-side planner's own per-problem
        times where it reports them. ``"per_problem"``: besides the batch call (whose
        results the rows hold), each problem is planned alone (a batch of one, same key,
        compiled once and warmed up) and its own wall seconds recorded, so ``time`` follows the
        problem's difficulty; this costs one call per problem.

    Returns:
      A long-format DataFrame, one row per planner x problem x trial, with the columns of
      :data:`RESULT_COLUMNS`: ``time`` seconds per problem as ``time_kind`` says (``"batch/B"``
      or ``"per problem"``), ``amortised_time_s`` the planning call / batch size,
      ``batch_time_s`` the whole call, ``compile_s`` the compile time (0 when reused),
      ``load_s`` the time to place the chunk on the devices, ``max_memory`` MB per problem as
      ``memory_kind`` says (``"compiled/B"``: a JAX planner's compiled executable memory,
      arguments + outputs + temporaries, / batch size; ``"heap per solve"``: a host-side
      planner's heap growth during the solve; ``"worker RSS"``: its worker's resident growth,
      in results of older versions; ``"none"``: NaN) and ``memory_batch_mb`` per call;
      ``path_cost`` the cost the deviation compares (:func:`pbjax.eval.metrics`),
      ``movement`` the model the metrics used and ``planner_movement`` the planner's own
      (``MovementModel.describe()`` strings).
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
    if timing not in TIMINGS:
        raise ValueError(f"timing: expected one of {TIMINGS}, got {timing!r}")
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
        "timing": timing,
    }
    units = [_Unit(r, t, c, c * size, min((c + 1) * size, b)) for c in range(n_chunks) for r in runners for t in range(int(trials))]
    done: dict = {}  # unit -> sha256 of its verified chunk file
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        _manifest(out, config, runners, problems.ndim)
        run = _run_id(config, problems)
        done = _reusable(out, units, run, seed)
    bar = Progress(len(units), enabled=sys.stderr.isatty() if progress is None else progress)
    frames: dict = {}
    per_chunk = len(runners) * int(trials)
    for c in range(n_chunks):
        todo = [u for u in units[c * per_chunk : (c + 1) * per_chunk] if u not in done]
        if not todo:
            bar.update(per_chunk, f"chunk {c + 1}/{n_chunks} (done before)")
            continue
        lo, hi = c * size, min((c + 1) * size, b)
        chunk, load_s = timed(lambda: _place(_pad_batch(problems[lo:hi], size, n_maps), mesh))
        singles = [jax.device_put(problems[i]) for i in range(lo, hi)] if timing == "per_problem" else None
        optimal = {}  # per judging model
        clear = clearance_field(chunk)
        if len(todo) < per_chunk:
            bar.update(per_chunk - len(todo), f"chunk {c + 1}/{n_chunks} (partly done before)")
        for u in todo:
            r, t = u.runner, u.trial
            k = jax.random.fold_in(jax.random.fold_in(key, t), c)
            call = r(k, chunk, singles)
            validate_result(call.result, chunk)
            if r.judge not in optimal:
                optimal[r.judge] = optimal_lengths(chunk, movement=r.judge)
            m = metrics(
                chunk,
                call.result,
                movement=r.judge,
                optimal=optimal[r.judge],
                clearance=clear,
                time_s=call.time_s,
                memory_mb=call.memory_per_mb,
            )
            df = _rows(r, t, seed, c, lo, hi - lo, chunk, call, m, load_s)
            if out is not None:
                path = _chunk_path(out, r.label, t, c)
                data = _to_csv(df).encode()
                _record_path(path).unlink(missing_ok=True)  # a stale record never vouches for the new file
                with atomic_path(path) as tmp:
                    tmp.write_bytes(data)
                write_json(_record_path(path), _record(u, run, data))
                done[u] = _sha256(data)
            else:
                frames[u] = df
            bar.update(1, f"{r.label} trial {t} chunk {c + 1}/{n_chunks}")
    order = sorted(units, key=lambda u: (runners.index(u.runner), u.trial, u.chunk))
    if out is None:
        return pd.concat([frames[u] for u in order], ignore_index=True)
    texts = []
    for u in order:  # results.csv holds verified bytes only
        path = _chunk_path(out, u.runner.label, u.trial, u.chunk)
        data = path.read_bytes()
        if _sha256(data) != done[u]:
            raise RuntimeError(f"out: {path} changed while this benchmark ran (is another run writing into {out}?); run again")
        texts.append((data.decode("utf-8"), u.runner))
    text = _join_csv(texts)
    atomic_write_text(out / "results.csv", text)
    df = _read_csv(io.StringIO(text))
    prov = provenance(seeds={"seed": seed, "trials": int(trials)}, generator=generator, extra={"config": config, "load_time_s": load_time})
    write_json(out / "results.provenance.json", prov)
    return df
