"""Metric tests: hand-computed cases and a plain numpy/scipy reference on random paths."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from pbjax import PlanResult, make_problems
from pbjax import moves as mv
from pbjax.eval import metrics
from pbjax.moves import MOVINGAI, MovementModel

SQ2 = math.sqrt(2.0)


# ------------------------------------------------------------------------------------------
# independent references (numpy + scipy)


def ref_edt(occ):
    """Exact EDT to the nearest blocked cell centre, outside the array blocked (scipy)."""
    padded = np.pad(~np.asarray(occ, bool), 1, constant_values=False)
    d = ndimage.distance_transform_edt(padded)
    return d[(slice(1, -1),) * occ.ndim]


def ref_optimal(occ, start, goal, movement=MOVINGAI):
    """Shortest grid path cost by scipy's csgraph Dijkstra on the move graph."""
    occ = np.asarray(occ, bool)
    nd = occ.ndim
    idx = np.arange(occ.size).reshape(occ.shape)
    rows, cols, w = [], [], []
    for cell in np.argwhere(~occ):
        for d in movement.moves(nd):
            nb = cell + d
            if mv.step_is_legal(occ, cell, nb, movement=movement):
                rows.append(idx[tuple(cell)])
                cols.append(idx[tuple(nb)])
                w.append(1.0 if movement.unit_cost else float(np.linalg.norm(d)))
    g = csr_matrix((w, (rows, cols)), shape=(occ.size, occ.size))
    return float(dijkstra(g, indices=idx[tuple(start)])[idx[tuple(goal)]])


def ref_interp(field, p):
    return float(ndimage.map_coordinates(field, np.asarray(p, float).reshape(-1, 1), order=1, mode="nearest")[0])


def ref_cost(p, movement=MOVINGAI):
    """A path's cost: Euclidean length, or with unit cost the fewest moves covering each segment."""
    if not movement.unit_cost:
        return mv.path_cost(p)
    most = {4: 1, 8: 2, 6: 1, 18: 2, 26: 3}[movement.connectivity_for(p.shape[1])]
    return float(sum(max(np.abs(d).max(), np.abs(d).sum() / most) for d in np.diff(p, axis=0)))


def ref_reached(occ, p, start, grid, movement=MOVINGAI):
    """The last waypoint of the longest collision-free prefix of ``p`` (the start if none)."""
    reached = np.asarray(start, float)
    for j in range(len(p)):
        prefix = p[: j + 1]
        ok = (mv.path_is_legal(occ, prefix, movement=movement) if grid
              else mv.continuous_path_is_legal(occ, prefix))
        if not ok:
            break
        reached = p[j]
    return reached


def ref_metrics(occ, start, goal, path, plen, visited=None, movement=MOVINGAI):
    """Plain loop implementation of DESIGN.md §5 for one problem."""
    occ = np.asarray(occ, bool)
    p = np.asarray(path, np.float64)[:plen]
    grid = plen > 0 and np.all(p == np.round(p)) and (plen < 2 or np.abs(np.diff(p, axis=0)).max() <= 1)
    if grid:
        legal = mv.path_is_legal(occ, p, start=start, goal=goal, movement=movement)
    else:
        legal = plen > 0 and mv.continuous_path_is_legal(occ, p, start=start, goal=goal)
    length = mv.path_cost(p)
    cost = ref_cost(p, movement)
    left = 0.0 if legal else float(np.linalg.norm(ref_reached(occ, p, start, grid, movement) - np.asarray(goal, float)))
    if legal:  # the optimum only enters the deviation of a successful run (Dijkstra is the costly part)
        opt = ref_optimal(occ, start, goal, movement)
        dev = (cost - opt) / opt * 100 if opt > 0 else 0.0
    else:
        dev = np.nan
    edt = ref_edt(occ)
    samples = []
    for a, b in zip(p[:-1], p[1:]):
        seg = np.linalg.norm(b - a)
        if seg == 0:
            continue
        n = int(math.ceil(seg / 0.5 - 1e-6))
        samples += [a + (j / n) * (b - a) for j in range(n)]
    if plen:
        samples.append(p[-1])
    clear = np.mean([ref_interp(edt, s) for s in samples]) if samples else np.nan
    angles = []
    prev = None
    for a, b in zip(p[:-1], p[1:]):
        d = b - a
        n = np.linalg.norm(d)
        if n <= 1e-6:
            continue
        u = d / n
        if prev is not None:
            angles.append(math.degrees(math.acos(np.clip(np.dot(u, prev), -1, 1))))
        prev = u
    smooth = float(np.mean(angles)) if angles else 0.0
    search = np.nan if visited is None else (np.asarray(visited) & ~occ).sum() / (~occ).sum() * 100
    return dict(
        success=bool(legal),
        path_length=length,
        path_cost=cost,
        distance_left=left,
        path_deviation=dev,
        obstacle_clearance=clear,
        smoothness=smooth,
        search_space=search,
    )


