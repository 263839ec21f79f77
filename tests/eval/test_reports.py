"""Tables, plots, OMPL log export, analyses and the bench CLI."""

import argparse
import sqlite3

import jax
import numpy as np
import pandas as pd
import pytest

from pbjax import make_problems
from pbjax import eval as ev
from pbjax.eval import cli as bench_cli
from tests.eval.test_metrics import ref_optimal


def _df():
    """Two planners, hand-chosen values (all other columns filled plausibly)."""
    rows = []
    a = dict(success=[True, True, False, False], path_deviation=[10.0, 20.0, np.nan, np.nan], distance_left=[0, 0, 3.0, 5.0])
    b = dict(success=[True, True, True, True], path_deviation=[0.0, 0.0, 0.0, 4.0], distance_left=[0, 0, 0, 0.0])
    for name, vals in (("A", a), ("B", b)):
        for i in range(4):
            rows.append(
                dict(
                    planner=name, trial=0, problem=i, family="uniform" if i < 2 else "block", map_id=i, map_name=f"map{i}",
                    seed=0, success=vals["success"][i], path_length=10.0 + i, distance_left=vals["distance_left"][i],
                    time=0.01 * (i + 1), path_deviation=vals["path_deviation"][i], search_space=20.0 + i,
                    max_memory=1.5, obstacle_clearance=2.0, smoothness=30.0 + i, optimal=10.0, expansions=100 + i,
                    path_waypoints=8 if vals["success"][i] or i == 2 else 0, batch_time_s=0.04, batch_size=4,
                    compile_s=1.0, load_s=0.0, memory_batch_mb=6.0, chunk=0, path_cost=10.0 + i,
                    movement="8-connected, no corner cutting, Euclidean",
                    planner_movement="8-connected, no corner cutting, Euclidean",
                    amortised_time_s=0.01, time_kind="per problem", memory_kind="compiled/B",
                )
            )
    return pd.DataFrame(rows, columns=list(ev.RESULT_COLUMNS))


def test_summary_table_hand_computed():
    t = ev.summary_table(_df(), "II")
    assert list(t.index) == ["A", "B"] and list(t["runs"]) == [4, 4]
    assert t.loc["A", "Path deviation (%)"] == pytest.approx(15.0)
    assert t.loc["A", "Distance left if failed"] == pytest.approx(4.0)
    assert t.loc["A", "Time (s, per problem)"] == pytest.approx(0.015)  # successful runs only
    assert t.loc["A", "Success rate (%)"] == pytest.approx(50.0)
    assert np.isnan(t.loc["B", "Distance left if failed"])  # B never failed
    assert t.loc["A", "Path deviation (%) lo"] >= 10.0 and t.loc["A", "Path deviation (%) hi"] <= 20.0
    t4 = ev.summary_table(_df(), "IV", by=["family", "planner"])
    assert t4.loc[("block", "B"), "Smoothness (deg)"] == pytest.approx(32.5)
    assert t4.loc[("uniform", "A"), "Path length"] == pytest.approx(10.5)


def test_time_and_memory_columns_say_what_they_measured():
    df = _df()
    full = ev.summary_table(df, "full")
    assert "Time (s, per problem)" in full.columns and "Max memory (MB, compiled/B)" in full.columns
    # results written before time_kind: batch/B where time is batch_time_s / batch_size
    old = df.drop(columns=["time_kind", "memory_kind", "amortised_time_s"]).assign(time=df.batch_time_s / df.batch_size)
    old["time"] = old["time"].astype(np.float32).astype(np.float64)  # as the metrics store it
    t = ev.summary_table(old, "full")
    assert "Time (s, batch/B)" in t.columns and "Max memory (MB)" in t.columns
    # mixed kinds: one column per kind, each over its own runs
    mixed = df.assign(time_kind=np.where(df.planner == "A", "batch/B", "per problem"),
                      memory_kind=np.where(df.planner == "A", "compiled/B", "worker RSS"))
    t = ev.summary_table(mixed, "full")
    assert t.loc["A", "Time (s, batch/B)"] == pytest.approx(0.015) and np.isnan(t.loc["A", "Time (s, per problem)"])
    assert t.loc["B", "Time (s, per problem)"] == pytest.approx(0.025) and np.isnan(t.loc["B", "Time (s, batch/B)"])
    assert "Max memory (MB, worker RSS)" in t.columns
    fig_labels = {ev.tables.measured_label(mixed, "time", "Time (s)"), ev.tables.measured_label(df, "time", "Time (s)")}
    assert fig_labels == {"Time (s, batch/B or per problem)", "Time (s, per problem)"}


