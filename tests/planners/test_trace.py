"""Search traces (``trace=True``) of astar, dijkstra and wavefront against oracles written here:
a plain heapq A* in float32 with the documented tie-break (its expansion order, cell for cell),
a float64 Dijkstra / breadth-first search for the distance fields the settle order must follow,
and the off-by-default rule (the same lowered program and jit cache entry as without the option).

Moves are the MovingAI model (8-connected, no corner cutting), written out here.
"""

from __future__ import annotations

import heapq
import math

import jax
import numpy as np
import pytest

import pbjax.planners as planners
from pbjax import maps
from pbjax.maps.io.movingai import load_movingai
from pbjax.types import make_problems

MOVES = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]  # lexicographic, as pbjax.moves
SQ2 = np.float32(math.sqrt(2))


def legal(occ, r, c, dr, dc):
    h, w = occ.shape
    r2, c2 = r + dr, c + dc
    if not (0 <= r2 < h and 0 <= c2 < w) or occ[r2, c2]:
        return False
    if dr and dc:  # no corner cutting: both orthogonal neighbours free
        return not occ[r + dr, c] and not occ[r, c + dc]
    return True


def heapq_astar(occ, s, t, heuristic=True):
    """Expansion order of A* with f/g/h in float32 and ties broken by (f, h, row-major index);
    ``heuristic=False`` is Dijkstra's order (h = 0)."""
    h_, w_ = occ.shape
    f32 = np.float32

    def hh(r, c):
        if not heuristic:
            return f32(0)
        a, b = f32(abs(r - t[0])), f32(abs(c - t[1]))
        lo, hi = min(a, b), max(a, b)
        return f32((hi - lo) + SQ2 * lo)

    g = {tuple(s): f32(0)}
    closed = set()
    order = {}
    h0 = hh(*s)
    heap = [(h0, h0, s[0] * w_ + s[1])]
    while heap:
        _, _, u = heapq.heappop(heap)
        r, c = divmod(u, w_)
        if (r, c) in closed:
            continue
        closed.add((r, c))
        order[(r, c)] = len(order)
        if (r, c) == tuple(t):
            break
        for dr, dc in MOVES:
            if not legal(occ, r, c, dr, dc):
                continue
            v = (r + dr, c + dc)
            if v in closed:
                continue
            ng = f32(g[(r, c)] + (SQ2 if dr and dc else f32(1)))
            if v in g and not ng < g[v]:
                continue
            g[v] = ng
            hv = hh(*v)
            heapq.heappush(heap, (f32(ng + hv), hv, v[0] * w_ + v[1]))
    out = np.full(occ.shape, -1, np.int64)
    for (r, c), k in order.items():
        out[r, c] = k
    return out


def dist64(occ, src, unit=False):
    """float64 distances from ``src`` (Euclidean step costs, or 1 per move)."""
    d = np.full(occ.shape, np.inf)
    d[tuple(src)] = 0.0
    heap = [(0.0, tuple(src))]
    while heap:
        du, (r, c) = heapq.heappop(heap)
        if du > d[r, c]:
            continue
        for dr, dc in MOVES:
            if legal(occ, r, c, dr, dc):
                nd = du + (1.0 if unit or not (dr and dc) else math.sqrt(2))
                if nd < d[r + dr, c + dc]:
                    d[r + dr, c + dc] = nd
                    heapq.heappush(heap, (nd, (r + dr, c + dc)))
    return d


def check_settle_order(occ, trace, d, src, unit=False, tol=1e-4, buckets=False):
    """Along the trace the distance never decreases (``buckets``: its floor, the bucket queue's
    order), and every settled cell but the source was reached from a neighbour on a shortest path
    that was settled before it."""
    cells = np.argwhere(trace >= 0)
    by_step = cells[np.argsort(trace[trace >= 0])]
    dd = d[by_step[:, 0], by_step[:, 1]]
    if buckets:
        dd = np.floor(dd + tol)
    assert np.all(np.diff(dd) >= -tol), "a cell was settled before a nearer one"
    for r, c in cells:
        if (r, c) == tuple(src):
            assert trace[r, c] == 0
            continue
        ok = False
        for dr, dc in MOVES:
            u = (r - dr, c - dc)
            if 0 <= u[0] < occ.shape[0] and 0 <= u[1] < occ.shape[1] and legal(occ, u[0], u[1], dr, dc):
                cost = 1.0 if unit else (math.sqrt(2) if dr and dc else 1.0)
                if 0 <= trace[u] < trace[r, c] and abs(d[u] + cost - d[r, c]) < tol:
                    ok = True
                    break
        assert ok, f"cell {(int(r), int(c))} settled (step {trace[r, c]}) before any neighbour it is reached from"


