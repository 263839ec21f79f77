"""WPN (``wpn``) and WPN-view (``wpn_view``): what they guarantee whatever the global kernel proposes.

Oracles, all independent of the planners: a plain step-by-step legality check (each step one of
the 8 moves, no corner cutting, free cells), a plain Dijkstra (heapq) for optimal costs and
reachability, and a plain numpy ray cast for what the WPN-view agent can have seen. Most tests use
deliberately bad global kernels registered here (random cells, walls and out-of-map cells
included; nothing at all; a straight line through the walls; cells in a sealed room), so the
guarantee never rests on a trained network; one test uses the shipped ``vin``.
"""

from __future__ import annotations

import heapq
import math
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pbjax
from pbjax.eval import metrics
from pbjax.planners import make
from pbjax.planners.registry import register, unregister
from pbjax.types import PlanResult

MOVES = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


# ---------------------------------------------------------------------------------------------
# oracles


def _free(occ, c):
    return 0 <= c[0] < occ.shape[0] and 0 <= c[1] < occ.shape[1] and not occ[c[0], c[1]]


def _step_ok(occ, a, b):
    d = (b[0] - a[0], b[1] - a[1])
    if d not in MOVES or not _free(occ, a) or not _free(occ, b):
        return False
    return d[0] == 0 or d[1] == 0 or (_free(occ, (a[0] + d[0], a[1])) and _free(occ, (a[0], a[1] + d[1])))


def legal(occ, path, n, start, goal=None):
    """Integer cells from ``start`` (to ``goal`` when given), every step a legal 8-move."""
    p = np.asarray(path)[:n]
    if n < 1 or not np.all(p == np.round(p)):
        return False
    p = [tuple(int(v) for v in q) for q in p]
    if p[0] != tuple(start) or (goal is not None and p[-1] != tuple(goal)) or not _free(occ, p[0]):
        return False
    return all(_step_ok(occ, a, b) for a, b in zip(p[:-1], p[1:]))


def cost(path, n):
    p = np.asarray(path, np.float64)[:n]
    return float(np.sqrt((np.diff(p, axis=0) ** 2).sum(1)).sum()) if n > 1 else 0.0


def dijkstra(occ, s):
    """Optimal costs from ``s`` to every cell (inf = unreachable)."""
    dist = np.full(occ.shape, np.inf)
    dist[tuple(s)] = 0.0
    pq = [(0.0, tuple(s))]
    while pq:
        d, a = heapq.heappop(pq)
        if d > dist[a]:
            continue
        for m in MOVES:
            b = (a[0] + m[0], a[1] + m[1])
            if _free(occ, b) and _step_ok(occ, a, b):
                nd = d + math.hypot(*m)
                if nd < dist[b] - 1e-12:
                    dist[b] = nd
                    heapq.heappush(pq, (nd, b))
    return dist


def rays_seen(occ, cells, view=32, reach=32):
    """Every cell the WPN-view rays from ``cells`` reach, up to and including the first blocked
    one: ray ``d`` (a cell at Chebyshev distance ``view``) visits ``round(s d / view)``, ``s = 1 ..
    reach``, rounded half away from zero (exact fractions)."""

    def rnd(x):
        return int(math.copysign(math.floor(abs(x) + Fraction(1, 2)), x))

    ring = [(dr, dc) for dr in range(-view, view + 1) for dc in range(-view, view + 1) if max(abs(dr), abs(dc)) == view]
    seen = np.zeros(occ.shape, bool)
    for c in cells:
        seen[c[0], c[1]] = True
        for dr, dc in ring:
            for s in range(1, reach + 1):
                q = (c[0] + rnd(Fraction(s * dr, view)), c[1] + rnd(Fraction(s * dc, view)))
                if not (0 <= q[0] < occ.shape[0] and 0 <= q[1] < occ.shape[1]):
                    break
                seen[q] = True
                if occ[q]:
                    break
    return seen


# ---------------------------------------------------------------------------------------------
# deliberately bad global kernels