def test_intervals_only_where_values_vary():
    t = ev.summary_table(_df(), "full")
    row = {r.split("|")[1].strip(): [c.strip() for c in r.strip("|").split("|")] for r in ev.to_markdown(t).splitlines()[2:]}
    head = [c.strip() for c in ev.to_markdown(t).splitlines()[0].strip("|").split("|")]
    mem, dev, ok = head.index("Max memory (MB, compiled/B)"), head.index("Path deviation (%)"), head.index("Success rate (%)")
    assert row["A"][mem] == "1.50" and row["B"][ok] == "100.00"  # constant: the value alone
    assert row["A"][dev].startswith("15.00 [") and row["A"][ok].startswith("50.00 [")
    tex = ev.to_latex(t)
    assert "& 1.50 &" in tex and "& 1.50 {" not in tex and "15.00 {\\scriptsize [" in tex


def test_bootstrap_interval_matches_normal_theory():
    v = np.asarray(jax.random.normal(jax.random.key(1), (400,)), np.float64) * 2.0 + 5.0
    m, lo, hi = ev.bootstrap_mean(v, jax.random.key(2), n_boot=2000)
    se = v.std(ddof=1) / np.sqrt(v.size)
    assert m == pytest.approx(v.mean())
    assert hi - lo == pytest.approx(2 * 1.96 * se, rel=0.15)
    assert lo < m < hi


def test_markdown_and_latex():
    t = ev.summary_table(_df(), "II")
    md = ev.to_markdown(t)
    lines = md.strip().splitlines()
    assert lines[0].startswith("| planner") and "Success rate (%)" in lines[0] and set(lines[1]) <= {"|", "-"}
    assert "| A " in lines[2] and "15.00 [" in lines[2] and "50.00 [" in lines[2]
    tex = ev.to_latex(t, caption="x")
    assert tex.startswith("\\begin{table}") and "\\toprule" in tex and "Success rate (\\%)" in tex
    assert "15.00 {\\scriptsize [" in tex and tex.count("\\\\") == 3


def test_plots_written(tmp_path):
    from matplotlib.image import imread

    paths = ev.plot_metrics(_df(), tmp_path / "plots")
    names = {p.name for p in paths}
    assert {"bar_success.png", "bar_success.pdf", "violin_path_length.png", "bar_smoothness.pdf"} <= names
    for p in paths:
        assert p.stat().st_size > 1000
    img = imread(tmp_path / "plots" / "bar_path_deviation.png")
    assert img.ndim == 3 and img.shape[0] > 100
    occ = np.zeros((12, 12), bool)  # the size of the bench CLI test's maps: its picture's plan compiles once
    occ[2:6, 4] = True
    p = make_problems(occ, np.array([3, 1]), np.array([3, 7]))
    planner = ev.resolve_planners(["dijkstra"])[0][1]
    r = planner.plan(jax.random.key(0), p)
    fig = ev.plot_run(p, r, 0, title="dijkstra")
    (png,) = ev.save_figure(fig, tmp_path / "run", ("png",))
    assert imread(png).shape[0] > 100


def test_plot_metrics_dpi_sets_the_png_size(tmp_path):
    from matplotlib.image import imread

    for dpi in (50, 100):
        (png,) = ev.plot_metrics(_df(), tmp_path / str(dpi), metrics=["success"], formats=("png",), dpi=dpi)
        assert imread(png).shape[0] == round(3.4 * dpi)  # the bar plot is 3.4 inches high


def test_ompl_log_reads_with_ompl_script(tmp_path):
    from ompl.tools import readBenchmarkLog

    df = _df()
    log = ev.to_ompl_log(df, tmp_path / "bench.log", experiment="my experiment", provenance=ev.provenance(seeds={"seed": 7}))
    db = tmp_path / "bench.db"
    readBenchmarkLog(str(db), [str(log)], False)
    con = sqlite3.connect(db)
    (name, seed, runcount, version) = con.execute("SELECT name, seed, runcount, version FROM experiments").fetchone()
    assert name == "my_experiment" and seed == "7" and runcount == 4 and version.startswith("pbjax")
    planners = dict(con.execute("SELECT id, name FROM plannerConfigs").fetchall())
    assert sorted(planners.values()) == ["A", "B"]
    rows = con.execute(
        "SELECT plannerid, correct_solution, solved, approximate_solution, solution_difference, solution_length, "
        "path_deviation, graph_states, family, problem FROM runs ORDER BY id"
    ).fetchall()
    assert len(rows) == 8
    got = pd.DataFrame(rows, columns=["pid", "correct", "solved", "approx", "diff", "length", "dev", "states", "family", "problem"])
    got["planner"] = got.pid.map(planners)
    assert list(got.correct) == [int(x) for x in df.success]
    assert list(got.states) == list(df.expansions) and list(got.family) == list(df.family)
    assert np.allclose(got.length, df.path_length) and np.allclose(got["diff"], df.distance_left)
    assert got.dev.isna().sum() == 2  # NaN deviation of failed runs -> NULL
    a = got[got.planner == "A"]
    assert list(a.solved) == [1, 1, 1, 0] and list(a.approx) == [0, 0, 1, 0]