@pytest.fixture(scope="module")
def problems():
    # 6 of a batch of 24: the batch size and shape tests/planners/test_sprm_jax.py generates, so
    # one compiled generator serves both files
    return maps.generate("block", jax.random.key(7), 24, shape=(24, 24))[:6]


def _np(p, i):
    return np.asarray(p.map_of(i)), np.asarray(p.start[i]), np.asarray(p.goal[i])


@pytest.mark.parametrize("impl", ["compiled", "jax"])
def test_astar_trace_is_the_expansion_order(problems, impl):
    plain = planners.make("astar", impl=impl).plan(None, problems)
    r = planners.make("astar", impl=impl, trace=True).plan(None, problems)
    for f in ("path", "path_len", "visited", "expansions"):  # the trace changes nothing else
        np.testing.assert_array_equal(np.asarray(getattr(plain, f)), np.asarray(getattr(r, f)))
    tr = np.asarray(r.extras["trace"])
    assert tr.shape == (problems.batch_size, 24, 24) and tr.dtype == np.int32
    for i in range(problems.batch_size):
        occ, s, t = _np(problems, i)
        oracle = heapq_astar(occ, s, t)
        np.testing.assert_array_equal(tr[i], oracle)
        n = int(r.expansions[i])
        assert np.sum(tr[i] >= 0) == n  # the expansion count is the number of traced cells
        assert sorted(tr[i][tr[i] >= 0]) == list(range(n))
        assert tr[i][tuple(t)] == n - 1  # the goal is the last expansion


@pytest.mark.parametrize("impl", ["compiled", "jax"])
def test_dijkstra_trace_follows_the_distance_field(problems, impl):
    r = planners.make("dijkstra", impl=impl, trace=True).plan(None, problems)
    tr = np.asarray(r.extras["trace"])
    for i in range(problems.batch_size):
        occ, s, t = _np(problems, i)
        np.testing.assert_array_equal(tr[i] >= 0, np.asarray(r.visited[i]))
        assert np.sum(tr[i] >= 0) == int(r.expansions[i])
        # the compiled kernel settles a bucket of equal floor(distance) in any order
        check_settle_order(occ, tr[i], dist64(occ, s), s, buckets=impl == "compiled")
        if impl == "compiled":  # the heap order itself (the bucket queue must reproduce it up to the goal)
            oracle = heapq_astar(occ, s, t, heuristic=False)
            np.testing.assert_array_equal(tr[i] >= 0, oracle >= 0)


def test_wavefront_trace_follows_the_wave(problems):
    r = planners.make("wavefront", trace=True).plan(None, problems)
    tr = np.asarray(r.extras["trace"])
    for i in range(problems.batch_size):
        occ, s, t = _np(problems, i)
        np.testing.assert_array_equal(tr[i] >= 0, np.asarray(r.visited[i]))
        steps = dist64(occ, t, unit=True)  # the wave runs from the goal, one per move
        check_settle_order(occ, tr[i], steps, t, unit=True)
        assert sorted(tr[i][tr[i] >= 0]) == list(range(int(r.expansions[i])))


def test_astar_trace_on_a_movingai_map(data):
    p = load_movingai(data / "movingai" / "mazes_rooms_random" / "rooms" / "8room_000.map", max_problems=4, skip_blocked=True)
    r = planners.make("astar", trace=True).plan(None, p)
    tr = np.asarray(r.extras["trace"]).reshape(p.batch_size, -1)
    np.testing.assert_array_equal(np.sum(tr >= 0, 1), np.asarray(r.expansions))
    np.testing.assert_array_equal(tr.max(1), np.asarray(r.expansions) - 1)


