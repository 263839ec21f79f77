"""``dijkstra`` planner: costs against scipy's Dijkstra, legal paths, search space, failures."""

import jax
import numpy as np
import pytest

import pbjax.maps as maps
import pbjax.planners as planners
from field_oracle import random_maps, scipy_field
from pbjax import make_problems
from pbjax.moves import MovementModel, path_cost, path_is_legal
from pbjax.types import validate_result


def _problems(occ, rng):
    starts, goals = [], []
    for m in occ:
        free = np.argwhere(~m)
        starts.append(free[rng.integers(0, len(free))])
        goals.append(free[rng.integers(0, len(free))])
    return make_problems(occ, np.array(starts, np.int32), np.array(goals, np.int32))


def _check(p, r, conn=None, cc=False):
    validate_result(r, p)
    occ, st, gl = map(np.asarray, (p.occupancy, p.start, p.goal))
    nd = occ.ndim - 1
    conn = conn or {2: 8, 3: 26}[nd]
    for i in range(len(occ)):
        ref = scipy_field(occ[i], st[i], conn, cc)
        opt = ref[tuple(gl[i])]
        n = int(r.path_len[i])
        if np.isinf(opt):
            assert n == 0 and not bool(r.extras["truncated"][i])
            vis = np.isfinite(ref)  # Dijkstra runs until its queue is empty
        else:
            path = np.asarray(r.path[i])
            assert path_is_legal(occ[i], path, n, start=st[i], goal=gl[i], movement=MovementModel(connectivity=conn, corner_cutting=cc))
            assert abs(path_cost(path, n) - opt) <= 1e-9 * max(opt, 1)
            assert (path[n:] == path[n - 1]).all()
            vis = np.isfinite(ref) & (ref <= opt + 1e-4 * max(1, opt))
        got = np.asarray(r.visited[i])
        # cells at exactly the goal's distance may or may not be settled first: allow only those
        diff = got != vis
        assert np.all(np.abs(ref[diff] - opt) <= 1e-4 * max(1, opt)) if diff.any() else True
        assert int(r.expansions[i]) == int(got.sum())


IMPLS = ["compiled", "jax"]  # the CPU's compiled search and the distance-field kernel


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("fam", ["uniform", "block", "house"])
def test_generated_maps_match_scipy(fam, impl):
    p = maps.generate(fam, jax.random.key(11), 10, shape=(64, 64))
    r = planners.make("dijkstra", impl=impl).plan(jax.random.key(0), p)
    _check(p, r)


@pytest.mark.parametrize("impl", IMPLS)
def test_random_2d_options_match_scipy(impl):
    occ, _ = random_maps(21, 9, (19, 27))
    p = _problems(occ, np.random.default_rng(1))
    for conn, cc in [(4, False), (8, True)]:
        r = planners.make("dijkstra", connectivity=conn, corner_cutting=cc, impl=impl).plan(jax.random.key(0), p)
        _check(p, r, conn, cc)


@pytest.mark.parametrize("impl", IMPLS)
def test_random_3d_matches_scipy(impl):
    occ, _ = random_maps(22, 6, (8, 10, 9))
    p = _problems(occ, np.random.default_rng(2))
    r = planners.make("dijkstra", impl=impl).plan(jax.random.key(0), p)
    _check(p, r)
    r = planners.make("dijkstra", connectivity=6, impl=impl).plan(jax.random.key(0), p)
    _check(p, r, 6)


@pytest.mark.parametrize("impl", IMPLS)
def test_unit_cost_counts_moves(impl):
    # under a unit-cost movement model Dijkstra finds the fewest moves (scipy BFS on the same graph)
    occ, _ = random_maps(23, 6, (15, 17))
    p = _problems(occ, np.random.default_rng(4))
    r = planners.make("dijkstra", unit_cost=True, impl=impl).plan(jax.random.key(0), p)
    validate_result(r, p)
    occ, st, gl = map(np.asarray, (p.occupancy, p.start, p.goal))
    for i in range(len(occ)):
        steps = scipy_field(occ[i], st[i], 8, unit_cost=True)[tuple(gl[i])]
        n = int(r.path_len[i])
        if np.isinf(steps):
            assert n == 0
            continue
        assert path_is_legal(occ[i], r.path[i], n, start=st[i], goal=gl[i])
        assert n - 1 == steps and float(r.extras["cost"][i]) == steps