class _Kernel:
    """A global kernel whose "rollout" is ``propose(occ, start, goal, rng) -> [T, 2]`` per problem."""

    movement = pbjax.moves.MOVINGAI

    def __init__(self, name, propose, length=40):
        self.name, self.propose, self.length = name, propose, length

    def plan(self, key, problems):
        rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**30)))
        occ = np.asarray(problems.occupancy)
        s, g = np.asarray(problems.start), np.asarray(problems.goal)
        b = problems.batch_size
        path = np.zeros((b, self.length, 2), np.float32)
        n = np.zeros(b, np.int32)
        for i in range(b):
            p = np.asarray(self.propose(occ[i], s[i], g[i], rng), np.float32).reshape(-1, 2)[: self.length]
            n[i] = len(p)
            if len(p):
                path[i, : len(p)] = p
                path[i, len(p) :] = p[-1]
        return PlanResult(jnp.asarray(path), jnp.asarray(n), None, jnp.asarray(n), {})


def _random_cells(occ, s, g, rng):  # anywhere, walls and outside the map included
    h, w = occ.shape
    return np.concatenate([[s], rng.integers(-2, max(h, w) + 2, (30, 2))])


def _nothing(occ, s, g, rng):
    return np.zeros((0, 2))


def _through_walls(occ, s, g, rng):  # the straight line start -> goal, walls and all
    t = np.linspace(0, 1, 30)[:, None]
    return np.rint(s + t * (g - s))


BAD = {"wpn_test_random": _random_cells, "wpn_test_nothing": _nothing, "wpn_test_line": _through_walls}


@pytest.fixture(scope="module", autouse=True)
def bad_kernels():
    for name, f in BAD.items():
        register(name, lambda f=f, name=name: _Kernel(name, f), family="learned", dims=(2,), overwrite=True)
    yield
    for name in BAD:
        unregister(name)


# ---------------------------------------------------------------------------------------------
# problems


@pytest.fixture(scope="module")
def maps():
    """Twelve solvable 20x20 problems: random fills of 10-35 % (test data, seeded), start and goal
    drawn in one component by the Dijkstra oracle, at least 8 cells apart."""
    rng = np.random.default_rng(7)
    occs, starts, goals = [], [], []
    while len(occs) < 12:
        occ = rng.random((20, 20)) < 0.1 + 0.25 * len(occs) / 12
        free = np.argwhere(~occ)
        s = free[rng.integers(len(free))]
        far = [c for c in free if np.isfinite(dijkstra_cache(occ, s)[tuple(c)]) and np.hypot(*(c - s)) >= 8]
        if far:
            occs.append(occ)
            starts.append(s)
            goals.append(far[rng.integers(len(far))])
    return pbjax.make_problems(np.stack(occs), np.stack(starts), np.stack(goals))


def dijkstra_cache(occ, s, _memo={}):
    key = (occ.tobytes(), tuple(s))
    if key not in _memo:
        _memo[key] = dijkstra(occ, s)
    return _memo[key]


@pytest.fixture(scope="module")
def optimal(maps):
    occ, s, g = np.asarray(maps.occupancy), np.asarray(maps.start), np.asarray(maps.goal)
    return np.asarray([dijkstra_cache(occ[i], s[i])[tuple(g[i])] for i in range(maps.batch_size)])


def _check_solved(problems, res, optimal, judge=False):
    occ, s, g = np.asarray(problems.occupancy), np.asarray(problems.start), np.asarray(problems.goal)
    path, plen = np.asarray(res.path), np.asarray(res.path_len)
    for i in range(problems.batch_size):
        assert np.isfinite(optimal[i])
        assert legal(occ[i], path[i], int(plen[i]), s[i], g[i]), f"problem {i}: {path[i, :plen[i]].tolist()}"
        assert cost(path[i], int(plen[i])) >= optimal[i] - 1e-6
    if judge:  # and pbjax.eval agrees
        assert np.all(np.asarray(metrics(problems, res)["success"]))


@pytest.mark.parametrize("kernel", sorted(BAD))
def test_wpn_solves_every_solvable_problem_whatever_the_proposals(maps, optimal, kernel):
    res = make("wpn", global_kernel=kernel, every=3).plan(jax.random.key(0), maps)
    _check_solved(maps, res, optimal)
    # the search space holds every cell of the path (A* expands each cell of a segment it returns)
    vis, path, plen = np.asarray(res.visited), np.asarray(res.path).astype(int), np.asarray(res.path_len)
    for i in range(maps.batch_size):
        assert vis[i][path[i, : plen[i], 0], path[i, : plen[i], 1]].all()


