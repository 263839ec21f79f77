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
    with pytest.raises(SystemExit, match="no such file"):
        main(["maps", "show", str(tmp_path / "missing.npz")])
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["maps", "generate", "--family", "castle", "--n", "2", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert "castle" in err and "house" in err and "Traceback" not in err


def test_planners_lists_registry(capsys):
    assert main(["planners"]) == 0
    text = capsys.readouterr().out
    for name in ("dijkstra", "astar", "wavefront"):
        assert name in text
