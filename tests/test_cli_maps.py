"""The ``pbjax`` command: maps generate / show, planners, bad arguments."""

import numpy as np
import pytest

from pbjax import maps
from pbjax.cli import main


def test_maps_generate_then_show(tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["maps", "generate", "--family", "block", "--n", "6", "--seed", "3", "--shape", "16x16", "--out", str(out)]) == 0
    files = sorted(out.glob("*.npz"))
    assert len(files) == 1 and sorted(out.glob("*.png"))
    problems, meta = maps.load_problems(files[0])
    assert problems.batch_size == 6 and problems.shape == (16, 16)
    assert meta["generator"]["seed"] == 3
    assert meta["generator"]["movement"] == {"connectivity": None, "corner_cutting": False, "unit_cost": False}
    again = maps.generate("block", __import__("jax").random.key(3), 6, shape=(16, 16))
    np.testing.assert_array_equal(np.asarray(again.occupancy), np.asarray(problems.occupancy))
    capsys.readouterr()
    assert main(["maps", "show", str(files[0]), "--out", str(tmp_path / "show.png")]) == 0
    text = capsys.readouterr().out
    assert "6 problems" in text and "(16, 16)" in text
    assert (tmp_path / "show.png").stat().st_size > 0


def test_maps_show_external(data, tmp_path, capsys):
    f = data / "movingai" / "games" / "dao" / "den520d.map"
    assert main(["maps", "show", str(f), "--n", "2", "--out", str(tmp_path / "d.png")]) == 0
    assert "2 problems" in capsys.readouterr().out


def test_bad_arguments(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["maps", "generate", "--family", "house", "--shape", "64y", "--out", str(tmp_path)])
    assert "--shape" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["maps", "show", str(tmp_path / "missing.npz")])
    assert e.value.code == 2 and "no such file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["maps", "generate", "--family", "castle", "--n", "2", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert "castle" in err and "house" in err and "Traceback" not in err


def test_planners_lists_registry(capsys):
    assert main(["planners"]) == 0
    text = capsys.readouterr().out
    for name in ("dijkstra", "astar", "wavefront"):
        assert name in text


@pytest.fixture
def npz(tmp_path_factory):
    """A generated dataset of 3 problems (16 x 16)."""
    out = tmp_path_factory.mktemp("gen")
    assert main(["maps", "generate", "--family", "uniform", "--n", "3", "--shape", "16x16", "--out", str(out)]) == 0
    return next(out.glob("*.npz"))


def test_show_index_out_of_range_names_index_and_count(npz, tmp_path, capsys):
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(["maps", "show", str(npz), "--index", "99", "--out", str(tmp_path / "a.png")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--index" in err and "99" in err and "3 problems" in err and "Traceback" not in err
    assert not (tmp_path / "a.png").exists()
    with pytest.raises(SystemExit) as e:
        main(["maps", "show", str(npz), "--index", "-1", "--out", str(tmp_path / "a.png")])
    assert e.value.code == 2 and "--index" in capsys.readouterr().err
    assert main(["maps", "show", str(npz), "--index", "2", "--out", str(tmp_path / "a.png")]) == 0
    assert (tmp_path / "a.png").stat().st_size > 0


def test_show_prints_the_path_it_wrote(npz, tmp_path, capsys):
    folder = tmp_path / "pics"
    folder.mkdir()
    capsys.readouterr()
    assert main(["maps", "show", str(npz), "--out", str(folder)]) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("picture: ")][0]
    written = line[len("picture: "):]
    assert written == str(folder / npz.with_suffix(".png").name)
    assert sorted(p.name for p in folder.iterdir()) == [npz.with_suffix(".png").name]
    assert main(["maps", "show", str(npz), "--out", str(tmp_path / "noext")]) == 0
    assert capsys.readouterr().out.strip().endswith(str(tmp_path / "noext.png")) and (tmp_path / "noext.png").exists()


@pytest.mark.parametrize(
    "argv, name",
    [
        (["maps", "generate", "--family", "block", "--n", "0", "--out", "OUT"], "--n"),
        (["maps", "generate", "--family", "block", "--seed", "-1", "--out", "OUT"], "--seed"),
        (["maps", "generate", "--family", "block", "--min-distance", "-2", "--out", "OUT"], "--min-distance"),
        (["maps", "generate", "--family", "block", "--out", "FILE"], "--out"),
        (["maps", "generate", "--family", "block", "--out", "FILE/sub"], "--out"),
        (["maps", "show", "NPZ", "--n", "0"], "--n"),
        (["maps", "show", "NPZ", "--out", "FILE/x.png"], "--out"),
    ],
)
def test_bad_maps_arguments_fail_before_work(argv, name, npz, tmp_path, capsys, monkeypatch):
    (tmp_path / "file.txt").write_text("x")

    def boom(*a, **k):
        raise AssertionError("work started before the arguments were checked")

    monkeypatch.setattr(maps, "generate", boom)
    monkeypatch.setattr(maps, "load_problems", boom)
    sub = {"OUT": str(tmp_path / "out"), "FILE": str(tmp_path / "file.txt"), "NPZ": str(npz)}
    argv = [next((v + a[len(k):] for k, v in sub.items() if a.startswith(k)), a) for a in argv]
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and name in err and "Traceback" not in err, err