@pytest.mark.parametrize("name", ["astar", "dijkstra", "wavefront", "bug2", "potential_field"])
def test_trace_off_compiles_the_same_function(problems, name):
    default, off, on = planners.make(name), planners.make(name, trace=False), planners.make(name, trace=True)
    assert "trace" not in default.options and off.options == default.options
    kw = default.kernel_options(problems)
    args = (problems.occupancy, problems.start, problems.goal)
    text = default.kernel.lower(*args, **kw).as_text()
    assert off.kernel.lower(*args, **off.kernel_options(problems)).as_text() == text
    assert on.kernel.lower(*args, **on.kernel_options(problems)).as_text() != text  # the check can fail
    r = default.plan(None, problems)
    assert "trace" not in r.extras
    n = default.kernel._cache_size()
    off.plan(None, problems)
    assert default.kernel._cache_size() == n  # no new compile: the same cache entry


def test_trace_option_is_checked():
    with pytest.raises(ValueError, match="trace"):
        planners.make("astar", trace="yes")
    with pytest.raises(ValueError, match="trace"):
        planners.make("wavefront", trace=1)


def test_trace_on_a_hand_made_map():
    """A 1x5 corridor: A* expands the cells in order from the start (hand-computed)."""
    occ = np.zeros((1, 5), bool)
    p = make_problems(occ, np.array([0, 0]), np.array([0, 4]))
    for name in ("astar", "dijkstra"):
        tr = np.asarray(planners.make(name, trace=True).plan(None, p).extras["trace"])[0, 0]
        np.testing.assert_array_equal(tr, [0, 1, 2, 3, 4])
    tr = np.asarray(planners.make("wavefront", trace=True).plan(None, p).extras["trace"])[0, 0]
    np.testing.assert_array_equal(tr, [4, 3, 2, 1, 0])  # the wave starts at the goal


@pytest.mark.parametrize("name", ["bug1", "bug2"])
def test_bug_trace_is_the_walked_trajectory(name):
    """A wall across the straight line: the trace's moves are legal, it starts at the start,
    its 3x3 footprint is ``visited``, and the moves around the wall are boundary following."""
    occ = np.zeros((4, 11, 11), bool)
    occ[:, 2:9, 5] = True  # a wall between start and goal
    occ[1, 5, 2:9] = True  # map 1: a cross
    occ[2, 0:11, 7] = True  # map 2: the goal walled off (a failure, trajectory kept)
    s, g = np.array([[5, 1]] * 4), np.array([[5, 9]] * 4)
    p = make_problems(occ, s, g)
    r = planners.make(name, trace=True).plan(None, p)
    plain = planners.make(name).plan(None, p)
    np.testing.assert_array_equal(np.asarray(plain.path), np.asarray(r.path))
    pts, n, mode = (np.asarray(r.extras[k]) for k in ("trace_points", "trace_len", "trace_mode"))
    np.testing.assert_array_equal(n, np.asarray(r.extras["trajectory_len"]))
    for i in range(4):
        t = pts[i, : n[i]].astype(int)
        assert tuple(t[0]) == (5, 1)
        for a, b in zip(t[:-1], t[1:]):
            d = b - a
            assert np.abs(d).max() == 1 and legal(occ[i], a[0], a[1], d[0], d[1])
        foot = np.zeros((11, 11), bool)
        for r0, c0 in t:
            foot[max(r0 - 1, 0) : r0 + 2, max(c0 - 1, 0) : c0 + 2] = True
        np.testing.assert_array_equal(foot, np.asarray(r.visited[i]))
        m = mode[i, 1 : n[i]]
        assert set(np.unique(m)) <= ({0, 1, 2} if name == "bug1" else {0, 1})
        assert 1 in m  # followed a wall
        assert (0 in m) == (i != 1)  # moved to the goal, except on the cross: its arm is the first step's
    assert int(r.path_len[2]) == 0 and n[2] > 1  # the walled-off goal: a failure with its trajectory


def _potential64(occ, goal, influence=3.0):
    """The potential field's ``U`` in float64, the obstacle distance by brute force over the
    blocked cells and the cells just outside the map (outside is blocked)."""
    h, w = occ.shape
    pad = np.ones((h + 2, w + 2), bool)
    pad[1:-1, 1:-1] = occ
    obs = np.argwhere(pad) - 1
    rr, cc = np.mgrid[0:h, 0:w]
    d = np.sqrt(((rr[..., None] - obs[:, 0]) ** 2 + (cc[..., None] - obs[:, 1]) ** 2).min(-1))
    att = np.hypot(rr - goal[0], cc - goal[1])
    with np.errstate(divide="ignore"):
        rep = np.where(d <= influence, 0.5 * (1.0 / d - 1.0 / influence) ** 2, 0.0)
    return np.where(occ, np.inf, att + rep)