# ------------------------------------------------------------------------------------------
# helpers


def _result(paths, visited=None, L=None):
    """PlanResult from a list of waypoint lists (padded by repeating the last waypoint).

    The buffer holds at least 16 waypoints, as a planner's padded buffer would: the metrics cut
    it to a power of two, so short paths of different lengths share compiled kernels."""
    nd = len(next(p for p in paths if len(p))[0])
    L = L or max(16, max(len(p) for p in paths))
    out = np.zeros((len(paths), L, nd), np.float32)
    for i, p in enumerate(paths):
        if len(p):
            out[i, : len(p)] = p
            out[i, len(p) :] = p[-1]
    return PlanResult(
        path=jnp.asarray(out),
        path_len=jnp.asarray([len(p) for p in paths], jnp.int32),
        visited=None if visited is None else jnp.asarray(visited),
        expansions=jnp.zeros(len(paths), jnp.int32),
    )


def _metrics(problems, result, **kw):
    out = metrics(problems, result, **kw)
    return {k: np.asarray(v) for k, v in out.items()}


# the map shape of the hand-computed cases whose values do not depend on the map size: one
# problem on an 8 x 8 map, so they share compiled metric kernels
ROOM = (8, 8)


def _corridor():
    """7 x 9 map, all free except a wall in column 4 with a gap at row 5."""
    occ = np.zeros((7, 9), bool)
    occ[:, 4] = True
    occ[5, 4] = False
    return occ


# ------------------------------------------------------------------------------------------
# hand-computed cases


def test_straight_path_hand_computed():
    occ = np.zeros((5, 9), bool)  # open 5 x 9 room; outside the array counts as blocked
    path = [(2, c) for c in range(2, 7)]
    p = make_problems(occ, np.array([2, 2]), np.array([2, 6]))
    m = _metrics(p, _result([path]), optimal=[4.0])
    assert m["success"][0]
    assert m["path_length"][0] == pytest.approx(4.0)
    assert m["distance_left"][0] == 0.0
    assert m["path_deviation"][0] == pytest.approx(0.0)
    assert m["smoothness"][0] == pytest.approx(0.0)
    # every sampled point is 3 cells from the nearest outside row/column centre
    assert m["obstacle_clearance"][0] == pytest.approx(3.0, abs=1e-5)
    assert np.isnan(m["search_space"][0]) and np.isnan(m["time"][0]) and np.isnan(m["max_memory"][0])


def test_l_shaped_path_hand_computed():
    occ = np.zeros((9, 9), bool)
    path = [(2, 2), (3, 2), (4, 2), (4, 3), (4, 4)]  # down 2, right 2: one 90 degree turn
    p = make_problems(occ, np.array([2, 2]), np.array([4, 4]))
    m = _metrics(p, _result([path]))
    assert m["success"][0]
    assert m["path_length"][0] == pytest.approx(4.0)
    # 3 segment pairs, angles 0, 90, 0
    assert m["smoothness"][0] == pytest.approx(30.0, abs=1e-4)
    # optimum is 2 diagonals: 2 sqrt 2
    assert m["optimal"][0] == pytest.approx(2 * SQ2, abs=1e-5)
    assert m["path_deviation"][0] == pytest.approx((4 - 2 * SQ2) / (2 * SQ2) * 100, rel=1e-4)
    # clearance: cells (2,2) 3, (3,2) 3, (4,2) 3, (4,3) 4, (4,4) 5 (to the outside border);
    # 2 samples per unit segment: midpoints interpolate linearly
    samples = [3, 3, 3, 3, 3, 3.5, 4, 4.5, 5]
    assert m["obstacle_clearance"][0] == pytest.approx(np.mean(samples), abs=1e-5)


