"""The README's code runs as written: the quick start (on a smaller batch) and the custom planner."""

import re
import sys
import types
from pathlib import Path

import numpy as np

import pbjax
import pbjax.eval
from pbjax import planners

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.S)


def _block(marker: str) -> str:
    hits = [b for b in BLOCKS if marker in b]
    assert len(hits) == 1, f"README: expected one python block containing {marker!r}"
    return hits[0]


def test_quick_start_runs(tmp_path, monkeypatch, capsys):
    code = _block("maps.generate(")
    assert "1000" in code
    monkeypatch.chdir(tmp_path)
    exec(compile(code.replace("1000", "24"), "README quick start", "exec"), {})
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("1.0 ")  # every generated problem is solved by A*
    assert "dijkstra" in out and (tmp_path / "house0.png").stat().st_size > 0


def test_custom_planner_section(monkeypatch):
    code = _block("class StraightLine")
    mod = types.ModuleType("my_planners")
    monkeypatch.setitem(sys.modules, "my_planners", mod)
    try:
        exec(compile(code, "my_planners.py", "exec"), mod.__dict__)
        assert "straight_line" in planners.names()
        occ = np.zeros((2, 8, 8), bool)
        occ[1, 1:7, 4] = True  # a wall between start and goal on map 1 only
        p = pbjax.make_problems(occ, np.array([[4, 0], [4, 0]], np.int32), np.array([[4, 7], [4, 7]], np.int32))
        r = planners.make("straight_line").plan(None, p)
        m = pbjax.eval.metrics(p, r)
        assert np.asarray(m["success"]).tolist() == [True, False]
        assert abs(float(m["path_length"][0]) - 7.0) < 1e-6
        assert np.isnan(float(m["search_space"][0]))  # no visited set -> NaN, not 0
    finally:
        planners.unregister("straight_line")


def test_training_config_example_loads(tmp_path):
    from pbjax.moves import MOVINGAI
    from pbjax.train.config import load_config

    blocks = re.findall(r"```toml\n(.*?)```", README, flags=re.S)
    assert len(blocks) == 1, "README: expected one toml block (the training config example)"
    path = tmp_path / "my.toml"
    path.write_text(blocks[0])
    cfg = load_config(path)
    assert (cfg.model.name, cfg.model.k, cfg.optim.learning_rate) == ("vin", 64, 3e-3)
    assert (cfg.data.shape, cfg.schedule.epochs, cfg.schedule.init_from) == ((32, 32), 8, "")
    assert cfg.movement.corner_cutting is False and cfg.movement.resolve(2) == MOVINGAI.resolve(2)
