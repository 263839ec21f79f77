"""Rendering: the drawn image encodes blocked / visited / free cells, PNGs are written."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from pbjax import PlanResult, make_problems, viz  # noqa: E402


def _problems():
    occ = np.zeros((2, 6, 8), bool)
    occ[:, 2, 1:7] = True
    start = np.array([[0, 0], [0, 0]], np.int32)
    goal = np.array([[5, 7], [5, 0]], np.int32)
    return make_problems(occ, start, goal, families=("test",))


def test_draw_2d_colours_cells():
    p = _problems()
    visited = np.zeros((2, 6, 8), bool)
    visited[0, 0, :] = True
    path = np.array([[[0, 0], [1, 0], [2, 0], [3, 0], [4, 0], [5, 0]]] * 2, np.float32)
    res = PlanResult(path, np.array([6, 6], np.int32), visited, np.array([8, 8], np.int32))
    fig = viz.render(p, 0, result=res)
    img = fig.axes[0].images[0].get_array()
    assert img.shape == (6, 8, 3)
    blocked, free, seen = img[2, 3], img[4, 4], img[0, 5]
    assert blocked.sum() < 1.0 and np.allclose(free, 1.0) and not np.allclose(seen, free)
    line = fig.axes[0].lines[0]
    assert np.allclose(line.get_ydata(), [0, 1, 2, 3, 4, 5])  # rows on the y axis
    matplotlib.pyplot.close(fig)


def test_render_grid_and_save(tmp_path):
    p = _problems()
    out = viz.save_png(viz.render_grid(p), tmp_path / "sub" / "grid.png")
    data = matplotlib.image.imread(out)
    assert data.ndim == 3 and data.shape[0] > 50
    with pytest.raises(IndexError, match="index"):
        viz.render(p, 5)


def test_render_3d(tmp_path):
    occ = np.zeros((1, 4, 4, 4), bool)
    occ[0, 1, 1, 1] = True
    p = make_problems(occ, np.zeros((1, 3), np.int32), np.full((1, 3), 3, np.int32))
    out = viz.save_png(viz.render(p, 0), tmp_path / "v.png")
    assert out.stat().st_size > 1000
