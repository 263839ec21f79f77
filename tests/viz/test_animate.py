"""pbjax.viz.animate and ``pbjax show``: frame plans against hand-computed thresholds, frame
pixels classified against the planner's own trace (a pixel is search-coloured exactly where the
cell was settled by that frame's step), bounded frame counts on a 512x512 map, 3D, bad input."""

from __future__ import annotations

import shutil

import jax
import numpy as np
import pytest
from PIL import Image

from pbjax import maps, planners, viz
from pbjax.cli import main
from pbjax.types import make_problems
from pbjax.viz.animate import frame_image, search_thresholds


def test_search_thresholds_hand_computed():
    np.testing.assert_array_equal(search_thresholds(10, 4), [2, 4, 7, 9])
    np.testing.assert_array_equal(search_thresholds(3, 60), [0, 1, 2])
    assert len(search_thresholds(0, 5)) == 0
    t = search_thresholds(262144, 60)
    assert len(t) == 60 and t[-1] == 262143 and np.all(np.diff(t) > 0)
    with pytest.raises(ValueError, match="search_frames"):
        search_thresholds(5, 0)


def test_frame_image_colours_exactly_the_settled_cells():
    rng = np.random.default_rng(0)
    occ = rng.random((9, 11)) < 0.2
    step = np.where(occ | (rng.random(occ.shape) < 0.3), -1, 0)
    free = np.argwhere(step == 0)
    step[tuple(free.T)] = rng.permutation(len(free))
    img = frame_image(occ, step, upto=20, since=15, total=len(free))
    white = np.all(img == 1.0, -1)
    dark = np.all(np.isclose(img, [0.15, 0.15, 0.2]), -1)
    want = (step >= 0) & (step <= 20)
    np.testing.assert_array_equal(dark, occ)
    np.testing.assert_array_equal(~white & ~dark, want)
    front = np.all(np.isclose(img, [1.0, 0.8, 0.2]), -1)
    np.testing.assert_array_equal(front, want & (step > 15))


def gif_frames(path):
    im = Image.open(path)
    out = []
    for k in range(im.n_frames):
        im.seek(k)
        out.append(np.asarray(im.convert("RGB")))
    return out


def test_animate_2d_frames_follow_the_trace(tmp_path):
    p = maps.generate("block", jax.random.key(1), 1, shape=(16, 16))
    r = planners.make("astar", trace=True).plan(None, p)
    n = int(r.expansions[0])
    out = viz.animate(p, 0, r, tmp_path / "a.gif", planner="astar", search_frames=6, path_frames=5, hold_frames=2, size=160)
    frames = gif_frames(out)
    thr = search_thresholds(n, 6)
    plen = int(r.path_len[0])
    assert len(frames) == len(thr) + min(plen, 5)  # every frame differs from the one before
    im = Image.open(out)
    im.seek(len(frames) - 1)
    assert abs(im.info["duration"] - 3 * 1000 / 15) <= 10  # held 2 frames longer (GIF stores centiseconds)
    s, bar = 10, 16  # 160 px / 16 cells; the status bar above the map
    trace = np.asarray(r.extras["trace"][0])
    occ = np.asarray(p.map_of(0))
    start, goal = np.asarray(p.start[0]), np.asarray(p.goal[0])
    for k, upto in enumerate(thr):
        px = frames[k][bar + s // 2 :: s, s // 2 :: s][:16, :16].astype(int)  # cell centres
        searched = ~np.all(px > 245, -1) & ~occ
        markers = np.zeros_like(occ)
        for c in (start, goal):
            markers[c[0], c[1]] = True
        want = (trace >= 0) & (trace <= upto)
        np.testing.assert_array_equal(searched[~markers], want[~markers])
    # the last frame shows the path: its waypoints' pixels are red
    path = np.asarray(r.path[0, 1 : plen - 1]).astype(int)
    last = frames[-1]
    red = [tuple(last[bar + q[0] * s + s // 2, q[1] * s + s // 2]) for q in path]
    assert all(abs(c[0] - 214) < 10 and c[1] < 60 for c in red)


def test_animate_bounds_frames_on_a_512_map(tmp_path):
    occ = np.random.default_rng(2).random((512, 512)) < 0.2
    occ[0, :] = occ[:, -1] = False  # a free corridor along two edges: the goal is reachable
    p = make_problems(occ, np.array([0, 0]), np.array([511, 511]))
    r = planners.make("astar", trace=True).plan(None, p)
    assert int(r.expansions[0]) > 1000
    out = viz.animate(p, 0, r, tmp_path / "big.gif", search_frames=12, path_frames=4, hold_frames=1)
    im = Image.open(out)
    assert im.n_frames == 12 + 4
    assert im.size == (512, 512 + 16)  # one pixel per cell


def test_animate_without_a_trace_and_3d(tmp_path):
    p = maps.generate("block", jax.random.key(3), 1, shape=(16, 16))
    r = planners.make("astar").plan(None, p)  # no trace: the visited cells in one frame
    im = Image.open(viz.animate(p, 0, r, tmp_path / "v.gif", path_frames=3, hold_frames=0))
    assert im.n_frames == 1 + min(3, int(r.path_len[0]))
    p3 = maps.generate("block", jax.random.key(3), 1, shape=(8, 8, 8))
    r3 = planners.make("astar", trace=True).plan(None, p3)
    im3 = Image.open(viz.animate(p3, 0, r3, tmp_path / "c.gif", search_frames=3, path_frames=2, hold_frames=0, size=160))
    assert im3.n_frames == min(3, int(r3.expansions[0])) + min(2, int(r3.path_len[0]))


def test_animate_mp4(tmp_path):
    if shutil.which("ffmpeg") is None:
        pytest.skip("MP4 output needs ffmpeg: apt-get install ffmpeg")
    p = make_problems(np.zeros((6, 6), bool), np.array([0, 0]), np.array([5, 5]))
    r = planners.make("astar", trace=True).plan(None, p)
    out = viz.animate(p, 0, r, tmp_path / "a.mp4", size=64)
    assert out.stat().st_size > 100


def test_animate_bad_input(tmp_path):
    p = make_problems(np.zeros((6, 6), bool), np.array([0, 0]), np.array([5, 5]))
    r = planners.make("astar", trace=True).plan(None, p)
    with pytest.raises(ValueError, match="out"):
        viz.animate(p, 0, r, tmp_path / "a.png")
    with pytest.raises(ValueError, match="search_frames"):
        viz.animate(p, 0, r, tmp_path / "a.gif", search_frames=0)
    with pytest.raises(IndexError, match="index"):
        viz.animate(p, 3, r, tmp_path / "a.gif")
    with pytest.raises(TypeError, match="result"):
        viz.animate(p, 0, None, tmp_path / "a.gif")


def test_show_cli(tmp_path, capsys):
    out = tmp_path / "a.gif"
    assert main(["show", "--planner", "astar", "--family", "house", "--seed", "3", "--shape", "32x32",
                 "--search-frames", "5", "--out", str(out)]) == 0
    assert "expansions" in capsys.readouterr().out
    assert Image.open(out).n_frames > 5
    with pytest.raises(SystemExit) as e:
        main(["show", "--planner", "astar", "--out", str(tmp_path / "a.txt")])
    assert e.value.code == 2
    assert "--out" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["show", "--planner", "nope", "--out", str(out)])
    assert "--planner" in capsys.readouterr().err
