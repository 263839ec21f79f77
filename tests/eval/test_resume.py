"""Resume verifies the chunk files it reuses: short, mangled and foreign ones are recomputed."""

import json
import os
import shutil
import warnings

import numpy as np
import pandas as pd
import pytest

import pbjax.planners
from pbjax.eval import RESULT_COLUMNS, benchmark
from tests.eval.test_benchmark import Counting, StraightLine, _problems
from tests.eval.test_metrics import ref_optimal

ASTAR = pbjax.planners.make("astar")  # one object: its executable is compiled once for the module
TIMING = ["time", "batch_time_s", "compile_s", "load_s", "amortised_time_s", "max_memory", "memory_batch_mb"]
N, CHUNK = 20, 8  # 3 chunks (8, 8, 4 problems) x 2 planners = 6 chunk files
KEYS = {(planner, 0, i) for planner in ("astar", "straight") for i in range(N)}


class Host(Counting):
    """Counts plan calls of a host-side planner (declared so: no trace attempt is counted)."""

    backend = "python"


def _run(out, problems=None, key=1):
    """``(rows, astar calls, straight calls)`` of a run into ``out``, and its warnings."""
    a, s = Counting(ASTAR), Host(StraightLine())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        df = benchmark({"astar": a, "straight": s}, _problems(n=N) if problems is None else problems, key=key,
                       chunk_size=CHUNK, out=out)
    return df, a.calls, s.calls, [str(w.message) for w in caught]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A finished run's folder and rows, and scipy's optimal length of each problem; tests
    resume copies of the folder."""
    out = tmp_path_factory.mktemp("base") / "run"
    df, *_ = _run(out)
    p = _problems(n=N)
    occ, start, goal = np.asarray(p.occupancy), np.asarray(p.start), np.asarray(p.goal)
    return out, df, np.array([ref_optimal(occ[i], start[i], goal[i]) for i in range(N)])


@pytest.fixture(scope="module")
def other(tmp_path_factory):
    """The folder of another run: other problems and seed, same settings otherwise."""
    out = tmp_path_factory.mktemp("other") / "run"
    _run(out, problems=_problems(n=N, seed=3), key=2)
    return out


@pytest.fixture()
def run(base, tmp_path):
    """A copy of the finished run without its results.csv (as after an interrupted run)."""
    out = tmp_path / "run"
    shutil.copytree(base[0], out)
    (out / "results.csv").unlink()
    return out


def _chunk(out, planner="astar", chunk=1):
    return out / "chunks" / f"{planner}__t000__c{chunk:05d}.csv"


def _check_complete(df, out, base):
    """Every (planner, trial, problem) row exactly once, A* as scipy says, and the rows (less
    timings) those of the uninterrupted run; results.csv holds the same rows."""
    keys = list(zip(df.planner, df.trial, df.problem))
    assert len(keys) == len(KEYS) and set(keys) == KEYS
    astar = df[df.planner == "astar"].sort_values("problem")
    optimal = base[2]
    assert list(astar.success) == list(np.isfinite(optimal))
    np.testing.assert_allclose(astar.path_length[np.isfinite(optimal)], optimal[np.isfinite(optimal)], rtol=1e-5)
    pd.testing.assert_frame_equal(df.drop(columns=TIMING), base[1].drop(columns=TIMING))
    on_disk = pd.read_csv(out / "results.csv", dtype={"family": str}).fillna({"family": ""})
    pd.testing.assert_frame_equal(on_disk, df)


def test_base_run_has_a_record_per_chunk(base):
    out, df, _ = base
    for f in sorted((out / "chunks").glob("*.csv")):
        rec = json.loads(f.with_suffix(".json").read_text())
        assert rec["rows"] == len(f.read_text().splitlines()) - 1 and len(rec["sha256"]) == 64
    assert len(df) == len(KEYS)


@pytest.mark.parametrize("record", [True, False], ids=["with-record", "old-folder"])
def test_truncated_chunk_is_recomputed(run, base, record):
    f = _chunk(run)
    lines = f.read_text().splitlines(keepends=True)
    f.write_text("".join(lines[:4]))  # the header and 3 of its 8 rows
    if not record:
        f.with_suffix(".json").unlink(missing_ok=True)
    df, a, s, warned = _run(run)
    assert (a, s) == (1, 0)  # that chunk only
    assert any(f.name in w and ("sha256" in w if record else "3 rows, expected 8" in w) for w in warned), warned
    _check_complete(df, run, base)


@pytest.mark.parametrize("record", [True, False], ids=["with-record", "old-folder"])
def test_mangled_line_is_recomputed_not_merged(run, base, record):
    f = _chunk(run, "straight", 0)
    lines = f.read_text().splitlines(keepends=True)
    fields = lines[3].split(",")
    fields[RESULT_COLUMNS.index("path_length")] = "True"
    lines[3] = ",".join(fields)
    f.write_text("".join(lines))
    if not record:
        f.with_suffix(".json").unlink(missing_ok=True)
    df, a, s, warned = _run(run)
    assert (a, s) == (0, 1)
    assert any(f.name in w and ("sha256" in w if record else "'path_length'" in w) for w in warned), warned
    assert df.path_length.dtype == np.float64
    _check_complete(df, run, base)


def test_line_cut_short_is_recomputed(run, base):
    f = _chunk(run, "astar", 2)
    text = f.read_text()
    f.write_text(text[: len(text) - 40])  # the last row loses its tail
    f.with_suffix(".json").unlink(missing_ok=True)
    df, a, s, warned = _run(run)
    assert (a, s) == (1, 0) and any(f.name in w and "fields, expected" in w for w in warned), warned
    _check_complete(df, run, base)


@pytest.mark.parametrize("how", ["file", "file-and-record", "old-folder", "wrong-chunk", "wrong-chunk-old-folder"])
def test_foreign_chunk_is_recomputed(run, base, other, how):
    """A chunk file of another run (other problems and seed), or of another chunk of this run,
    copied in under a chunk's name."""
    f = _chunk(run)
    src = _chunk(run, "astar", 0) if how.startswith("wrong-chunk") else _chunk(other)
    shutil.copyfile(src, f)
    if how in ("file-and-record", "wrong-chunk"):
        shutil.copyfile(src.with_suffix(".json"), f.with_suffix(".json"))
    if how.endswith("old-folder"):
        f.with_suffix(".json").unlink(missing_ok=True)
    df, a, s, warned = _run(run)
    assert (a, s) == (1, 0)
    want = {"file": "sha256", "file-and-record": "another run", "old-folder": "another seed",
            "wrong-chunk": "chunk 0", "wrong-chunk-old-folder": "another chunk"}[how]
    assert any(f.name in w and want in w for w in warned), warned
    _check_complete(df, run, base)