def test_zigzag_path_hand_computed():
    occ = np.zeros(ROOM, bool)  # open; nothing checked here depends on its size
    # alternating diagonals: (1,1)->(2,2)->(1,3)->(2,4)->(1,5), each turn 90 degrees
    path = [(1, 1), (2, 2), (1, 3), (2, 4), (1, 5)]
    p = make_problems(occ, np.array([1, 1]), np.array([1, 5]))
    m = _metrics(p, _result([path]))
    assert m["success"][0]
    assert m["path_length"][0] == pytest.approx(4 * SQ2, abs=1e-5)
    assert m["smoothness"][0] == pytest.approx(90.0, abs=1e-4)
    assert m["path_deviation"][0] == pytest.approx((4 * SQ2 - 4) / 4 * 100, rel=1e-4)
    # a reversal counts as a 180 degree turn (PathBench counted it as none)
    back = make_problems(occ, np.array([1, 1]), np.array([1, 1]))
    m2 = _metrics(back, _result([[(1, 1), (1, 2), (1, 1)]]))
    assert m2["success"][0] and m2["smoothness"][0] == pytest.approx(180.0, abs=1e-3)
    assert m2["path_deviation"][0] == 0.0  # start == goal: optimum 0, no division by zero


def test_path_through_wall_fails():
    occ = _corridor()
    start, goal = np.array([1, 2]), np.array([1, 6])
    through = [(1, c) for c in range(2, 7)]  # steps onto the wall cell (1, 4)
    # through the gap at (5, 4); a diagonal (4, 3) -> (5, 4) would cut the wall's corner
    around = [(1, 2), (2, 3), (3, 3), (4, 3), (5, 3), (5, 4), (5, 5), (4, 6), (3, 6), (2, 6), (1, 6)]
    cut = [(1, 2), (2, 3), (3, 3), (4, 3), (5, 4), (5, 5), (4, 6), (3, 6), (2, 6), (1, 6)]
    p = make_problems(np.stack([occ] * 3), np.stack([start] * 3), np.stack([goal] * 3))
    m = _metrics(p, _result([through, around, cut]))
    assert list(m["success"]) == [False, True, False]
    # the failed runs end on the goal, but the robot stopped where they first collide: (1, 3)
    # in front of the wall, and (4, 3) before the cut corner
    assert m["distance_left"][0] == pytest.approx(3.0) and np.isnan(m["path_deviation"][0])
    assert m["distance_left"][2] == pytest.approx(3 * SQ2, abs=1e-5)
    assert m["path_length"][1] == pytest.approx(2 * SQ2 + 8, abs=1e-5)
    assert m["optimal"][1] == pytest.approx(ref_optimal(occ, start, goal), abs=1e-5)
    # the same straight line as a continuous path (one segment) also fails: its supercover
    # touches the wall
    p1 = p[0]
    m3 = _metrics(p1, _result([[(1.0, 2.0), (1.0, 6.0)]]))
    assert not m3["success"][0]
    assert m3["distance_left"][0] == pytest.approx(4.0)  # its only segment collides: from the start


def test_corner_cutting_rule():
    occ = np.zeros(ROOM, bool)  # only the cells next to (0, 0) matter
    occ[0, 1] = True
    p = make_problems(occ, np.array([0, 0]), np.array([1, 1]))
    r = _result([[(0, 0), (1, 1)]])
    assert not _metrics(p, r)["success"][0]  # diagonal past a blocked orthogonal neighbour
    assert _metrics(p, r, movement=MovementModel(corner_cutting=True), optimal=[SQ2])["success"][0]
    # 4-connected: a diagonal is not a move at all
    free = make_problems(np.zeros(ROOM, bool), np.array([0, 0]), np.array([1, 1]))
    assert not _metrics(free, r, movement=MovementModel(connectivity=4), optimal=[2.0])["success"][0]


PAPER = MovementModel(corner_cutting=True, unit_cost=True)  # the GPPN paper's movement model