@pytest.mark.parametrize("impl", IMPLS)
def test_unreachable_goal_gives_empty_path(impl):
    occ = np.zeros((2, 6, 6), bool)
    occ[:, :, 3] = True  # a full wall
    p = make_problems(occ, np.array([[0, 0], [0, 0]], np.int32), np.array([[5, 5], [5, 1]], np.int32))
    r = planners.make("dijkstra", impl=impl).plan(jax.random.key(0), p)
    assert r.path_len.tolist()[0] == 0 and r.path_len.tolist()[1] > 0
    assert int(r.expansions[0]) == 18  # every reachable cell (the left 6x3) is settled


@pytest.mark.parametrize("impl", IMPLS)
def test_too_small_buffer_is_reported_not_cut(impl):
    occ = np.zeros((1, 3, 20), bool)
    p = make_problems(occ, np.array([[1, 0]], np.int32), np.array([[1, 19]], np.int32))
    r = planners.make("dijkstra", max_path_len=10, impl=impl).plan(jax.random.key(0), p)
    assert int(r.path_len[0]) == 0 and bool(r.extras["truncated"][0])
    r = planners.make("dijkstra", max_path_len=20, impl=impl).plan(jax.random.key(0), p)
    assert int(r.path_len[0]) == 20 and not bool(r.extras["truncated"][0])


def test_registry_and_options():
    assert "dijkstra" in planners.names(backend="jax")
    with pytest.raises(TypeError, match="dijkstra"):
        planners.make("dijkstra", heuristic="octile")
    with pytest.raises(ValueError, match="connectivity"):
        planners.make("dijkstra", connectivity=5)
    with pytest.raises(ValueError, match="impl"):
        planners.make("dijkstra", impl="fast")
    with pytest.raises(ValueError, match="threads"):
        planners.make("dijkstra", threads=0)
    occ = np.zeros((1, 4, 4, 4), bool)
    p = make_problems(occ, np.zeros((1, 3), np.int32), np.full((1, 3), 3, np.int32))
    with pytest.raises(ValueError, match="connectivity"):
        planners.make("dijkstra", connectivity=8).plan(jax.random.key(0), p)


@pytest.mark.parametrize("impl", IMPLS)
def test_start_equals_goal(impl):
    occ = np.zeros((1, 5, 5), bool)
    p = make_problems(occ, np.array([[2, 2]], np.int32), np.array([[2, 2]], np.int32))
    r = planners.make("dijkstra", impl=impl).plan(jax.random.key(0), p)
    assert int(r.path_len[0]) == 1 and np.asarray(r.path[0, 0]).tolist() == [2, 2]
    assert int(r.expansions[0]) == 1


def _heap_dijkstra(occ, s, t, connectivity):
    """A plain heapq Dijkstra over the oracle's move graph, float32 sums, settling by
    (cost, flat index) and stopping when the goal is settled: ``(closed set, goal cost)``."""
    import heapq

    from field_oracle import move_graph

    g = move_graph(occ, connectivity).tocsr()
    n = occ.size
    cost = np.full(n, np.inf, np.float32)
    closed = np.zeros(n, bool)
    src, dst = np.ravel_multi_index(tuple(s), occ.shape), np.ravel_multi_index(tuple(t), occ.shape)
    cost[src] = 0
    heap = [(np.float32(0), src)]
    while heap:
        c, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == dst:
            break
        for j in range(g.indptr[u], g.indptr[u + 1]):
            v = g.indices[j]
            nc = np.float32(c + np.float32(g.data[j]))
            if not closed[v] and nc < cost[v]:
                cost[v] = nc
                heapq.heappush(heap, (nc, v))
    return closed.reshape(occ.shape), cost[dst]


@pytest.mark.parametrize("shape,conn", [((23, 31), 8), ((23, 31), 4), ((7, 9, 8), 26)])
def test_compiled_settles_exactly_the_cells_a_heap_dijkstra_settles(shape, conn):
    """The compiled kernel runs Dijkstra on a bucket queue; a heap that settles by (cost, cell)
    settles the same cells (ties with the goal included) and reaches the goal at the same
    float32 cost. Open maps have many exact ties, so the tie order is exercised."""
    occ, _ = random_maps(31, 8, shape)
    occ[:2] = False  # two open maps: ties everywhere
    p = _problems(occ, np.random.default_rng(5))
    r = planners.make("dijkstra", impl="compiled", connectivity=conn).plan(jax.random.key(0), p)
    for i in range(len(occ)):
        closed, c = _heap_dijkstra(occ[i], np.asarray(p.start[i]), np.asarray(p.goal[i]), conn)
        np.testing.assert_array_equal(np.asarray(r.visited[i]), closed)
        assert float(r.extras["cost"][i]) == float(c) or (np.isinf(c) and np.isinf(float(r.extras["cost"][i])))
