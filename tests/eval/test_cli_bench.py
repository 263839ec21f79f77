"""``pbjax bench`` on real map files: maps and pairs chosen per map, planner options, arguments
checked before any work. Oracles: the MovingAI scenario files (read here line by line), the
registry's movement descriptions, and hand-written broken files."""

import json
import time

import numpy as np
import pandas as pd
import pytest

import pbjax.eval
from pbjax.cli import main
from pbjax.maps import select


def _scen_table(path):
    """``{line number: (start (row, col), goal (row, col), optimal)}`` read straight from a .scen."""
    out = {}
    with open(path) as f:
        for i, raw in enumerate(f, start=1):
            parts = raw.split()
            if i == 1 or len(parts) != 9:
                continue
            sx, sy, gx, gy = map(int, parts[4:8])
            out[i] = ((sy, sx), (gy, gx), float(parts[8]))
    return out


@pytest.fixture
def dao(data):
    return data / "movingai" / "games" / "dao"


class _Stop(Exception):
    pass


@pytest.fixture
def no_work(monkeypatch):
    """Fails the test if the CLI starts loading maps or benchmarking."""

    def boom(*a, **k):
        raise AssertionError("work started before the arguments were checked")

    monkeypatch.setattr(select, "load_selected", boom)
    monkeypatch.setattr(pbjax.eval, "benchmark", boom)
    monkeypatch.setattr(pbjax.eval, "generate_families", boom)


@pytest.fixture
def captured(monkeypatch):
    """Stops ``pbjax bench`` at the benchmark call and returns what it was given."""
    got = {}

    def fake(planners, problems, **kw):
        got.update(planners=planners, problems=problems, **kw)
        raise _Stop

    monkeypatch.setattr(pbjax.eval, "benchmark", fake)
    return got


def _link(folder, src, names):
    folder.mkdir(exist_ok=True)
    for name in names:
        (folder / name).symlink_to(src / name)