def test_folder_of_the_previous_format_resumes_and_gets_records(run, base):
    """Chunk files written before the timing columns and the records: checked row by row,
    reused (nothing recomputed), recorded, and the timing columns filled."""
    from pbjax.eval.benchmark import _TIMING_COLUMNS, _to_csv

    for f in (run / "chunks").glob("*.csv"):
        f.write_text(_to_csv(pd.read_csv(f, dtype={"family": str}).drop(columns=list(_TIMING_COLUMNS))))
        f.with_suffix(".json").unlink(missing_ok=True)
    manifest = json.loads((run / "manifest.json").read_text())
    del manifest["config"]["timing"]  # manifests before the timing option
    (run / "manifest.json").write_text(json.dumps(manifest))
    df, a, s, warned = _run(run)
    assert (a, s) == (0, 0) and not warned
    assert len(list((run / "chunks").glob("*.json"))) == 6
    pd.testing.assert_frame_equal(df, base[1])  # amortised time, time and memory kinds as a new run writes
    assert (df.amortised_time_s == df.batch_time_s / df.batch_size).all()
    assert set(df.time_kind) == {"batch/B"} and list(df.drop_duplicates("planner").memory_kind) == ["compiled/B", "none"]
    again = _run(run)
    assert again[1:3] == (0, 0) and not again[3]  # now verified by the records


def test_results_files_get_the_umask_mode(tmp_path):
    old = os.umask(0o022)
    try:
        benchmark({"straight": StraightLine()}, _problems(n=N), key=0, chunk_size=CHUNK, out=tmp_path / "r")
    finally:
        os.umask(old)
    files = [tmp_path / "r" / n for n in ("results.csv", "results.provenance.json", "manifest.json")]
    files += sorted((tmp_path / "r" / "chunks").iterdir())
    for f in files:
        assert f.stat().st_mode & 0o777 == 0o644, f
    assert len(files) == 3 + 2 * 3  # 3 chunk files and their records