def test_unit_cost_hand_computed():
    """Under unit cost a path costs its number of moves and the optimum is the fewest moves."""
    occ = np.zeros(ROOM, bool)  # open: the optima below do not depend on its size
    # (0,0) -> (1,1) -> (0,2): 2 moves, 2 sqrt 2 long; the optimum is 2 moves (and 2 cells long)
    vee = [(0, 0), (1, 1), (0, 2)]
    p = make_problems(occ, np.array([0, 0]), np.array([0, 2]))
    unit = _metrics(p, _result([vee]), movement=MovementModel(unit_cost=True))
    assert unit["success"][0]
    assert unit["path_length"][0] == pytest.approx(2 * SQ2, abs=1e-5)  # still the Euclidean length
    assert unit["path_cost"][0] == 2.0 and unit["optimal"][0] == 2.0
    assert unit["path_deviation"][0] == 0.0  # optimal under unit cost
    eucl = _metrics(p, _result([vee]))
    assert eucl["optimal"][0] == pytest.approx(2.0) and eucl["path_cost"][0] == pytest.approx(2 * SQ2, abs=1e-5)
    assert eucl["path_deviation"][0] == pytest.approx((2 * SQ2 - 2) / 2 * 100, rel=1e-4)  # 41 % long
    # a repeated waypoint is no move; 4 moves where 2 would do: 100 % over under unit cost
    detour = [(0, 0), (1, 0), (1, 0), (1, 1), (1, 2), (0, 2)]
    m = _metrics(p, _result([detour]), movement=MovementModel(unit_cost=True))
    assert m["path_cost"][0] == 4.0 and m["path_deviation"][0] == pytest.approx(100.0)
    # a continuous segment costs the fewest moves covering it: (0,0) -> (1,3) is 3 moves when
    # 8-connected (1 diagonal + 2 straight), 4 when 4-connected; both optimal
    q = make_problems(occ, np.array([0, 0]), np.array([1, 3]))
    seg = _result([[(0.0, 0.0), (1.0, 3.0)]])
    m8 = _metrics(q, seg, movement=MovementModel(unit_cost=True))
    m4 = _metrics(q, seg, movement=MovementModel(connectivity=4, unit_cost=True))
    assert not m8["grid_path"][0] and m8["success"][0]
    assert (m8["path_cost"][0], m8["optimal"][0], m8["path_deviation"][0]) == (3.0, 3.0, 0.0)
    assert (m4["path_cost"][0], m4["optimal"][0], m4["path_deviation"][0]) == (4.0, 4.0, 0.0)
    assert m8["path_length"][0] == pytest.approx(math.sqrt(10), abs=1e-5)


def test_paper_model_judges_a_learned_planners_rollouts():
    """Corner cutting plus unit cost (GPPN paper): the cut diagonal succeeds, counted in moves;
    under MovingAI the same path fails and the goal is unreachable."""
    occ = np.zeros((4, 4), bool)
    occ[0, 1] = occ[1, 0] = True  # (0, 0) leaves only diagonally, cutting two corners
    p = make_problems(np.stack([occ] * 2), np.array([[0, 0]] * 2), np.array([[2, 2]] * 2))
    straight = [(0, 0), (1, 1), (2, 2)]
    wander = [(0, 0), (1, 1), (1, 2), (2, 2)]
    m = _metrics(p, _result([straight, wander]), movement=PAPER)
    assert list(m["success"]) == [True, True]
    assert list(m["path_cost"]) == [2.0, 3.0] and list(m["optimal"]) == [2.0, 2.0]
    assert m["path_deviation"] == pytest.approx([0.0, 50.0])
    assert m["path_length"] == pytest.approx([2 * SQ2, SQ2 + 2], abs=1e-5)
    strict = _metrics(p, _result([straight, wander]))
    assert not strict["success"].any() and np.isinf(strict["optimal"]).all() and np.isnan(strict["path_deviation"]).all()


def test_stops_short_distance_left():
    occ = np.zeros((8, 8), bool)
    p = make_problems(occ, np.array([1, 1]), np.array([6, 5]))
    short = [(1, 1), (2, 2), (3, 3)]  # stops at (3, 3): left = |(3, 2)| = sqrt 13
    m = _metrics(p, _result([short]))
    assert not m["success"][0]
    assert m["distance_left"][0] == pytest.approx(math.sqrt(13), abs=1e-5)
    assert m["path_length"][0] == pytest.approx(2 * SQ2, abs=1e-5)
    # no path at all: distance left from the start
    m0 = _metrics(p, _empty(p))
    assert not m0["success"][0]
    assert m0["distance_left"][0] == pytest.approx(math.hypot(5, 4), abs=1e-5)
    assert np.isnan(m0["obstacle_clearance"][0])