def test_wpn_with_the_shipped_vin_is_near_optimal(maps, optimal):
    res = make("wpn", global_kernel="vin").plan(jax.random.key(0), maps)
    _check_solved(maps, res, optimal, judge=True)
    dev = [cost(np.asarray(res.path)[i], int(res.path_len[i])) / optimal[i] - 1 for i in range(maps.batch_size)]
    assert np.mean(dev) < 0.05, dev


def _sealed_room():
    """A 16x16 map with a sealed 4x4 room (walls all round) and its proposals inside the room."""
    occ = np.zeros((16, 16), bool)
    occ[5:11, 5:11] = True
    occ[6:10, 6:10] = False  # free but sealed off
    return occ


def _into_the_room(occ, s, g, rng):
    return [s, (7, 7), (8, 8), (7, 8), (1, 14), (8, 7), (9, 9)]


def test_unreachable_proposals_are_dropped_and_the_goal_still_reached():
    occ = _sealed_room()
    p = pbjax.make_problems(np.stack([occ, occ]), np.asarray([[1, 1], [14, 2]]), np.asarray([[14, 14], [1, 13]]))
    opt = np.asarray([dijkstra(occ, (1, 1))[14, 14], dijkstra(occ, (14, 2))[1, 13]])
    for rounds in (1, 3):
        planner = make("wpn", global_kernel=_Kernel("room", _into_the_room), max_rounds=rounds)
        res = planner.plan(jax.random.key(0), p)
        _check_solved(p, res, opt)
        wp = np.asarray(res.extras["waypoints"]).astype(int)
        nwp = np.asarray(res.extras["num_waypoints"])
        for i in range(2):  # no accepted waypoint inside the sealed room
            assert not any(6 <= r < 10 and 6 <= c < 10 for r, c in wp[i, : nwp[i]])
            assert tuple(wp[i, nwp[i] - 1]) == tuple(np.asarray(p.goal)[i])
    assert int(res.extras["rounds"][0]) >= 2  # the chain went on after the dropped waypoints


def test_unsolvable_problems_fail_with_a_legal_partial_path():
    occ = _sealed_room()
    p = pbjax.make_problems(np.stack([occ, occ]), np.asarray([[1, 1], [7, 7]]), np.asarray([[8, 8], [14, 14]]))
    for name in ("wpn", "wpn_view"):
        res = make(name, global_kernel="wpn_test_line").plan(jax.random.key(0), p)
        path, plen = np.asarray(res.path), np.asarray(res.path_len)
        for i in range(2):
            assert legal(occ, path[i], int(plen[i]), np.asarray(p.start)[i]), (name, i)
            assert tuple(path[i, plen[i] - 1].astype(int)) != tuple(np.asarray(p.goal)[i])
    assert np.all(np.asarray(res.extras["stop"]) == 2)  # wpn_view: no path on the seen map


def test_trace_and_waypoint_shapes(maps):
    res = make("wpn", global_kernel="wpn_test_random", every=3, trace=True).plan(jax.random.key(0), maps)
    b, (h, w) = maps.batch_size, maps.shape
    tr = np.asarray(res.extras["trace"])
    assert tr.shape == (b, h, w) and tr.dtype == np.int32
    np.testing.assert_array_equal(tr >= 0, np.asarray(res.visited))
    assert np.all(tr.reshape(b, -1).max(1) < np.asarray(res.expansions))
    wp, nwp = np.asarray(res.extras["waypoints"]), np.asarray(res.extras["num_waypoints"])
    assert wp.ndim == 3 and wp.shape[0] == b and wp.shape[2] == 2
    path, plen = np.asarray(res.path), np.asarray(res.path_len)
    for i in range(b):  # the waypoints lie on the path, in order, start first and goal last
        cells = [tuple(q) for q in path[i, : plen[i]].astype(int)]
        at = [0]
        for q in wp[i, 1 : nwp[i]].astype(int):
            at.append(cells.index(tuple(q), at[-1] + 1))  # raises when a waypoint is not ahead on the path
        assert tuple(wp[i, 0]) == cells[0] and at[-1] == plen[i] - 1
    # the same plan without the trace
    plain = make("wpn", global_kernel="wpn_test_random", every=3).plan(jax.random.key(0), maps)
    np.testing.assert_array_equal(np.asarray(plain.path), path)