def test_random_pairs_connected_and_dataset_analysis():
    rng = np.random.default_rng(3)
    occ = rng.random((3, 12, 12)) < 0.3
    occ[:, 0, 0] = False
    base = make_problems(occ, np.zeros((3, 2), int), np.zeros((3, 2), int), families=("f",))
    p = ev.random_pairs(base, jax.random.key(4), 4)
    assert p.batch_size == 12 and list(np.asarray(p.map_id)) == [0] * 4 + [1] * 4 + [2] * 4
    occ_r, s, g = np.asarray(p.occupancy), np.asarray(p.start), np.asarray(p.goal)
    # the 4 pairs on a map share its row of the map table
    assert p.num_maps == 3 and list(np.asarray(p.map_index)) == [0] * 4 + [1] * 4 + [2] * 4
    np.testing.assert_array_equal(occ_r, occ[np.repeat(np.arange(3), 4)])
    want = [ref_optimal(occ_r[i], s[i], g[i]) for i in range(12)]
    for i in range(12):
        assert not occ_r[i][tuple(s[i])] and not occ_r[i][tuple(g[i])]
        assert not np.array_equal(s[i], g[i]) and np.isfinite(want[i])
    stats = ev.training_dataset_analysis(p)
    assert np.allclose(stats.obstacle_ratio, occ_r.reshape(12, -1).mean(1))
    assert np.allclose(stats.euclidean_distance, np.linalg.norm(g - s, axis=1))
    assert np.allclose(stats.optimal_distance, want, rtol=1e-5)
    assert stats.solvable.all() and stats.astar_success.all()
    assert (stats.path_steps >= np.ceil(np.abs(g - s).max(axis=1))).all()
    assert ((stats.astar_search_space > 0) & (stats.astar_search_space <= 100)).all()
    summ = ev.summarise_dataset(stats)
    assert summ.loc["f", "solvable_share"] == 100.0 and summ.loc["f", "problems"] == 12


def test_simple_and_complex_analysis():
    # the same families / size as the CLI test, so the generator compiles once per session
    df = ev.simple_analysis(["dijkstra"], key=0, families=("uniform", "house"), n=3, shape=(12, 12))
    assert len(df) == 6 and list(dict.fromkeys(df.family)) == ["uniform", "house"] and df.success.all()
    occ = np.zeros((2, 12, 12), bool)
    occ[1, 3:9, 6] = True
    maps = make_problems(occ, np.zeros((2, 2), int), np.zeros((2, 2), int), map_names=("open", "wall"))
    cx = ev.complex_analysis(["dijkstra"], maps, key=1, k=3)
    assert len(cx) == 6 and cx.success.all() and list(cx.map_name) == ["open"] * 3 + ["wall"] * 3
    assert (cx.path_deviation.abs() < 1e-9).all()  # Dijkstra is optimal on every random pair


def _bench(argv):
    parser = argparse.ArgumentParser(prog="pbjax")
    bench_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["bench"] + argv)
    return args.func(args)


def test_bench_cli(tmp_path, capsys):
    out = tmp_path / "res"
    rc = _bench(["--planners", "dijkstra,wavefront", "--families", "uniform,house", "--n", "3", "--shape", "12x12", "--out", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "| planner" in text and "Path deviation (%)" in text and "| wavefront" in text
    for name in ("results.csv", "results.provenance.json", "table.md", "table.tex", "ompl.log", "plots/bar_success.png",
                 "plots/violin_path_length.pdf", "plots/run.png"):
        assert (out / name).exists(), name
    df = pd.read_csv(out / "results.csv")
    assert len(df) == 12 and set(df.planner) == {"dijkstra", "wavefront"}
    assert set(df.movement) == {"8-connected, no corner cutting, Euclidean"}  # each planner's own model
    with pytest.raises(SystemExit, match="--n"):
        _bench(["--n", "0", "--out", str(out)])