def test_distance_left_from_the_last_legal_point_of_a_colliding_path():
    occ = np.zeros((8, 8), bool)
    occ[3, 3] = True
    p = make_problems(occ, np.array([1, 1]), np.array([6, 6]))
    # through the wall at (3, 3) and on to the goal: the robot stops at (2, 2), 4 sqrt 2 away
    through = [(1, 1), (2, 2), (3, 3), (4, 4), (5, 5), (6, 6)]
    m = _metrics(p, _result([through]))
    assert not m["success"][0]
    assert m["distance_left"][0] == pytest.approx(4 * SQ2, abs=1e-5)
    # a continuous path that crosses the wall between (2, 2) and (4.5, 4.5)
    cont = [(1.0, 1.0), (2.0, 2.5), (4.5, 4.5), (6.0, 6.0)]
    m = _metrics(p, _result([cont]))
    assert not m["success"][0] and not m["grid_path"][0]
    assert m["distance_left"][0] == pytest.approx(math.hypot(4.0, 3.5), abs=1e-5)
    # a path whose first waypoint is blocked reached nothing: distance from the start
    blocked_first = [(3, 3), (4, 4), (5, 5), (6, 6)]
    m = _metrics(p, _result([blocked_first]))
    assert m["distance_left"][0] == pytest.approx(5 * SQ2, abs=1e-5)
    # a cut corner (no corner cutting): (4, 4) -> (3, 3)? no: (2, 3) -> (3, 4) passes (3, 3)
    corner = [(1, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 6)]
    m = _metrics(p, _result([corner]))
    assert m["distance_left"][0] == pytest.approx(math.hypot(4, 3), abs=1e-5)


def test_path_length_is_summed_in_float64():
    n = 3001
    occ = np.zeros((n + 1, 3), bool)
    p = make_problems(occ, np.array([0, 0]), np.array([n - 1, 0]))
    # a zig-zag of n - 1 diagonal steps: exact length (n - 1) sqrt 2
    zig = [(i, i % 2) for i in range(n)]
    m = _metrics(p, _result([zig]))
    assert m["success"][0]
    exact = (n - 1) * math.sqrt(2.0)
    assert np.asarray(m["path_length"]).dtype == np.float64
    assert abs(float(m["path_length"][0]) - exact) < 1e-9 * exact
    assert abs(float(m["path_cost"][0]) - exact) < 1e-9 * exact


def _empty(p):
    return PlanResult(
        path=jnp.broadcast_to(p.start.astype(jnp.float32)[:, None, :], (1, 4, 2)),
        path_len=jnp.zeros(1, jnp.int32),
        visited=None,
        expansions=jnp.zeros(1, jnp.int32),
    )


def test_wrong_start_or_goal_fails_and_continuous_goal_tolerance():
    occ = np.zeros(ROOM, bool)  # open; nothing checked here depends on its size
    p = make_problems(occ, np.array([1, 1]), np.array([4, 4]))
    assert not _metrics(p, _result([[(1, 2), (2, 3), (3, 4), (4, 4)]]))["success"][0]  # wrong start
    cont = _result([[(1.0, 1.0), (2.5, 2.6), (3.7, 3.8)]])  # ends 0.36 from the goal: success
    m = _metrics(p, cont)
    assert m["success"][0] and not m["grid_path"][0]
    assert m["distance_left"][0] == 0.0
    far = _result([[(1.0, 1.0), (2.5, 2.6), (3.4, 3.5)]])  # ends 0.78 away: failure
    m = _metrics(p, far)
    assert not m["success"][0]
    assert m["distance_left"][0] == pytest.approx(math.hypot(0.6, 0.5), abs=1e-5)