def test_potential_field_trace_is_the_descent(problems):
    """Every traced move is legal and goes to the legal neighbour of lowest potential (a float64
    potential written here), which is lower than the current cell's; the trace is the walk."""
    r = planners.make("potential_field", trace=True).plan(None, problems)
    pts, n = np.asarray(r.extras["trace_points"]), np.asarray(r.extras["trace_len"])
    np.testing.assert_array_equal(n, np.asarray(r.extras["trajectory_len"]))
    for i in range(problems.batch_size):
        occ, s, g = _np(problems, i)
        U = _potential64(occ, g)
        t = pts[i, : n[i]].astype(int)
        assert tuple(t[0]) == tuple(s)
        for a, b in zip(t[:-1], t[1:]):
            d = b - a
            assert legal(occ, a[0], a[1], d[0], d[1]) and U[tuple(b)] < U[tuple(a)]
            best = min(U[a[0] + dr, a[1] + dc] for dr, dc in MOVES if legal(occ, a[0], a[1], dr, dc))
            assert U[tuple(b)] <= best + 1e-4
        if int(r.path_len[i]):
            assert tuple(t[-1]) == tuple(g)
    assert "trace_points" not in planners.make("potential_field").plan(None, problems).extras


def test_learned_trace_is_the_rollout():
    occ = np.zeros((1, 12, 12), bool)
    occ[0, 3:9, 6] = True
    p = make_problems(occ, np.array([[6, 1]]), np.array([[6, 10]]))
    pl = planners.make("vin", init_seed=0, trace=True)  # an untrained net: any rollout will do
    r = pl.plan(None, p)
    n = int(r.extras["trace_len"][0])
    assert n == int(r.path_len[0]) >= 1
    t = np.asarray(r.extras["trace_points"][0, :n]).astype(int)
    assert tuple(t[0]) == (6, 1)
    mv = set(map(tuple, pl.movement.moves(2)))
    for a, b in zip(t[:-1], t[1:]):
        assert tuple(b - a) in mv and not occ[0][tuple(b)]
    assert "trace_points" not in planners.make("vin", init_seed=0).plan(None, p).extras


def _free_segment(occ, a, b, n=400):
    """Dense samples along ``a -> b`` all in free cells (nearest cell; a necessary condition of
    the supercover rule the planners use)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    cells = np.rint(a + t * (b - a)).astype(int)
    return not occ[cells[:, 0], cells[:, 1]].any()


def _edges(pts, par):
    pts = np.asarray(pts, np.float64)
    return {tuple(sorted((tuple(np.round(pts[p], 4)), tuple(np.round(pts[i], 4))))) for i, p in enumerate(par) if p >= 0}


@pytest.mark.parametrize("name", ["rrt", "rrt_connect"])
def test_ompl_tree_trace_is_the_tree(problems, name):
    """The trace of RRT / RRT-Connect (recorded from the collision callbacks) is a tree in
    insertion order rooted at the start (and goal): one point per vertex, parents earlier, free
    edges, and the same edge set as OMPL's own planner data (``search_space="planner_data"``)."""
    key = jax.random.key(1)
    r = planners.make(name, trace=True, workers=1).plan(key, problems)
    ref = planners.make(name, trace=True, workers=1, search_space="planner_data").plan(key, problems)
    plain = planners.make(name, workers=1).plan(key, problems)
    np.testing.assert_array_equal(np.asarray(plain.path), np.asarray(r.path))
    assert not any(k.startswith("trace") for k in plain.extras)
    roots = 2 if name == "rrt_connect" else 1
    for i in range(problems.batch_size):
        occ, s, g = _np(problems, i)
        n = int(r.extras["trace_len"][i])
        pts, par = np.asarray(r.extras["trace_points"][i, :n], np.float64), np.asarray(r.extras["trace_parent"][i, :n])
        assert n == int(r.expansions[i])  # a tree: each point is a new vertex
        np.testing.assert_array_equal(pts[0], s)
        if roots == 2:
            np.testing.assert_array_equal(pts[1], g)
        assert np.all(par[:roots] == -1) and np.all((0 <= par[roots:]) & (par[roots:] < np.arange(roots, n)))
        assert all(_free_segment(occ, pts[p], pts[j]) for j, p in enumerate(par) if p >= 0)
        m = int(ref.extras["trace_len"][i])
        assert _edges(pts, par) == _edges(np.asarray(ref.extras["trace_points"][i, :m]), np.asarray(ref.extras["trace_parent"][i, :m]))
        if name == "rrt" and int(r.path_len[i]):  # the path is the tree's branch to the goal
            path = np.asarray(r.path[i, : int(r.path_len[i])], np.float64)
            if bool(r.extras["goal_appended"][i]):
                path = path[:-1]
            j = int(np.flatnonzero(np.all(np.abs(pts - path[-1]) < 1e-4, 1))[0])
            walk = [j]
            while par[walk[-1]] >= 0:
                walk.append(int(par[walk[-1]]))
            np.testing.assert_allclose(pts[walk[::-1]], path, atol=1e-4)


