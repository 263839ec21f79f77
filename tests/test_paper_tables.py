"""experiments/paper_tables.py: every table's --quick run, its files, same seed -> same tables,
and resume after an interruption.

Oracles: the paper's rows as transcribed in ../shared/paper_tables.md (parsed here), the MovingAI
scenario files' optimal lengths (parsed here), and means recomputed with pandas from the
per-problem rows the script writes.
"""

import gzip
import importlib
import importlib.util
import io
import json
import re
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location("paper_tables", ROOT / "experiments" / "paper_tables.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up while the class is built
    spec.loader.exec_module(mod)
    return mod


pt = _load()

# what the files must hold, per table: the paper's column labels (ours carry the time kind)
_COLUMNS = {
    "II": ("Path deviation (%)", "Distance left if failed", "Success rate (%)"),
    "III": ("Path deviation (%)", "Distance left if failed", "Success rate (%)"),
    "IV": ("Success rate (%)", "Path length", "Path deviation (%)", "Smoothness (deg)"),
}


def _rows(path: Path) -> pd.DataFrame:
    return pd.read_csv(io.BytesIO(gzip.decompress(path.read_bytes())))


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_tables")
    assert pt.main(["--table", "all", "--quick", "--out", str(out), "--quiet"]) == 0
    return out


def _paper_md_rows(text: str) -> dict:
    """``{(table, block index): [(planner, [floats])]}`` from ../shared/paper_tables.md."""
    out, table, block = {}, None, -1
    for line in text.splitlines():
        m = re.match(r"## Table (II|III|IV)\b", line)
        if m:
            table, block = m.group(1), -1
            continue
        if table is None or not line.startswith("|") or line.startswith("|---") or "planner |" in line:
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if table == "IV":
            name, vals = cells[0], cells[1:]
        else:
            if cells[0]:
                block += 1
            name, vals = cells[1], cells[2:]
        out.setdefault((table, max(block, 0)), []).append((name, [float(v) for v in vals]))
    return out


def test_paper_numbers_match_the_transcription(data):
    src = data.parent / "paper_tables.md"
    if not src.is_file():
        pytest.skip(f"{src} is not there (the shared folder holds the paper's transcribed tables)")
    parsed = _paper_md_rows(src.read_text())
    for table in ("II", "III", "IV"):
        _, sets = pt.PAPER[table]
        for i, set_name in enumerate(sets):
            want = parsed[(table, i)]
            assert list(sets[set_name]) == [n for n, _ in want], (table, set_name)
            for name, vals in want:
                assert sets[set_name][name] == pytest.approx(vals, abs=1e-9), (table, set_name, name)
    assert set(pt.PAPER_NAMES.values()) >= set(pt.CLASSICAL_2D) | {"vin", "gppn"}


def test_quick_tables_have_the_columns_and_exact_classical_rows(quick):
    for table in ("II", "III", "IV"):
        comp = pd.read_csv(quick / f"table_{table}.csv")
        for label in _COLUMNS[table]:
            for col in (label, f"{label} lo", f"{label} hi", f"{label} (paper)"):
                assert col in comp.columns, (table, col)
        assert any(c.startswith("Time (s, ") for c in comp.columns) and "Time (s) (paper)" in comp.columns
        for ext in ("md", "tex", "provenance.json"):
            assert (quick / f"table_{table}.{ext}").stat().st_size > 0
        md = (quick / f"table_{table}.md").read_text()
        assert "(paper)" in md and "Wall times" in md
        sets = pt.QUICK_SETS_OF[table]
        assert list(dict.fromkeys(comp["maps"])) == [pt.QUICK_SETS[s].label for s in sets]
        if table != "III":
            for _, row in comp[comp.planner.isin(["astar", "dijkstra"])].iterrows():
                assert row["Path deviation (%)"] == pytest.approx(0.0, abs=1e-6), (table, row["maps"], row["planner"])
                assert row["Success rate (%)"] == 100.0, (table, row["maps"], row["planner"])
            ours = comp[comp.runs > 0]
            assert sorted(ours.planner) == sorted(pt.QUICK_PLANNERS[table] * len(sets))
            assert set(pt.QUICK_PLANNERS[table]) <= set(pt.CLASSICAL_2D if table == "II" else pt.CLASSICAL_3D)
        # the paper's values beside ours, from the transcription
        metrics, paper = pt.PAPER[table]
        first = comp[comp["maps"] == pt.QUICK_SETS[sets[0]].label].set_index("planner")
        for name, vals in paper[sets[0]].items():
            pid = pt.PAPER_NAMES[name]
            assert first.loc[pid, "Path deviation (%) (paper)"] == vals[metrics.index("path_deviation")]
            assert first.loc[pid, "Success rate (%) (paper)"] == vals[metrics.index("success")]


def test_quick_table_means_agree_with_the_per_problem_rows(quick):
    comp = pd.read_csv(quick / "table_II.csv")
    for set_name in pt.QUICK_SETS_OF["II"]:
        rows = _rows(quick / f"table_II_{set_name}.csv.gz")
        ms = pt.QUICK_SETS[set_name]
        n = ms.n * (len(ms.families) if ms.shape else ms.pairs)
        assert len(rows) == n * len(pt.QUICK_PLANNERS["II"]) and not rows.duplicated(["planner", "problem"]).any()
        mine = comp[comp["maps"] == ms.label].set_index("planner")
        for planner, g in rows.groupby("planner"):
            ok = g.success.astype(bool)
            assert mine.loc[planner, "runs"] == len(g)
            assert mine.loc[planner, "Success rate (%)"] == pytest.approx(100 * ok.mean())
            dev = g.path_deviation[ok]
            if len(dev):
                assert mine.loc[planner, "Path deviation (%)"] == pytest.approx(dev.mean(), rel=1e-4, abs=1e-4)
                assert mine.loc[planner, "Path deviation (%) lo"] <= dev.mean() + 1e-4 <= mine.loc[planner, "Path deviation (%) hi"] + 2e-4


def _scen_optimal(path: Path, line: int) -> float:
    return float(path.read_text().splitlines()[line - 1].split()[8])


def test_quick_scenario_problems_have_the_movingai_optimum(quick, data):
    prov = json.loads((quick / "table_II.provenance.json").read_text())
    for rec in prov["map_sets"]:
        if rec["map_set"] not in ("city", "game"):
            continue
        info = rec["benchmark_provenance"]["generator"]["selection"]
        rows = _rows(quick / f"table_II_{rec['map_set']}.csv.gz")
        (name,) = info["maps"]
        (f,) = info["files"]
        lines = info["scenario_lines"][name]
        astar = rows[rows.planner == "astar"].sort_values("problem")
        assert len(lines) == len(astar) == pt.QUICK_SETS[rec["map_set"]].pairs
        for line, opt, length in zip(lines, astar.optimal, astar.path_length):
            want = _scen_optimal(Path(f + ".scen"), line)
            assert opt == pytest.approx(want, abs=0.01) and length == pytest.approx(want, abs=0.01)


def test_quick_figures_and_provenance(quick):
    figs = quick / "figures" / "table_IV_28x28x28"
    assert sorted(p.name for p in figs.iterdir()) == ["bar_path_deviation.png", "bar_success.png", "violin_path_deviation.png"]
    prov = json.loads((quick / "table_III.provenance.json").read_text())
    assert prov["git"]["commit"] and prov["versions"]["jax"] and prov["device"]["platform"]
    assert prov["seeds"] == {"seed": 0} and prov["quick"] is True
    run = prov["map_sets"][0]
    assert set(run["planners"]) >= {"vin", "gppn"} and run["benchmark_wall_s"] > 0 and len(run["loadavg_before"]) == 3
    import pbjax.planners as registry

    learned = {n for n in registry.names(family="learned") if 2 in registry.info(n).dims}
    assert set(run["planners"]) | set(prov["skipped_planners"]) == learned


def _strip_times(df: pd.DataFrame) -> pd.DataFrame:
    drop = [c for c in df.columns if c.startswith("Time (s") or c in pt._TIME_COLUMNS]
    return df.drop(columns=drop)


def test_same_seed_same_tables_and_an_interrupted_run_resumes(tmp_path, monkeypatch):
    args = ["--table", "II", "--quick", "--sets", "64x64", "--no-plots", "--quiet"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert pt.main(args + ["--out", str(a)]) == 0
    assert pt.main(args + ["--out", str(b)]) == 0
    pd.testing.assert_frame_equal(_strip_times(pd.read_csv(a / "table_II.csv")), _strip_times(pd.read_csv(b / "table_II.csv")))
    rows_a = _strip_times(_rows(a / "table_II_64x64.csv.gz"))
    pd.testing.assert_frame_equal(rows_a, _strip_times(_rows(b / "table_II_64x64.csv.gz")))

    # interrupt a third run after 5 of its 8 planner calls (4 planners x 2 chunks), then run it again
    bm = importlib.import_module("pbjax.eval.benchmark")  # the module (pbjax.eval.benchmark is also the function)

    c = tmp_path / "c"
    calls, real = [], bm._Runner.__call__

    def stop_after_five(self, *a_, **k_):
        if len(calls) == 5:
            raise KeyboardInterrupt
        calls.append(self.label)
        return real(self, *a_, **k_)

    monkeypatch.setattr(bm._Runner, "__call__", stop_after_five)
    with pytest.raises(KeyboardInterrupt):
        pt.main(args + ["--out", str(c)])
    chunks = c / "runs" / "table_II_64x64" / "chunks"
    before = {p.name: p.read_bytes() for p in chunks.glob("*.csv")}
    assert len(before) == 5 and not (c / "table_II.csv").exists()
    monkeypatch.setattr(bm._Runner, "__call__", lambda self, *a_, **k_: calls.append(self.label) or real(self, *a_, **k_))
    assert pt.main(args + ["--out", str(c)]) == 0
    assert len(calls) == 8  # 5 before the interruption, the other 3 after it: nothing redone
    for name, data in before.items():
        assert (chunks / name).read_bytes() == data
    pd.testing.assert_frame_equal(rows_a, _strip_times(_rows(c / "table_II_64x64.csv.gz")))


def test_bad_arguments_name_themselves(tmp_path, capsys):
    for argv, msg in ((["--table", "II", "--sets", "moon"], "--sets"), (["--table", "IV", "--seed", "-1"], "--seed"),
                      (["--table", "II", "--time-limit", "0"], "--time-limit"),
                      (["--table", "II", "--option", "rrt.nope=1"], "--option"),
                      (["--table", "V"], "--table")):
        with pytest.raises(SystemExit) as e:
            pt.main(argv + ["--quick", "--out", str(tmp_path)])
        assert e.value.code == 2 and msg in capsys.readouterr().err, argv


def test_provenance_is_taken_before_the_table_files_are_written(tmp_path, monkeypatch):
    """The provenance's git status must be the checkout's as the run found it: taken after the
    table files are written, a tracked results folder always read as a dirty tree."""
    import pbjax.eval as ev

    seen = []

    def provenance(**kw):
        seen.append(sorted(p.name for p in tmp_path.iterdir()))
        return {"git": {"commit": "x", "dirty": False}, **kw.get("extra", {})}

    monkeypatch.setattr(ev, "provenance", provenance)
    written = pt.write_table("II", {}, [], {}, {}, tmp_path, quick=False, plots=False, argv=["paper_tables.py"])
    assert seen == [[]]
    assert {p.name for p in written} == {"table_II.csv", "table_II.md", "table_II.tex", "table_II.provenance.json"}
    assert json.loads((tmp_path / "table_II.provenance.json").read_text())["git"] == {"commit": "x", "dirty": False}