def test_bad_options_are_named():
    with pytest.raises(ValueError, match="every"):
        make("wpn", global_kernel="wpn_test_line", every=0)
    with pytest.raises(ValueError, match="max_rounds"):
        make("wpn", global_kernel="wpn_test_line", max_rounds=0)
    with pytest.raises(ValueError, match="global_kernel"):
        make("wpn", global_kernel="wpn")
    with pytest.raises(KeyError, match="no_such_planner"):
        make("wpn", global_kernel="no_such_planner")
    with pytest.raises(ValueError, match="max_replans"):
        make("wpn_view", global_kernel="wpn_test_line", max_replans=0)
    with pytest.raises(ValueError, match="view"):
        make("wpn_view", global_kernel="wpn_test_line", view=0)
    with pytest.raises(ValueError, match="reach"):
        make("wpn_view", global_kernel="wpn_test_line", reach=0)
    with pytest.raises(ValueError, match="replan_every"):
        make("wpn_view", global_kernel="wpn_test_line", replan_every=0)


# ---------------------------------------------------------------------------------------------
# WPN-view


@pytest.mark.parametrize("view,reach", [(32, 32), (1, 20), (3, 5)])
def test_wpn_view_solves_with_legal_walks(maps, optimal, view, reach):
    planner = make("wpn_view", global_kernel="wpn_test_random", every=3, trace=True, view=view, reach=reach,
                   global_every=2)
    res = planner.plan(jax.random.key(0), maps)
    _check_solved(maps, res, optimal)
    occ = np.asarray(maps.occupancy)
    path, plen, seen = np.asarray(res.path).astype(int), np.asarray(res.path_len), np.asarray(res.extras["seen"])
    np.testing.assert_array_equal(np.asarray(res.extras["trace_points"]), path)  # the trace is the walk
    np.testing.assert_array_equal(np.asarray(res.extras["trace_len"]), plen)
    assert seen.shape == (maps.batch_size,) + maps.shape and seen.dtype == bool
    for i in range(maps.batch_size):  # what it reports seen is exactly what the rays from its walk reach
        np.testing.assert_array_equal(seen[i], rays_seen(occ[i], path[i, : plen[i]], view, reach), err_msg=f"problem {i}")
    # without the trace (no seen cells kept) it walks the same: the cells it learns are the same
    plain = make("wpn_view", global_kernel="wpn_test_random", every=3, view=view, reach=reach, global_every=2)
    other = plain.plan(jax.random.key(0), maps)
    for f in ("path", "path_len", "expansions", "visited"):
        np.testing.assert_array_equal(np.asarray(getattr(other, f)), np.asarray(getattr(res, f)), err_msg=f)


def _hidden_room_pair():
    """Two 16x16 maps that differ only in rows 0-2, behind a solid wall on row 3."""
    a = np.zeros((16, 16), bool)
    a[3, :] = True
    a[9, 4:12] = True  # something to plan around
    b = a.copy()
    b[0:3, ::2] = True  # the hidden region, different
    return a, b


@pytest.mark.parametrize("kernel", ["wpn_test_line", "vin"])
def test_wpn_view_never_reads_a_cell_it_has_not_seen(kernel):
    a, b = _hidden_room_pair()
    start, goal = np.asarray([13, 1]), np.asarray([5, 14])
    p = pbjax.make_problems(np.stack([a, b]), np.stack([start, start]), np.stack([goal, goal]))
    res = make("wpn_view", global_kernel=kernel).plan(jax.random.key(0), p)
    path, plen = np.asarray(res.path).astype(int), np.asarray(res.path_len)
    assert plen[0] == plen[1]
    np.testing.assert_array_equal(path[0], path[1])
    for f in ("expansions", "visited"):
        np.testing.assert_array_equal(np.asarray(getattr(res, f))[0], np.asarray(getattr(res, f))[1])
    assert legal(a, path[0], plen[0], start, goal)
    # the test means something: the rays from the walk never reached the differing cells
    assert not rays_seen(a, path[0, : plen[0]])[0:3].any()