def test_pairs_per_map_from_their_scenarios(dao, tmp_path):
    """--maps A B --pairs 3: 3 runs on each map, each a line of that map's .scen (optimum known)."""
    out = tmp_path / "res"
    argv = ["bench", "--maps", str(dao / "ost003d.map"), str(dao / "arena2.map"), "--pairs", "3", "--planners", "dijkstra",
            "--no-plots", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    df = pd.read_csv(out / "results.csv")
    assert df.groupby("map_name").size().to_dict() == {"ost003d.map": 3, "arena2.map": 3}
    prov = json.loads((out / "results.provenance.json").read_text())
    lines = prov["generator"]["selection"]["scenario_lines"]
    for name in ("ost003d.map", "arena2.map"):
        table = _scen_table(dao / f"{name}.scen")
        chosen = lines[name]
        assert len(set(chosen)) == 3 and set(chosen) <= set(table)
        want = np.array([table[i][2] for i in chosen])
        rows = df[df.map_name == name]
        # the exact optimum the metrics compute on each problem is the scenario's stated one,
        # and Dijkstra reaches it
        np.testing.assert_allclose(rows.optimal, want, rtol=1e-5)
        np.testing.assert_allclose(rows.path_length, want, rtol=1e-5)
    assert rows.success.all()


def test_n_counts_maps_of_a_sorted_folder_and_reads_only_those(dao, tmp_path, captured, capsys):
    folder = tmp_path / "maps"
    _link(folder, dao, ["ost003d.map", "ost003d.map.scen", "den520d.map", "den520d.map.scen"])
    (folder / "zz_broken.map").write_text("type octile\nheight 2\nwidth 2\nmap\n..\n")  # one row short, sorted last
    argv = ["bench", "--maps", str(folder), "--n", "2", "--pairs", "2", "--planners", "dijkstra", "--quiet",
            "--out", str(tmp_path / "res")]
    with pytest.raises(_Stop):
        main(argv)
    p = captured["problems"]
    # sorted by path: den520d, ost003d (zz_broken not read); 2 pairs on each, maps held once
    assert p.batch_size == 4 and p.num_maps == 2
    assert [p.map_name_of(i) for i in range(4)] == ["den520d.map"] * 2 + ["ost003d.map"] * 2
    assert captured["generator"]["selection"]["files"] == [str(folder / "den520d.map"), str(folder / "ost003d.map")]
    # without --pairs, every scenario line of the first map
    captured.clear()
    with pytest.raises(_Stop):
        main(argv[:3] + ["--n", "1"] + argv[7:])
    assert captured["problems"].batch_size == len(_scen_table(dao / "den520d.map.scen"))
    # asking for the third map reads the broken file, and the error names it and its line
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(argv[:4] + ["3"] + argv[5:])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "zz_broken.map:6" in err and "Traceback" not in err


def test_map_choice_is_seeded_per_map(dao):
    files = select.map_files([dao / "ost003d.map", dao / "den520d.map"])
    _, a = select.load_selected(files, pairs=4, seed=0)
    _, b = select.load_selected(files[1:], pairs=4, seed=0)
    _, c = select.load_selected(files[1:], pairs=4, seed=1)
    lines = a["scenario_lines"]["den520d.map"]
    assert lines == b["scenario_lines"]["den520d.map"] == sorted(lines)  # independent of the other maps
    assert lines != c["scenario_lines"]["den520d.map"]


def test_ros_yaml_and_houseexpo_json_with_a_planner_option(data, tmp_path):
    """Formats without scenarios get seeded pairs; --option reaches the planner and the provenance."""
    ros = data / "ros_maps" / "navigation2" / "testmap.yaml"  # 10 x 10 and 38 x 55: one 64 x 64 compile
    house = data / "houseexpo" / "empty.json"
    out = tmp_path / "res"
    argv = ["bench", "--maps", str(ros), str(house), "--pairs", "2", "--planners", "dijkstra", "--option",
            "dijkstra.connectivity=4", "--no-plots", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    df = pd.read_csv(out / "results.csv")
    assert df.groupby("map_name").size().to_dict() == {"testmap": 2, "empty": 2}
    assert set(df.family) == {"ros", "houseexpo"}
    assert set(df.planner_movement) == {"4-connected, no corner cutting, Euclidean"}  # the planner was built with the option
    assert df.success.all()
    prov = json.loads((out / "results.provenance.json").read_text())
    assert prov["generator"]["planner_options"] == {"dijkstra": {"connectivity": 4}}
    assert prov["generator"]["selection"]["pairs_from"] == {"testmap": "sampled", "empty": "sampled"}


def test_map_files_expands_folders_sorted_and_knows_every_format(data):
    files = select.map_files([data / "ros_maps", data / "houseexpo", data / "voxel3d" / "Simple.3dmap.3dscen"])
    kinds = [f.kind for f in files]
    assert kinds.count("ros") == 10 and kinds.count("houseexpo") == 3 and kinds[-1] == "voxel"
    ros = [f.path for f in files if f.kind == "ros"]
    assert ros == sorted(ros) and all(p.suffix == ".yaml" for p in ros)
    assert files[-1].path.name == "Simple.3dmap" and files[-1].scenario.name == "Simple.3dmap.3dscen"
    dao = select.map_files(data / "movingai" / "games" / "dao")
    assert len(dao) == 10 and all(f.scenario is not None for f in dao)


@pytest.mark.parametrize(
    "extra, names",
    [
        (["--chunk-size", "0"], "--chunk-size"),
        (["--chunk-size", "-3"], "--chunk-size"),
        (["--n", "0"], "--n"),
        (["--pairs", "-1"], "--pairs"),
        (["--trials", "0"], "--trials"),
        (["--seed", "-1"], "--seed"),
        (["--option", "dijkstra"], "--option: expected PLANNER.KEY=VALUE"),
        (["--option", "astar.connectivity=4"], "'astar' is not in --planners"),
        (["--option", "dijkstra.colour=4"], "--option dijkstra.colour=4: planner 'dijkstra'"),
        (["--option", "dijkstra.connectivity=5"], "--option dijkstra.connectivity=5: connectivity"),
        (["--planners", "dijkstra,nosuch"], "--planners"),
        (["--maps", "MISSING.map"], "--maps"),
        (["--maps", "FILE"], "--maps"),
        (["--maps", "ROS"], "--pairs"),  # a ROS map has no pairs of its own
        (["--maps", "ROS", "VOXEL", "--pairs", "1"], "--maps"),  # 2D and 3D together
        (["--maps", "ROS", "--pairs", "1", "--planners", "bug1", "--dims", "3"], None),  # fine: --dims is for generated maps
        (["--dims", "3", "--planners", "bug1"], "--planners"),  # bug1 is 2D only
        (["--out", "FILE"], "--out"),
        (["--out", "FILE/sub"], "--out"),
    ],
)
def test_bad_bench_arguments_fail_fast_naming_the_argument(extra, names, data, tmp_path, capsys, no_work):
    (tmp_path / "file.txt").write_text("x")
    sub = {"FILE": str(tmp_path / "file.txt"), "ROS": str(data / "ros_maps" / "navigation_tutorials" / "lse_arena.yaml"),
           "VOXEL": str(data / "voxel3d" / "Simple.3dmap")}
    extra = [next((v + a[len(k):] for k, v in sub.items() if a.startswith(k)), a) for a in extra]
    argv = ["bench", "--planners", "dijkstra", "--out", str(tmp_path / "res"), "--quiet"]
    t0 = time.perf_counter()
    if names is None:
        with pytest.raises(AssertionError, match="work started"):
            main(argv + extra)
        return
    with pytest.raises(SystemExit) as e:
        main(argv + extra)
    assert time.perf_counter() - t0 < 5
    err = capsys.readouterr().err
    assert e.value.code == 2 and names in err and "Traceback" not in err, err


def test_a_dataset_contributes_its_maps_in_order(tmp_path):
    from pbjax import maps
    from pbjax.types import make_problems

    occ = np.zeros((3, 8, 8), bool)
    occ[1, 2:6, 4] = True
    occ[2, 0, 5] = True  # three different maps (the dataset file stores equal maps once)
    start = np.array([[0, 0], [1, 1], [2, 2]])
    goal = np.array([[7, 7], [6, 6], [5, 1]])
    maps.save_problems(tmp_path / "d.npz", make_problems(occ, start, goal))
    p, info = select.load_selected(select.map_files(tmp_path), n=2)
    assert p.batch_size == 2 and info["pairs_from"] == {"map0": "dataset", "map1": "dataset"}
    # 2D maps are padded, blocked, to multiples of 64; the extent keeps their size
    np.testing.assert_array_equal(np.asarray(p.occupancy)[:, :8, :8], occ[:2])
    assert np.asarray(p.occupancy)[:, 8:, :].all() and (np.asarray(p.extent) == 8).all()
    np.testing.assert_array_equal(np.asarray(p.goal), goal[:2])
    p, _ = select.load_selected(select.map_files(tmp_path), n=3, pairs=2)
    assert p.batch_size == 6 and p.num_maps == 3
    np.testing.assert_array_equal(np.asarray(p.maps)[:, :8, :8], occ)


def test_timing_reaches_the_benchmark(dao, tmp_path, captured, capsys):
    argv = ["bench", "--maps", str(dao / "ost003d.map"), "--pairs", "1", "--planners", "dijkstra", "--quiet",
            "--out", str(tmp_path / "res")]
    with pytest.raises(_Stop):
        main(argv)
    assert captured["timing"] == "batch"
    captured.clear()
    with pytest.raises(_Stop):
        main(argv + ["--timing", "per_problem"])
    assert captured["timing"] == "per_problem"
    with pytest.raises(SystemExit) as e:
        main(argv + ["--timing", "sometimes"])
    assert e.value.code == 2 and "--timing" in capsys.readouterr().err


def test_an_out_folder_of_another_run_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    out = tmp_path / "res"
    # uniform maps of the size and number the bench CLI test in test_reports generates: in a full
    # run the generator's compile comes from the shared cache
    base = ["bench", "--families", "uniform", "--n", "3", "--shape", "12x12", "--quiet", "--no-plots", "--out", str(out)]
    assert main(base + ["--planners", "dijkstra"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())["config"]
    assert manifest["planners"] == ["dijkstra"]

    def boom(*a, **k):
        raise AssertionError("work started before the arguments were checked")

    monkeypatch.setattr(pbjax.eval, "benchmark", boom)
    monkeypatch.setattr(pbjax.eval, "generate_families", boom)
    for extra, said in [(["--planners", "astar"], "planners"), (["--planners", "dijkstra", "--trials", "2"], "trials"),
                        (["--planners", "dijkstra", "--n", "4"], "n_per_family"),
                        (["--planners", "dijkstra", "--option", "dijkstra.connectivity=4"], "planner_options")]:
        with pytest.raises(SystemExit) as e:
            main(base[:3] + base[5:] + extra if "--n" in extra else base + extra)
        err = capsys.readouterr().err
        assert e.value.code == 2 and "different run" in err and said in err and str(out) in err, err
    with pytest.raises(AssertionError, match="work started"):  # the same run again may resume
        main(base + ["--planners", "dijkstra"])