def test_search_space_and_resolution():
    occ = np.zeros((4, 5), bool)
    occ[0, :] = True  # 15 free cells
    vis = np.zeros((1, 4, 5), bool)
    vis[0, 1, :] = True  # 5 visited free cells
    vis[0, 0, 0] = True  # a visited blocked cell does not count
    p = make_problems(occ, np.array([1, 0]), np.array([1, 4]), resolution=0.5)
    m = _metrics(p, _result([[(1, c) for c in range(5)]], visited=vis))
    assert m["search_space"][0] == pytest.approx(100 * 5 / 15, abs=1e-4)
    assert m["path_length"][0] == pytest.approx(4 * 0.5)
    assert m["path_deviation"][0] == pytest.approx(0.0, abs=1e-5)


def test_3d_hand_computed():
    occ = np.zeros((4, 4, 4), bool)
    path = [(0, 0, 0), (1, 1, 1), (2, 2, 2), (2, 2, 3)]
    p = make_problems(occ, np.array([0, 0, 0]), np.array([2, 2, 3]))
    m = _metrics(p, _result([path]))
    assert m["success"][0]
    assert m["path_length"][0] == pytest.approx(2 * math.sqrt(3) + 1, abs=1e-5)
    # angle between (1,1,1) and (0,0,1): arccos(1/sqrt 3); mean over 2 pairs (0 and that)
    assert m["smoothness"][0] == pytest.approx(math.degrees(math.acos(1 / math.sqrt(3))) / 2, abs=1e-3)
    occ2 = occ.copy()
    occ2[0, 0, 1] = True  # a sub-box cell of the first diagonal move
    p2 = make_problems(occ2, np.array([0, 0, 0]), np.array([2, 2, 3]))
    assert not _metrics(p2, _result([path]))["success"][0]


# ------------------------------------------------------------------------------------------
# random paths vs the plain reference


def _random_paths(rng, occ, n_paths, kind):
    """Random walks (grid) or random jittered polylines (continuous) from a free start."""
    free = np.argwhere(~occ)
    paths = []
    for _ in range(n_paths):
        s = free[rng.integers(len(free))]
        if kind == "grid":
            k = rng.integers(1, 12)
            pts = [s]
            dirs = mv.moves(occ.ndim)
            for _ in range(k):
                pts.append(pts[-1] + dirs[rng.integers(len(dirs))] * rng.integers(0, 2))
            paths.append([tuple(map(float, q)) for q in pts])
        else:
            k = rng.integers(1, 6)
            pts = [s.astype(float)] + [
                np.clip(s + rng.normal(0, 2.5, occ.ndim), -0.4, np.asarray(occ.shape) - 0.6) for _ in range(k)
            ]
            paths.append([tuple(q) for q in pts])
    return paths


def _random_batch(nd, kind, movement):
    """24 random problems and paths of one kind (seeded by the kind), as ``(occupancy, starts,
    goals, paths, visited)``, on 12 x 12 maps (2D) or 6 x 6 x 6 (3D). The shared-map test below
    uses the same 2D batch size and map shape, so its copied batch reuses the optimum,
    clearance and flat-kernel compiles of these."""
    rng = np.random.default_rng(10 + nd + (kind == "cont") + 2 * (kind == "mixed"))
    shape = (12, 12) if nd == 2 else (6, 6, 6)
    n = 24
    occ = rng.random((n,) + shape) < 0.2
    paths, starts, goals = [], [], []
    for i in range(n):
        occ[i][tuple(np.argwhere(~occ[i])[0])] = False
        (path,) = _random_paths(rng, occ[i], 1, kind if kind != "mixed" else ("grid", "cont")[i % 3 == 0])
        s = np.asarray(np.round(path[0]), int)
        occ[i][tuple(s)] = False
        end = np.clip(np.round(path[-1]).astype(int), 0, np.asarray(shape) - 1)
        # half of them aim at their own end point (some succeed), half at a random free cell
        g = end if (i % 2 == 0 and not occ[i][tuple(end)]) else np.argwhere(~occ[i])[rng.integers((~occ[i]).sum())]
        paths.append(path)
        starts.append(s)
        goals.append(g)
    visited = rng.random((n,) + shape) < 0.3
    return occ, starts, goals, paths, visited