def test_wpn_view_replans_when_a_wall_comes_into_view():
    wall = np.zeros((16, 16), bool)
    wall[7:10, 3] = True  # in view from the start: the plan goes round it
    wall[5:12, 9] = True  # in its shadow: seen only once the agent has walked round it
    start, goal = np.asarray([8, 1]), np.asarray([8, 14])
    assert not rays_seen(wall, [start])[5:12, 9].any()
    empty = np.zeros_like(wall)
    p = pbjax.make_problems(np.stack([wall, empty]), np.stack([start, start]), np.stack([goal, goal]))
    for kernel in ("wpn_test_line", "vin"):
        res = make("wpn_view", global_kernel=kernel).plan(jax.random.key(0), p)
        replans = np.asarray(res.extras["replans"])
        assert replans[0] >= 1 and replans[1] == 0, kernel
        path, plen = np.asarray(res.path), np.asarray(res.path_len)
        assert legal(wall, path[0], plen[0], start, goal) and legal(empty, path[1], plen[1], start, goal)
        assert cost(path[1], plen[1]) == pytest.approx(13.0)  # the empty map: straight to the goal


def test_wpn_view_compiles_per_shape_not_per_round():
    """Over 80 problems the rounds' batches shrink as walks finish; the walk's and the A*
    rounds' calls come in fixed sets of sizes, so a second batch of the same shape (other
    maps, other round sizes) compiles neither."""
    import pbjax.planners.astar as astar_mod
    import pbjax.planners.wpn as wpn_mod
    from pbjax.maps import generate

    def batch(seed):
        return generate("uniform", jax.random.key(seed), 80, shape=(16, 16))

    planner = make("wpn_view", global_kernel="wpn_test_line")
    planner.plan(jax.random.key(0), batch(1))
    n, a = wpn_mod._follow._cache_size(), astar_mod._astar_jit._cache_size()
    res = planner.plan(jax.random.key(0), batch(2))
    assert wpn_mod._follow._cache_size() == n and astar_mod._astar_jit._cache_size() == a
    assert np.asarray(res.extras["replans"]).max() >= 1  # rounds after the first happened


def test_wpn_view_replanning_rounds_call_astar_unpadded(maps):
    """A round of 10 problems searches in calls of 8, 1 and 1 (no padding rows), each
    problem on its own seen map, with A*'s own result for that problem alone."""
    import pbjax.planners.wpn as wpn_mod

    assert wpn_mod._chunk_sizes(32) == [32, 8, 1] and wpn_mod._chunk_sizes(1) == [1]
    planner = make("wpn_view", global_kernel="wpn_test_line")
    sizes, local = [], planner.inner.local

    class Counting:
        def plan(self, key, problems):
            sizes.append(problems.batch_size)
            return local.plan(key, problems)

    planner.inner.local = Counting()
    known = np.asarray(maps.occupancy).copy()
    act = np.arange(1, 11)  # ten of the batch's problems
    pos, goal = np.asarray(maps.start)[act], np.asarray(maps.goal)[act]
    visited = jnp.zeros(known.shape, bool)
    path, plen, exp, visited = planner._seen_astar(known, act, pos, goal, visited)
    assert sizes == [8, 1, 1]
    alone = local.plan(jax.random.key(0), maps[act])
    np.testing.assert_array_equal(plen, np.asarray(alone.path_len))
    np.testing.assert_array_equal(exp, np.asarray(alone.expansions))
    for i in range(len(act)):
        np.testing.assert_array_equal(path[i, : plen[i]], np.asarray(alone.path[i, : plen[i]]).astype(int))
    v = np.asarray(visited)
    np.testing.assert_array_equal(v[act], np.asarray(alone.visited))
    assert not v[0].any() and not v[11:].any()