def test_tree_trace_on_a_hand_made_record():
    """Roots first, an edge recorded towards the tree (a goal tree's) reversed, a roadmap edge
    between known points repeating its end, an edge of two new points, an isolated vertex."""
    from pbjax.planners.trace import tree_trace

    s, g = (0.0, 0.0), (5.0, 5.0)
    ea = np.array([[0, 0], [4, 5], [1, 1], [2, 2]], float)
    eb = np.array([[1, 1], [5, 5], [4, 5], [3, 3]], float)
    verts = np.array([[0, 0], [1, 1], [5, 5], [4, 5], [2, 2], [3, 3], [9, 9]], float)
    pts, par = tree_trace((s, g), ea, eb, verts)
    np.testing.assert_array_equal(pts, [[0, 0], [5, 5], [1, 1], [4, 5], [4, 5], [2, 2], [3, 3], [9, 9]])
    np.testing.assert_array_equal(par, [-1, -1, 0, 1, 2, -1, 5, -1])


def _branch(pts, par, end):
    """The tree's points from the root to the first point equal to ``end``."""
    j = int(np.flatnonzero(np.all(np.abs(pts - end) < 1e-4, 1))[0])
    walk = [j]
    while par[walk[-1]] >= 0:
        walk.append(int(par[walk[-1]]))
    return pts[walk[::-1]]


def test_rt_trace_is_the_tree(problems):
    """``rt``'s trace: its tree in insertion order from the start, parents earlier, free edges
    (dense samples), one vertex per expansion, and the path is the branch to the goal."""
    r = planners.make("rt", trace=True, max_iterations=400).plan(jax.random.key(0), problems)
    assert r.extras["trace_points"].shape == (problems.batch_size, 402, 2)
    for i in range(problems.batch_size):
        occ, s, _ = _np(problems, i)
        n = int(r.extras["trace_len"][i])
        assert n == int(r.expansions[i])
        pts, par = np.asarray(r.extras["trace_points"][i, :n], np.float64), np.asarray(r.extras["trace_parent"][i])
        np.testing.assert_array_equal(pts[0], s)
        assert par[0] == -1 and np.all((0 <= par[1:n]) & (par[1:n] < np.arange(1, n))) and np.all(par[n:] == -1)
        assert all(_free_segment(occ, pts[par[j]], pts[j]) for j in range(1, n))
        if int(r.path_len[i]):
            path = np.asarray(r.path[i, : int(r.path_len[i])], np.float64)
            np.testing.assert_allclose(_branch(pts, par, path[-1]), path, atol=1e-5)


def test_rt_trace_off_compiles_the_same_function(problems):
    from pbjax.planners import rt_jax

    b = problems.batch_size
    args = (problems.maps, np.arange(b, dtype=np.int32), problems.start, problems.goal, problems.extent,
            rt_jax.problem_keys(jax.random.key(0), b), np.full(b, 5.0, np.float32), np.float32(0.05), np.float32(0.499))
    kw = dict(n_iter=50, max_len=52, lanes=8, cap=16)
    text = rt_jax._rt_kernel.lower(*args, **kw).as_text()
    assert rt_jax._rt_kernel.lower(*args, **kw, trace=False).as_text() == text
    assert rt_jax._rt_kernel.lower(*args, **kw, trace=True).as_text() != text  # the check can fail
    assert planners.make("rt").trace is False and planners.make("rt", trace=False) == planners.make("rt")


def test_every_registered_planner_takes_the_trace_option():
    """Every planner can record its search (#25): its factory takes ``trace``."""
    import inspect

    missing = [n for n in planners.names() if "trace" not in inspect.signature(planners.info(n).factory).parameters]
    assert not missing, missing
