"""A* against oracles it did not compute: MovingAI optimal lengths and scipy's Dijkstra.

Besides costs, the search itself is checked against the definition of A* with a consistent
heuristic: it closes every cell with ``g* + h < C*`` and none with ``g* + h > C*`` (``g*`` from
scipy), so the expansion count and visited set are those of a real A*.
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

import pbjax.planners as planners
from pbjax.moves import MovementModel, moves, path_cost, path_is_legal, step_is_legal
from pbjax.planners import astar as astar_mod
from pbjax.types import make_problems


# ---------------------------------------------------------------------------------------------
# oracles and helpers


def graph(occ, connectivity=None, corner_cutting=False, unit_cost=False):
    """The legal move graph of one map, built cell by cell with the reference step checker."""
    movement = MovementModel(connectivity=connectivity, corner_cutting=corner_cutting)
    rows, cols, w = [], [], []
    for c in np.argwhere(~occ):
        for d in moves(occ.ndim, connectivity):
            t = c + d
            if step_is_legal(occ, c, t, movement=movement):
                rows.append(np.ravel_multi_index(c, occ.shape))
                cols.append(np.ravel_multi_index(t, occ.shape))
                w.append(1.0 if unit_cost else np.linalg.norm(d))
    return csr_matrix((w, (rows, cols)), shape=(occ.size, occ.size))


def random_problems(rng, b, shape, density):
    occ = rng.random((b,) + shape) < density
    start, goal = [], []
    for o in occ:
        o[tuple(rng.integers(0, shape))] = False  # at least two free cells
        free = np.argwhere(~o)
        if len(free) < 2:
            o[(0,) * len(shape)] = o[(1,) + (0,) * (len(shape) - 1)] = False
            free = np.argwhere(~o)
        i, j = rng.choice(len(free), 2, replace=False)
        start.append(free[i])
        goal.append(free[j])
    return make_problems(occ, np.array(start), np.array(goal))


def octile(delta, connectivity, unit_cost=False):
    """The exact empty-grid cost of ``delta``: the A* heuristic (fewest moves with ``unit_cost``)."""
    d = np.sort(np.abs(np.asarray(delta, np.float64)), axis=-1)
    if connectivity in (4, 6):
        return d.sum(-1)
    if unit_cost:  # a move changes each coordinate by at most 1, and at most 2 of them if 18-connected
        return d[..., -1] if connectivity in (8, 26) else np.maximum(d[..., -1], np.ceil(d.sum(-1) / 2))
    if d.shape[-1] == 2:
        return d[..., 1] - d[..., 0] + math.sqrt(2) * d[..., 0]
    return math.sqrt(3) * d[..., 0] + math.sqrt(2) * (d[..., 1] - d[..., 0]) + d[..., 2] - d[..., 1]


def read_movingai(map_path, scen_path, take):
    """Minimal MovingAI reader: ``.map`` (``.`` ``G`` ``S`` free) and ``take`` scenario rows."""
    lines = map_path.read_text().replace("\r", "").split("\n")
    h = int(lines[1].split()[1])
    w = int(lines[2].split()[1])
    grid = np.array([[ch not in ".GS" for ch in row[:w]] for row in lines[4 : 4 + h]])
    rows = [ln.split() for ln in scen_path.read_text().splitlines()[1:] if ln.strip()]
    rows = [rows[i] for i in take(len(rows))]
    start = np.array([[int(r[5]), int(r[4])] for r in rows])  # (row, col) = (y, x)
    goal = np.array([[int(r[7]), int(r[6])] for r in rows])
    opt = np.array([float(r[8]) for r in rows])
    return grid, start, goal, opt


def spread(k):
    """``k`` scenario rows spread over all difficulty buckets (the long ones included)."""
    return lambda n: sorted(set(np.linspace(0, n - 1, k).astype(int).tolist()))


def check_against_scipy(problems, result, connectivity=None, corner_cutting=False, unit_cost=False):
    occs = np.asarray(problems.occupancy)
    movement = MovementModel(connectivity=connectivity, corner_cutting=corner_cutting, unit_cost=unit_cost)
    for i in range(problems.batch_size):
        occ, s, g = occs[i], np.asarray(problems.start[i]), np.asarray(problems.goal[i])
        dist = dijkstra(graph(occ, connectivity, corner_cutting, unit_cost), indices=np.ravel_multi_index(s, occ.shape))
        dist = dist.reshape(occ.shape)
        best = dist[tuple(g)]
        n = int(result.path_len[i])
        visited = np.asarray(result.visited[i])
        assert int(result.expansions[i]) == visited.sum()
        if np.isinf(best):
            assert n == 0, f"problem {i}: unreachable goal but a path of {n} cells"
            # A* exhausts the start's component: it closes exactly the reachable cells
            np.testing.assert_array_equal(visited, np.isfinite(dist))
            continue
        assert path_is_legal(occ, result.path[i], n, start=s, goal=g, movement=movement)
        cost = n - 1 if unit_cost else path_cost(result.path[i], n)
        assert abs(cost - best) <= 1e-5 * max(best, 1.0), f"problem {i}: cost {cost} vs optimal {best}"
        # the closed set of A* with a consistent heuristic: all f < C*, none f > C*
        conn = connectivity or {2: 8, 3: 26}[occ.ndim]
        coords = np.stack(np.meshgrid(*[np.arange(n_) for n_ in occ.shape], indexing="ij"), -1)
        f = dist + octile(coords - g, conn, unit_cost)
        tol = 1e-4 * max(best, 1.0)
        assert visited[f < best - tol].all(), f"problem {i}: a cell with f < C* was not expanded"
        assert not visited[np.isinf(f) | (f > best + tol)].any(), f"problem {i}: a cell with f > C* was expanded"
        assert visited[tuple(s)] and visited[tuple(g)]


# ---------------------------------------------------------------------------------------------
# tests


def test_registered_and_options():
    assert "astar" in planners.names()
    p = planners.make("astar", connectivity=4, corner_cutting=True)
    assert p.movement == MovementModel(connectivity=4, corner_cutting=True)
    with pytest.raises(TypeError, match="astar"):
        planners.make("astar", heuristic="zero")
    with pytest.raises(ValueError, match="lanes"):
        planners.make("astar", lanes=0)
    with pytest.raises(ValueError, match="connectivity"):
        planners.make("astar", connectivity=6).plan(None, random_problems(np.random.default_rng(0), 2, (5, 5), 0.0))


@pytest.mark.parametrize(
    "shape,density,options",
    [
        ((24, 24), 0.3, {}),
        ((16, 20), 0.35, {"connectivity": 4}),
        ((16, 16), 0.3, {"corner_cutting": True}),
        ((7, 8, 9), 0.3, {}),
        pytest.param((6, 6, 6), 0.3, {"connectivity": 6}, marks=pytest.mark.slow),
        pytest.param((6, 7, 6), 0.25, {"connectivity": 18, "corner_cutting": True}, marks=pytest.mark.slow),
        ((16, 18), 0.3, {"unit_cost": True}),
        pytest.param((6, 7, 6), 0.25, {"connectivity": 18, "unit_cost": True}, marks=pytest.mark.slow),
    ],
)
def test_costs_and_closed_set_vs_scipy(shape, density, options):
    rng = np.random.default_rng(abs(hash((shape, density))) % 2**32)
    problems = random_problems(rng, 12, shape, density)
    result = planners.make("astar", lanes=4, **options).plan(jax.random.key(0), problems)
    check_against_scipy(
        problems, result, options.get("connectivity"), options.get("corner_cutting", False), options.get("unit_cost", False)
    )


def test_lanes_do_not_change_results():
    rng = np.random.default_rng(3)
    problems = random_problems(rng, 12, (24, 24), 0.3)
    a = planners.make("astar", lanes=2).plan(None, problems)
    b = planners.make("astar", lanes=4).plan(None, problems)  # as in test_costs_and_closed_set_vs_scipy
    for x, y in [(a.path, b.path), (a.path_len, b.path_len), (a.visited, b.visited), (a.expansions, b.expansions)]:
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize(
    "name", ["Boston_0_512", pytest.param("Paris_1_512", marks=pytest.mark.slow), pytest.param("Sydney_2_512", marks=pytest.mark.slow)]
)
def test_movingai_street_optimal_lengths(data, name):
    folder = data / "movingai" / "street"
    grid, start, goal, opt = read_movingai(folder / f"{name}.map", folder / f"{name}.map.scen", spread(12))
    problems = make_problems(np.broadcast_to(grid, (len(opt),) + grid.shape), start, goal)
    result = planners.make("astar").plan(None, problems)
    for i in range(len(opt)):
        n = int(result.path_len[i])
        assert path_is_legal(grid, result.path[i], n, start=start[i], goal=goal[i])
        cost = path_cost(result.path[i], n)
        # street optimal lengths carry 8 decimals
        assert abs(cost - opt[i]) <= 1e-5 * opt[i], f"{name} row {i}: {cost} vs {opt[i]}"
        assert abs(float(result.extras["cost"][i]) - opt[i]) <= 1e-5 * opt[i]  # float32 g stays exact enough


def test_movingai_game_map(data):
    folder = data / "movingai" / "games" / "dao"
    grid, start, goal, opt = read_movingai(folder / "den520d.map", folder / "den520d.map.scen", spread(8))
    problems = make_problems(np.broadcast_to(grid, (len(opt),) + grid.shape), start, goal)
    result = planners.make("astar").plan(None, problems)
    for i in range(len(opt)):
        cost = path_cost(result.path[i], int(result.path_len[i]))
        assert abs(cost - opt[i]) <= 1e-5 * opt[i] + 5e-5, f"row {i}: {cost} vs {opt[i]}"  # 5 significant decimals


def test_unreachable_empty_path_and_shapes():
    occ = np.zeros((3, 9, 11), bool)
    occ[:, :, 5] = True  # a wall cuts every map in two
    occ[2, 4, 5] = False  # map 2 has a gap
    start = np.array([[4, 1], [0, 0], [4, 1]])
    goal = np.array([[4, 9], [0, 1], [4, 9]])
    problems = make_problems(occ, start, goal)
    r = planners.make("astar", max_path_len=40).plan(None, problems)
    assert r.path.shape == (3, 40, 2) and r.path.dtype == np.float32
    assert r.visited.shape == (3, 9, 11) and r.visited.dtype == np.bool_
    assert r.expansions.shape == (3,) and r.path_len.dtype == np.int32
    assert int(r.path_len[0]) == 0 and int(r.expansions[0]) == 9 * 5  # the whole left half
    assert int(r.path_len[1]) == 2 and int(r.expansions[1]) == 2
    assert int(r.path_len[2]) == 9  # straight through the gap
    np.testing.assert_array_equal(np.asarray(r.path[2, 9:]), np.broadcast_to([4, 9], (31, 2)))  # padded with the goal
    assert not bool(r.extras["truncated"].any())


def test_start_equals_goal_and_truncation():
    occ = np.zeros((2, 10, 10), bool)
    problems = make_problems(occ, np.array([[3, 3], [0, 0]]), np.array([[3, 3], [9, 0]]))
    r = planners.make("astar", max_path_len=5).plan(None, problems)
    assert int(r.path_len[0]) == 1 and int(r.expansions[0]) == 1
    assert int(r.path_len[1]) == 0 and bool(r.extras["truncated"][1])  # 10 cells do not fit in 5


def test_tie_breaking_prefers_low_h():
    # on an empty map with f-ties everywhere, lower-h-first expands only the cells of one path
    occ = np.zeros((1, 30, 30), bool)
    r = planners.make("astar").plan(None, make_problems(occ, np.array([[0, 0]]), np.array([[29, 29]])))
    assert int(r.path_len[0]) == 30 and int(r.expansions[0]) == 30


def test_one_trace_per_shape():
    rng = np.random.default_rng(5)
    p = planners.make("astar", lanes=8)
    p.plan(None, random_problems(rng, 6, (13, 14), 0.2))
    n = astar_mod._astar_jit._cache_size()
    p.plan(None, random_problems(rng, 6, (13, 14), 0.3))
    assert astar_mod._astar_jit._cache_size() == n


@pytest.mark.slow
def test_voxel_3dscen_optimal_costs(data):
    # Warframe voxel maps: 26-connected, no corner cutting; 3D octile heuristic
    folder = data / "voxel3d"
    lines = (folder / "Simple.3dmap").read_text().split("\n")
    x, y, z = (int(v) for v in lines[0].split()[1:4])
    occ = np.zeros((x, y, z), bool)
    vox = np.array([[int(v) for v in ln.split()] for ln in lines[1:] if ln.strip()])
    occ[tuple(vox.T)] = True
    rows = [ln.split() for ln in (folder / "Simple.3dmap.3dscen").read_text().splitlines()[2:] if ln.strip()]
    rows = [rows[i] for i in spread(8)(len(rows))]
    start = np.array([[int(v) for v in r[0:3]] for r in rows])
    goal = np.array([[int(v) for v in r[3:6]] for r in rows])
    opt = np.array([float(r[6]) for r in rows])
    problems = make_problems(np.broadcast_to(occ, (len(opt),) + occ.shape), start, goal)
    result = planners.make("astar", lanes=8).plan(None, problems)
    for i in range(len(opt)):
        n = int(result.path_len[i])
        assert path_is_legal(occ, result.path[i], n, start=start[i], goal=goal[i])
        cost = path_cost(result.path[i], n)
        assert abs(cost - opt[i]) <= 1e-5 * opt[i], f"row {i}: {cost} vs {opt[i]}"