def test_toward_goal_keeps_only_approaching_waypoints(maps, optimal):
    res = make("wpn", global_kernel="wpn_test_random", every=1, toward_goal=True).plan(jax.random.key(1), maps)
    _check_solved(maps, res, optimal)
    wp, nwp, g = np.asarray(res.extras["waypoints"]), np.asarray(res.extras["num_waypoints"]), np.asarray(maps.goal)
    for i in range(maps.batch_size):
        d = np.abs(wp[i, : nwp[i]] - g[i])
        octile = d.max(1) + (math.sqrt(2) - 1) * d.min(1)
        assert np.all(np.diff(octile) < 0), octile


def test_wpn_view_with_fresh_proposals_every_round_or_once(maps, optimal):
    for every_round in (1, None):
        res = make("wpn_view", global_kernel="wpn_test_random", global_every=every_round).plan(jax.random.key(0), maps)
        _check_solved(maps, res, optimal)


def test_wpn_view_replan_every_k_moves(maps, optimal):
    """``replan_every=k``: a plan is walked at most ``k`` moves; on an empty 16x16 map the
    13-move straight path takes rounds of 4, 4, 4 and 1 moves (3 replans), same path."""
    empty = np.zeros((1, 16, 16), bool)
    p = pbjax.make_problems(empty, np.asarray([[8, 1]]), np.asarray([[8, 14]]))
    for k, want in ((4, 3), (13, 0), (1, 12), (None, 0)):
        res = make("wpn_view", global_kernel="wpn_test_line", replan_every=k).plan(jax.random.key(0), p)
        assert int(res.extras["replans"][0]) == want, k
        assert int(res.extras["stop"][0]) == 1 and cost(np.asarray(res.path[0]), int(res.path_len[0])) == pytest.approx(13.0)
    res = make("wpn_view", global_kernel="wpn_test_random", replan_every=3).plan(jax.random.key(0), maps)
    _check_solved(maps, res, optimal)


def test_rollout_waypoints_hand_computed():
    from pbjax.planners.wpn import rollout_waypoints

    occ = np.zeros((1, 6, 6), bool)
    occ[0, 1, 1] = True  # a blocked proposal: dropped
    roll = [(0, 0), (0, 1), (1, 1), (1, 0), (0, 1), (-1, 3), (1, 2), (2, 3), (3, 4), (2, 4)]
    path = np.asarray([roll + [roll[-1]] * 2], np.float32)
    cand, count = rollout_waypoints(path, [len(roll)], occ, [[0, 0]], [[5, 5]], every=2, width=8)
    # loop (0,1) -> (1,0) -> (0,1) cut, (-1,3) outside, cut at the closest approach (3,4)
    # (octile 2.41 to the goal against 3.41 for the last cell): (0,0) (0,1) (1,2) (2,3) (3,4);
    # every 2nd cell and the last, then the goal
    assert count.tolist() == [4]
    assert cand[0, :4].tolist() == [[0, 0], [1, 2], [3, 4], [5, 5]]
    assert cand[0, 4:].tolist() == [[5, 5]] * 4
    # a rollout that reaches the goal stops there; an empty one leaves start and goal
    cand, count = rollout_waypoints(np.asarray([[(0, 0), (1, 1), (2, 2), (2, 2)], [(0, 0)] * 4], np.float32), [3, 0],
                                    np.zeros((2, 6, 6), bool), [[0, 0], [0, 0]], [[2, 2], [4, 1]], every=5, width=4)
    assert count.tolist() == [2, 2]
    assert cand[0, :2].tolist() == [[0, 0], [2, 2]] and cand[1, :2].tolist() == [[0, 0], [4, 1]]


def test_shortcut_never_lengthens_and_helps_bad_proposals(maps, optimal):
    plain = make("wpn", global_kernel="wpn_test_random", every=1).plan(jax.random.key(2), maps)
    short = make("wpn", global_kernel="wpn_test_random", every=1, shortcut=True).plan(jax.random.key(2), maps)
    _check_solved(maps, short, optimal)
    a = [cost(np.asarray(plain.path)[i], int(plain.path_len[i])) for i in range(maps.batch_size)]
    b = [cost(np.asarray(short.path)[i], int(short.path_len[i])) for i in range(maps.batch_size)]
    assert all(y <= x + 1e-9 for x, y in zip(a, b)) and sum(b) < sum(a) - 1.0
    assert np.all(np.asarray(short.expansions) >= np.asarray(plain.expansions))
