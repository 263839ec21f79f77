"""``wavefront`` planner: legal paths with the fewest moves (scipy BFS oracle); deviation."""

import jax
import numpy as np

import pbjax.maps as maps
import pbjax.planners as planners
from field_oracle import random_maps, scipy_field
from pbjax import make_problems
from pbjax.moves import MovementModel, path_cost, path_is_legal
from pbjax.types import validate_result


def _check(p, r, conn=8, cc=False):
    """Returns the path deviations (%) from the Euclidean optimum of the solved problems."""
    validate_result(r, p)
    occ, st, gl = map(np.asarray, (p.occupancy, p.start, p.goal))
    dev = []
    for i in range(len(occ)):
        steps = scipy_field(occ[i], gl[i], conn, cc, unit_cost=True)
        n = int(r.path_len[i])
        if np.isinf(steps[tuple(st[i])]):
            assert n == 0
            continue
        path = np.asarray(r.path[i])
        assert path_is_legal(occ[i], path, n, start=st[i], goal=gl[i], movement=MovementModel(connectivity=conn, corner_cutting=cc))
        assert n - 1 == steps[tuple(st[i])]  # breadth-first: the fewest moves
        vis = np.isfinite(steps) & (steps <= steps[tuple(st[i])])
        assert np.array_equal(np.asarray(r.visited[i]), vis)
        opt = scipy_field(occ[i], st[i], conn, cc)[tuple(gl[i])]
        cost = path_cost(path, n)
        assert cost >= opt - 1e-9
        if opt > 0:
            dev.append((cost - opt) / opt * 100)
    return np.asarray(dev)


def test_generated_maps_paths_and_deviation():
    devs = []
    for fam in ("uniform", "block", "house"):
        p = maps.generate(fam, jax.random.key(5), 10, shape=(64, 64))
        r = planners.make("wavefront").plan(jax.random.key(0), p)
        devs.append(_check(p, r))
    dev = np.concatenate(devs)
    print(f"wavefront deviation on 30 64x64 maps: mean {dev.mean():.3f}%, max {dev.max():.3f}%")
    assert dev.mean() < 5.0  # legal and close to optimal; PathBench reports 0.34 %


def test_3d_and_options():
    occ, _ = random_maps(31, 6, (8, 9, 10))
    rng = np.random.default_rng(3)
    st = np.stack([np.argwhere(~m)[rng.integers(0, (~m).sum())] for m in occ]).astype(np.int32)
    gl = np.stack([np.argwhere(~m)[rng.integers(0, (~m).sum())] for m in occ]).astype(np.int32)
    p = make_problems(occ, st, gl)
    _check(p, planners.make("wavefront").plan(jax.random.key(0), p), 26)
    occ2, _ = random_maps(32, 6, (15, 17))
    st2 = np.stack([np.argwhere(~m)[rng.integers(0, (~m).sum())] for m in occ2]).astype(np.int32)
    gl2 = np.stack([np.argwhere(~m)[rng.integers(0, (~m).sum())] for m in occ2]).astype(np.int32)
    p2 = make_problems(occ2, st2, gl2)
    _check(p2, planners.make("wavefront", corner_cutting=True).plan(jax.random.key(0), p2), 8, True)


def test_prefers_straight_moves_on_ties():
    # 3x3 free, start (0, 1), goal (2, 0): (1, 0) [diagonal] and (1, 1) [straight] both have
    # one step left; the documented rule takes the straight move.
    occ = np.zeros((1, 3, 3), bool)
    p = make_problems(occ, np.array([[0, 1]], np.int32), np.array([[2, 0]], np.int32))
    r = planners.make("wavefront").plan(jax.random.key(0), p)
    assert np.asarray(r.path[0, : int(r.path_len[0])]).tolist() == [[0, 1], [1, 1], [2, 0]]


def test_unreachable_and_truncated():
    occ = np.zeros((2, 5, 12), bool)
    occ[0, :, 6] = True
    p = make_problems(occ, np.array([[0, 0], [2, 0]], np.int32), np.array([[4, 11], [2, 11]], np.int32))
    r = planners.make("wavefront", max_path_len=8).plan(jax.random.key(0), p)
    assert r.path_len.tolist() == [0, 0]
    assert r.extras["truncated"].tolist() == [False, True]