@pytest.mark.parametrize(
    "nd,kind,movement",
    [(2, "grid", MOVINGAI), (2, "cont", MOVINGAI), (2, "mixed", MOVINGAI), (3, "grid", MOVINGAI), (3, "cont", MOVINGAI),
     (2, "grid", PAPER), (2, "mixed", PAPER)],
)
def test_random_paths_match_reference(nd, kind, movement):
    """All-grid batches take the flat segment kernel, others the per-problem one: both checked."""
    occ, starts, goals, paths, visited = _random_batch(nd, kind, movement)
    n = len(paths)
    p = make_problems(occ, np.stack(starts), np.stack(goals))
    m = _metrics(p, _result(paths, visited=visited, L=16), movement=movement)
    for i in range(n):
        ref = ref_metrics(occ[i], starts[i], goals[i], paths[i], len(paths[i]), visited[i], movement)
        for name, want in ref.items():
            got = m[name][i]
            if name == "success":
                assert bool(got) == want, (i, name, paths[i])
            elif np.isnan(want) or np.isinf(want):
                assert np.isnan(got), (i, name)
            else:
                assert got == pytest.approx(want, rel=1e-4, abs=1e-4), (i, name, paths[i])
    assert 0 < m["success"].sum() < n  # the test exercises both outcomes


def test_optimum_and_deviation_vs_movingai_scenarios(data):
    """The optimum the metrics use equals MovingAI's published optimal lengths (an external oracle)."""
    from pbjax.maps import load_movingai
    from pbjax.planners import make

    p = load_movingai(data / "movingai" / "mazes_rooms_random" / "random" / "random512-25-0.map", max_problems=6)
    ref = np.asarray(p.optimal, np.float64)
    assert np.isfinite(ref).all()
    m = {k: np.asarray(v) for k, v in metrics(p, make("dijkstra").plan(jax.random.key(0), p)).items()}
    assert np.allclose(m["optimal"], ref, rtol=1e-5)
    assert m["success"].all() and np.allclose(m["path_length"], ref, rtol=1e-5)
    assert np.all(np.abs(m["path_deviation"]) < 1e-3)


@pytest.mark.parametrize("kind", ["grid", "mixed"])
def test_shared_maps_give_the_metrics_of_copied_maps(kind):
    """A batch on a map table (``map_index``) is judged exactly as the same problems with the
    maps copied per problem by hand, and as the numpy reference; both kernels, 2D."""
    from pbjax.eval import clearance_field

    rng = np.random.default_rng(31 + (kind == "mixed"))
    maps = rng.random((3, 12, 12)) < 0.2
    n = 24  # the batch size of the random-path tests above: the copied batch reuses their kernels
    index = rng.integers(0, 3, n).astype(np.int32)
    paths, starts, goals = [], [], []
    for i in range(n):
        occ = maps[index[i]]
        (path,) = _random_paths(rng, occ, 1, kind if kind != "mixed" else ("grid", "cont")[i % 3 == 0])
        s = np.asarray(np.round(path[0]), int)
        free = np.argwhere(~occ)
        end = np.clip(np.round(path[-1]).astype(int), 0, 11)
        g = end if (i % 2 == 0 and not occ[tuple(end)]) else free[rng.integers(len(free))]
        paths.append(path)
        starts.append(s)
        goals.append(g)
    visited = rng.random((n, 12, 12)) < 0.3
    shared = make_problems(maps, np.stack(starts), np.stack(goals), map_index=index)
    copied = make_problems(maps[index], np.stack(starts), np.stack(goals), map_id=index)
    assert shared.num_maps == 3 and copied.num_maps == n
    result = _result(paths, visited=visited, L=16)
    got, want = _metrics(shared, result), _metrics(copied, result)
    assert clearance_field(shared).shape == (3, 12, 12)  # one field per map of the table
    per_problem = _metrics(shared, result, clearance=clearance_field(copied))
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
        np.testing.assert_array_equal(per_problem[name], want[name], err_msg=name)
    for i in range(n):
        ref = ref_metrics(maps[index[i]], starts[i], goals[i], paths[i], len(paths[i]), visited[i])
        assert bool(got["success"][i]) == ref["success"]
        if np.isfinite(ref["path_length"]):
            assert got["path_length"][i] == pytest.approx(ref["path_length"], rel=1e-4, abs=1e-4)
    assert 0 < got["success"].sum() < n
    with pytest.raises(ValueError, match="clearance"):
        metrics(shared, result, clearance=jnp.zeros((2, 12, 12)))
