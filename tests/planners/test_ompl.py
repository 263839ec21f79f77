"""OMPL side path: every registered sampling planner against the independent checkers.

Oracles: ``pbjax.moves.continuous_path_is_legal`` / ``segment_cells`` (plain numpy supercover,
written independently of the adapter's exact grid walk), hand-built maps whose answer is
known (open, walled, corner-pinched), and wall-clock bounds.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import jax
import numpy as np
import pytest

import pbjax
from pbjax.moves import continuous_path_is_legal, segment_cells
from pbjax.planners import make, names
from pbjax.planners._grid import ExactGrid, segment_cells_many, visited_cells
from pbjax.planners.ompl import available_planners, problem_seeds, solve_chunk
from pbjax.types import validate_result

MAIN = ["rrt", "rrt_star", "rrt_connect", "prm", "sprm_ompl", "rt_ompl"]
OMPL_IDS = sorted(available_planners())
ALL = sorted(names(backend="ompl"))


def _gap_map(h=24, w=24):
    """A wall down the middle with one 3-cell gap near the top; start left, goal right."""
    occ = np.zeros((h, w), bool)
    occ[:, w // 2] = True
    occ[1:4, w // 2] = False
    return occ


def _problems(occ, starts, goals):
    occ = np.asarray(occ)
    b = len(starts)
    return pbjax.make_problems(np.broadcast_to(occ, (b,) + occ.shape).copy(), np.asarray(starts), np.asarray(goals))


def _easy(b=3):
    occ = _gap_map()
    return occ, _problems(occ, [[3, 3], [20, 2], [12, 5]][:b], [[20, 20], [3, 21], [12, 19]][:b])


def _legal(occ, res, problems, i, goal=True):
    return continuous_path_is_legal(
        occ, np.asarray(res.path[i]), int(res.path_len[i]), start=np.asarray(problems.start[i]), goal=np.asarray(problems.goal[i]) if goal else None
    )


# ------------------------------------------------------------------ registry and errors
def test_every_installed_ompl_planner_is_registered():
    assert {"rrt", "rrt_star", "rrt_connect", "prm"} <= set(OMPL_IDS)
    assert set(OMPL_IDS) | {"sprm_ompl", "rt_ompl"} <= set(ALL)
    for n in ALL:
        assert pbjax.planners.info(n).backend == "ompl" and pbjax.planners.info(n).family == "sampling"


def test_ompl_planners_follow_the_movingai_model():
    """Continuous paths are judged by supercover: every side-path planner says MOVINGAI."""
    from pbjax.moves import MOVINGAI
    from pbjax.planners.registry import movement_of

    for n in ALL:
        assert movement_of(make(n)) is MOVINGAI


def test_worker_module_imports_only_what_a_worker_solves_with():
    """The pool runs pbjax.planners._ompl_worker.solve_chunk; that module imports no JAX itself
    (numpy, OMPL, the grid geometry, and scipy's csgraph for the PRM roadmap query)."""
    import ast
    import inspect

    from pbjax.planners import _ompl_worker as W
    from pbjax.planners import ompl as O

    assert O.solve_chunk is W.solve_chunk and O.solve_chunk.__module__ == "pbjax.planners._ompl_worker"
    tree = ast.parse(inspect.getsource(W))
    mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert {m.split(".")[0] for m in mods} <= {"__future__", "ctypes", "dataclasses", "functools", "itertools", "math", "re",
                                               "time", "typing", "numpy", "ompl", "pbjax", "scipy", "gc"}, mods
    assert {m for m in mods if m.startswith("pbjax")} == {"pbjax.planners._grid"}, mods


def test_bad_name_and_parameters_give_clear_errors():
    with pytest.raises(KeyError, match="rrt_connect"):
        make("rrt_conect")
    with pytest.raises(TypeError, match=r"unknown parameter 'rang'.*range"):
        make("rrt", rang=3.0)
    with pytest.raises(TypeError, match="goal_bias.*number"):
        make("rrt", goal_bias="high")
    with pytest.raises(TypeError, match="max_nearest_neighbors.*int"):
        make("prm", max_nearest_neighbors=2.5)
    with pytest.raises(ValueError, match="mode"):
        make("rrt_star", mode="best")
    with pytest.raises(ValueError, match="time_limit and/or max_iterations"):
        make("rrt", time_limit=None, max_iterations=None)
    with pytest.raises(ValueError, match="max_iterations.*'auto'"):
        make("rrt", max_iterations="lots")
    with pytest.raises(ValueError, match="time_limit"):
        make("rrt", time_limit=-1)
    with pytest.raises(TypeError, match="unknown parameter 'range'"):
        make("sprm_ompl", range=2.0)


# ------------------------------------------------------------------ easy maps, legality
@pytest.mark.parametrize("name", ALL)
def test_every_planner_solves_easy_map_with_legal_paths(name):
    occ, p = _easy()
    res = make(name, time_limit=1.0, workers=1).plan(jax.random.key(0), p)
    validate_result(res, p)
    for i in range(p.batch_size):
        assert _legal(occ, res, p, i), (name, i, np.asarray(res.path[i, : int(res.path_len[i])]))
        assert bool(res.extras["exact"][i]) and not bool(res.extras["approximate"][i])
    # padding repeats the last waypoint
    L = res.path.shape[1]
    for i in range(p.batch_size):
        n = int(res.path_len[i])
        np.testing.assert_array_equal(np.asarray(res.path[i, n:]), np.broadcast_to(np.asarray(res.path[i, n - 1]), (L - n, 2)))


@pytest.mark.parametrize("name", ["rrt", "rrt_connect", "prm", "kpiece1", "lbkpiece1", "bkpiece1", "fmt", "rt_ompl", "sprm_ompl"])
def test_paths_on_cluttered_maps_are_legal(name):
    rng = np.random.default_rng(7)  # test data only
    occ = rng.random((6, 32, 32)) < 0.28
    occ[:, 1, 1] = occ[:, 30, 30] = False
    p = pbjax.make_problems(occ, np.tile([1, 1], (6, 1)), np.tile([30, 30], (6, 1)))
    res = make(name, time_limit=0.3, workers=1, simplify=name in ("rrt", "kpiece1")).plan(jax.random.key(1), p)
    for i in range(6):
        n = int(res.path_len[i])
        if n:  # exact or approximate: every segment must be legal under the reference
            assert continuous_path_is_legal(occ[i], np.asarray(res.path[i]), n, start=[1, 1]), (name, i)
        if bool(res.extras["exact"][i]):
            assert _legal(occ[i], res, p, i)
        assert bool(res.extras["path_checked"][i]) == (n > 0)


def test_claimed_solutions_are_rechecked():
    """AORRTC (OMPL 2.0.1) answers [goal, goal] when start and goal see each other: the
    adapter's re-check must not let any path it flags exact be illegal."""
    occ = np.zeros((12, 12), bool)
    p = _problems(occ, [[2, 2], [9, 1]], [[9, 9], [1, 10]])
    for name in ["aorrtc", "rrt_connect"]:
        res = make(name, time_limit=0.3, workers=1).plan(jax.random.key(0), p)
        for i in range(2):
            assert bool(res.extras["exact"][i]) == _legal(occ, res, p, i), name


def test_corner_pinch_is_not_crossed():
    """Free cells meeting only at a corner do not connect (DESIGN §3): the map is unsolvable.

    A sampling motion check at a resolution would slip through the shared corner.
    """
    occ = np.ones((9, 9), bool)
    occ[1:4, 1:4] = False  # room A
    occ[4:8, 4:8] = False  # room B touches A only at the corner of cells (3,3) and (4,4)
    p = _problems(occ, [[2, 2]], [[6, 6]])
    for name in ["rrt_connect", "rrt", "prm", "rt_ompl", "sprm_ompl"]:
        res = make(name, time_limit=0.3, workers=1).plan(jax.random.key(0), p)
        assert not bool(res.extras["exact"][0]), name
        if int(res.path_len[0]):
            assert continuous_path_is_legal(occ, np.asarray(res.path[0]), int(res.path_len[0]), start=[2, 2])
            assert np.linalg.norm(np.asarray(res.path[0, int(res.path_len[0]) - 1]) - [6, 6]) > 0.5


# ------------------------------------------------------------------ termination
def _walled():
    occ = np.zeros((20, 20), bool)
    occ[:, 10] = True
    return occ, _problems(occ, [[5, 3]], [[5, 16]])


@pytest.mark.parametrize("name", ["rrt", "rrt_star", "rrt_connect", "prm", "kpiece1", "fmt", "bit_star", "rt_ompl", "sprm_ompl"])
def test_unsolvable_map_fails_within_time_limit(name):
    occ, p = _walled()
    t = time.perf_counter()
    res = make(name, time_limit=0.2, workers=1, mode="full").plan(jax.random.key(0), p)
    assert time.perf_counter() - t < 0.2 + 2.0
    assert not bool(res.extras["exact"][0])
    n = int(res.path_len[0])
    if n:  # an approximate solution: kept, legal, and far from the goal
        assert bool(res.extras["approximate"][0]) or name in ("rt_ompl", "sprm_ompl")
        assert continuous_path_is_legal(occ, np.asarray(res.path[0]), n, start=[5, 3])
        assert np.linalg.norm(np.asarray(res.path[0, n - 1]) - [5, 16]) > 0.5
    else:
        np.testing.assert_array_equal(np.asarray(res.path[0, 0]), [5, 3])  # padded with the start


def test_iteration_budget_alone_terminates():
    occ, p = _walled()
    for name in ["rrt", "prm", "rt_ompl"]:
        res = make(name, time_limit=None, max_iterations=3000, workers=1).plan(jax.random.key(0), p)
        assert not bool(res.extras["exact"][0])
        assert 3000 <= int(res.extras["iterations"][0]) < 3000 + 1000, name
        assert float(res.extras["solve_time"][0]) < 5.0


def test_first_solution_vs_full_time():
    occ, p = _easy(1)
    first = make("rrt_star", time_limit=0.4, max_iterations=None, workers=1).plan(jax.random.key(0), p)
    full = make("rrt_star", time_limit=0.4, max_iterations=None, workers=1, mode="full").plan(jax.random.key(0), p)
    assert bool(full.extras["hit_time_limit"][0]) and not bool(first.extras["hit_time_limit"][0])
    assert float(first.extras["solve_time"][0]) < 0.2
    assert float(full.extras["solve_time"][0]) >= 0.35
    assert int(full.expansions[0]) > int(first.expansions[0])
    assert _legal(occ, full, p, 0)


def test_simplify_and_interpolate_are_recorded_and_legal():
    occ, p = _easy()
    plain = make("rrt", time_limit=1.0, workers=1).plan(jax.random.key(2), p)
    simp = make("rrt", time_limit=1.0, workers=1, simplify=True, interpolate=True).plan(jax.random.key(2), p)
    assert not np.asarray(plain.extras["simplified"]).any() and not np.asarray(plain.extras["interpolated"]).any()
    assert np.asarray(simp.extras["simplified"]).all() and np.asarray(simp.extras["interpolated"]).all()
    for i in range(p.batch_size):
        assert _legal(occ, simp, p, i)
        seg = np.linalg.norm(np.diff(np.asarray(simp.path[i, : int(simp.path_len[i])]), axis=0), axis=1)
        assert seg.max() <= 1.0 + 1e-3  # interpolated to about a cell (the goal may add a short hop)


# ------------------------------------------------------------------ seeds and parallelism
@pytest.mark.parametrize("name", ["rrt", "rrt_connect", "rrt_star", "kpiece1", "prm", "prm_star", "sprm_ompl", "rt_ompl"])
def test_same_seed_same_path(name):
    occ, p = _easy()
    pl = make(name, time_limit=1.0, workers=1)
    a = pl.plan(jax.random.key(5), p)
    b = pl.plan(jax.random.key(5), p)
    c = pl.plan(jax.random.key(6), p)
    np.testing.assert_array_equal(np.asarray(a.path), np.asarray(b.path))
    np.testing.assert_array_equal(np.asarray(a.extras["seed"]), np.asarray(problem_seeds(jax.random.key(5), 3)))
    assert not np.array_equal(np.asarray(a.extras["seed"]), np.asarray(c.extras["seed"]))
    assert not np.array_equal(np.asarray(a.path), np.asarray(c.path))


def test_result_depends_on_seed_not_on_worker_history():
    """OMPL's seed is process-global; the adapter reseeds before each problem, so a problem's
    path does not depend on what the worker solved before it."""
    occ, p = _easy()
    spec = make("rrt", time_limit=1.0).spec
    arrays = [np.asarray(x) for x in (p.occupancy, p.start, p.goal, p.extent)]
    seeds = np.asarray([11, 22, 33], np.uint64)
    after_others = solve_chunk(spec, *arrays, seeds)[2]
    alone = solve_chunk(spec, *(x[2:] for x in arrays), seeds[2:])[0]
    np.testing.assert_array_equal(after_others["path"], alone["path"])


def test_process_pool_matches_in_process():
    occ, p = _easy()
    serial = make("rrt_connect", time_limit=1.0, workers=1).plan(jax.random.key(3), p)
    pooled = make("rrt_connect", time_limit=1.0, workers=2, chunk_size=1).plan(jax.random.key(3), p)
    np.testing.assert_array_equal(np.asarray(serial.path), np.asarray(pooled.path))
    np.testing.assert_array_equal(np.asarray(serial.visited), np.asarray(pooled.visited))


def test_dask_distributed_executor():
    distributed = pytest.importorskip("distributed")
    occ, p = _easy()
    serial = make("rrt", time_limit=1.0, workers=1).plan(jax.random.key(4), p)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            res = make("rrt", time_limit=1.0).plan(jax.random.key(4), p, executor=client.get_executor())
    np.testing.assert_array_equal(np.asarray(serial.path), np.asarray(res.path))
    assert all(_legal(occ, res, p, i) for i in range(p.batch_size))


# ------------------------------------------------------------------ 3D
def test_3d_maps():
    occ = np.zeros((6, 10, 10), bool)
    occ[:, 5, :] = True
    occ[2:4, 5, 7:9] = False  # a hole in the wall
    p = _problems(occ, [[1, 1, 1], [4, 8, 2]], [[4, 8, 8], [1, 1, 8]])
    for name in ["rrt_connect", "rrt", "prm", "sprm_ompl", "rt_ompl"]:
        res = make(name, time_limit=1.0, workers=1).plan(jax.random.key(0), p)
        validate_result(res, p)
        assert res.path.shape[2] == 3 and res.visited.shape == (2, 6, 10, 10)
        for i in range(2):
            assert _legal(occ, res, p, i), name


# ------------------------------------------------------------------ result contents
def test_visited_and_expansions_cover_the_tree():
    occ, p = _easy()
    res = make("rt_ompl", time_limit=1.0, workers=1).plan(jax.random.key(0), p)
    vis = np.asarray(res.visited)
    for i in range(p.batch_size):
        pts = np.asarray(res.path[i, : int(res.path_len[i])])
        for a, b in zip(pts[:-1], pts[1:]):  # RT's path is made of tree edges
            for c in segment_cells(a, b):
                assert vis[i][tuple(c)]
        assert int(res.expansions[i]) >= len(pts)
    sp = make("sprm_ompl", n_samples=40, time_limit=1.0, workers=1).plan(jax.random.key(0), p)
    np.testing.assert_array_equal(np.asarray(sp.expansions), 42)  # samples + start + goal
    bit = make("bit_star", time_limit=1.0, workers=1).plan(jax.random.key(0), p)
    assert bit.visited is None and not np.asarray(bit.extras["has_planner_data"]).any()


@pytest.mark.parametrize("name", ["rrt", "rrt_connect", "prm"])
@pytest.mark.parametrize("shape", [(40, 40), (8, 16, 16)])
def test_recorded_tree_matches_the_planner_data(name, shape, monkeypatch):
    """RRT, RRT-Connect and PRM record their tree / roadmap from the collision callbacks
    instead of exporting the planner data. In the same solve, compare the record with OMPL's
    planner data: RRT and RRT-Connect give the same cells and vertex count; for PRM every
    planner-data edge was recorded, and the record's extra vertices are exactly PRM's isolated
    milestones (its getPlannerData exports start, goal and edges only)."""
    from pbjax.maps import generate
    from pbjax.planners import _ompl_worker as W

    seen = []

    def check(spec, record, pd):
        verts, a, b, nv = record
        pv, ea, eb = pd
        nd = pv.shape[1]
        pa = pv[ea] if len(ea) else np.zeros((0, nd))
        pb = pv[eb] if len(eb) else np.zeros((0, nd))
        mine = visited_cells(verts, a, b, shape)
        theirs = visited_cells(pv, pa, pb, shape)
        rec_edges = {frozenset((tuple(x), tuple(y))) for x, y in zip(a, b)}
        pd_edges = {frozenset((tuple(x), tuple(y))) for x, y in zip(pa, pb)}
        if spec.ompl_class == "PRM":
            assert pd_edges <= rec_edges
            assert (theirs <= mine).all()
            ends = {tuple(v) for e in rec_edges for v in e}
            isolated = [v for v in {tuple(v) for v in verts} if v not in ends]
            assert nv == len(pv) + len([v for v in isolated if v not in {tuple(x) for x in pv}])
            np.testing.assert_array_equal(mine, theirs | visited_cells(np.asarray(isolated).reshape(-1, nd), np.zeros((0, nd)), np.zeros((0, nd)), shape))
        else:  # RRT-Connect's planner data adds the edge that joins its two trees
            assert rec_edges <= pd_edges and len(pd_edges - rec_edges) <= 1
            np.testing.assert_array_equal(mine, theirs)
            assert nv == len(pv)
        seen.append(nv)

    monkeypatch.setattr(W, "_RECORD_CHECK", check)
    p = generate("block", jax.random.key(5), 4, shape=shape)
    res = make(name, time_limit=None, max_iterations=2000, workers=1).plan(jax.random.key(1), p)
    assert len(seen) == p.batch_size and min(seen) > 1
    np.testing.assert_array_equal(np.asarray(res.expansions), seen)
    with pytest.raises(ValueError, match="search_space"):
        make(name, search_space="tree")


# ------------------------------------------------------------------ exact grid
def test_exact_grid_is_never_laxer_than_the_reference():
    rng = np.random.default_rng(0)  # test data only
    for shape in [(9, 11), (5, 6, 7)]:
        occ = rng.random(shape) < 0.2
        g = ExactGrid(occ)
        hi = np.asarray(shape) - 0.5
        stricter = 0
        for i in range(1500):
            a = rng.uniform(-0.5, hi)
            b = a + rng.integers(-2, 3, size=len(shape)) if i % 3 == 0 else rng.uniform(-0.5, hi)  # lattice directions too
            b = np.clip(b, -0.5, hi)
            ref = continuous_path_is_legal(occ, np.stack([a, b]))
            mine = g.segment_free(a, b)
            assert not (mine and not ref), (a, b)
            stricter += ref and not mine
            want = {tuple(c) for c in segment_cells(a, b) if all(0 <= x < n for x, n in zip(c, shape))}
            got = {tuple(int(x) for x in c) for c in zip(*np.unravel_index(segment_cells_many(a[None], b[None], shape), shape))}
            assert got <= want and len(want - got) <= 2 * len(shape), (a, b)  # only corner/edge touches may be missed
            vis = visited_cells(a[None], a[None], b[None], shape)  # the worker's one-pass version
            assert {tuple(int(x) for x in c) for c in zip(*np.nonzero(vis))} == got, (a, b)
        assert stricter < 15  # conservative only within the 1e-3 margin


def test_visited_cells_drops_cells_outside_the_grid():
    # hand-computed: a segment along row coordinate 1 from -2 to 3 crosses cells (-2..3, 1);
    # only (0, 1) and (1, 1) lie in a 2x4 grid; the vertices (5, 5) and (-0.6, 0) are outside
    # it, (0.2, 3.4) is in cell (0, 3).
    verts = np.array([[5.0, 5.0], [-0.6, 0.0], [0.2, 3.4]])
    vis = visited_cells(verts, np.array([[-2.0, 1.0]]), np.array([[3.0, 1.0]]), (2, 4))
    want = np.zeros((2, 4), bool)
    want[0, 1] = want[1, 1] = want[0, 3] = True
    np.testing.assert_array_equal(vis, want)
    # many segments at once give the union of the single ones; no segments, only vertices
    rng = np.random.default_rng(1)  # test data only
    a = rng.uniform(-1.5, 6.5, (40, 3))
    b = rng.uniform(-1.5, 6.5, (40, 3))
    union = np.zeros((5, 6, 7), bool)
    for i in range(40):
        union |= visited_cells(np.zeros((0, 3)), a[i : i + 1], b[i : i + 1], (5, 6, 7))
    np.testing.assert_array_equal(visited_cells(np.zeros((0, 3)), a, b, (5, 6, 7)), union)
    assert not visited_cells(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), (3, 3)).any()


def test_quiet_no_log_no_leak_warnings():
    code = textwrap.dedent(
        """
        import numpy as np, jax, pbjax
        from pbjax.planners import make
        occ = np.zeros((16, 16), bool); occ[:, 8] = True; occ[7, 8] = False
        p = pbjax.make_problems(occ, np.array([2, 2]), np.array([13, 13]))
        for n in ["rrt", "rrt_star", "prm", "bit_star", "kpiece1", "aorrtc"]:
            make(n, time_limit=0.2, workers=1).plan(jax.random.key(0), p)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert out.returncode == 0, out.stderr
    assert "nanobind" not in out.stderr and "leaked" not in out.stderr, out.stderr
    assert out.stdout == "" and "Info:" not in out.stderr and "Debug:" not in out.stderr, out.stderr
