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


@pytest.mark.parametrize("fam", ["uniform", "block", "house"])
def test_generated_maps_match_scipy(fam):
    p = maps.generate(fam, jax.random.key(11), 10, shape=(64, 64))
    r = planners.make("dijkstra").plan(jax.random.key(0), p)
    _check(p, r)


def test_random_2d_options_match_scipy():
    occ, _ = random_maps(21, 9, (19, 27))
    p = _problems(occ, np.random.default_rng(1))
    for conn, cc in [(4, False), (8, True)]:
        r = planners.make("dijkstra", connectivity=conn, corner_cutting=cc).plan(jax.random.key(0), p)
        _check(p, r, conn, cc)


def test_random_3d_matches_scipy():
    occ, _ = random_maps(22, 6, (8, 10, 9))
    p = _problems(occ, np.random.default_rng(2))
    r = planners.make("dijkstra").plan(jax.random.key(0), p)
    _check(p, r)
    r = planners.make("dijkstra", connectivity=6).plan(jax.random.key(0), p)
    _check(p, r, 6)


def test_unit_cost_counts_moves():
    # under a unit-cost movement model Dijkstra finds the fewest moves (scipy BFS on the same graph)
    occ, _ = random_maps(23, 6, (15, 17))
    p = _problems(occ, np.random.default_rng(4))
    r = planners.make("dijkstra", unit_cost=True).plan(jax.random.key(0), p)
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


def test_unreachable_goal_gives_empty_path():
    occ = np.zeros((2, 6, 6), bool)
    occ[:, :, 3] = True  # a full wall
    p = make_problems(occ, np.array([[0, 0], [0, 0]], np.int32), np.array([[5, 5], [5, 1]], np.int32))
    r = planners.make("dijkstra").plan(jax.random.key(0), p)
    assert r.path_len.tolist()[0] == 0 and r.path_len.tolist()[1] > 0
    assert int(r.expansions[0]) == 18  # every reachable cell (the left 6x3) is settled


def test_too_small_buffer_is_reported_not_cut():
    occ = np.zeros((1, 3, 20), bool)
    p = make_problems(occ, np.array([[1, 0]], np.int32), np.array([[1, 19]], np.int32))
    r = planners.make("dijkstra", max_path_len=10).plan(jax.random.key(0), p)
    assert int(r.path_len[0]) == 0 and bool(r.extras["truncated"][0])
    r = planners.make("dijkstra", max_path_len=20).plan(jax.random.key(0), p)
    assert int(r.path_len[0]) == 20 and not bool(r.extras["truncated"][0])


def test_registry_and_options():
    assert "dijkstra" in planners.names(backend="jax")
    with pytest.raises(TypeError, match="dijkstra"):
        planners.make("dijkstra", heuristic="octile")
    with pytest.raises(ValueError, match="connectivity"):
        planners.make("dijkstra", connectivity=5)
    occ = np.zeros((1, 4, 4, 4), bool)
    p = make_problems(occ, np.zeros((1, 3), np.int32), np.full((1, 3), 3, np.int32))
    with pytest.raises(ValueError, match="connectivity"):
        planners.make("dijkstra", connectivity=8).plan(jax.random.key(0), p)


def test_start_equals_goal():
    occ = np.zeros((1, 5, 5), bool)
    p = make_problems(occ, np.array([[2, 2]], np.int32), np.array([[2, 2]], np.int32))
    r = planners.make("dijkstra").plan(jax.random.key(0), p)
    assert int(r.path_len[0]) == 1 and np.asarray(r.path[0, 0]).tolist() == [2, 2]
    assert int(r.expansions[0]) == 1
