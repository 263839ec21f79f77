"""Potential field: potential vs a numpy/scipy formula, the descent rule, traps, shapes."""

import numpy as np
import pytest
from scipy import ndimage

import pbjax.planners as planners
from pbjax.moves import moves, path_is_legal, step_is_legal
from pbjax.planners import potential_field as pf_mod
from pbjax.types import make_problems


def reference_potential(occ, goal, att=1.0, rep=1.0, d0=3.0):
    d = ndimage.distance_transform_edt(~np.pad(occ, 1, constant_values=True))[(slice(1, -1),) * occ.ndim]
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in occ.shape], indexing="ij"), -1)
    u = att * np.linalg.norm(idx - goal, axis=-1)
    with np.errstate(divide="ignore"):
        r = np.where(d <= d0, 0.5 * rep * (1 / d - 1 / d0) ** 2, 0.0)
    return np.where(occ, np.inf, u + r)


def plan(occ, start, goal, **kw):
    occ = np.asarray(occ)
    if occ.ndim in (2, 3) and np.ndim(start) == 1:
        occ, start, goal = occ[None], np.asarray(start)[None], np.asarray(goal)[None]
    return planners.make("potential_field", **kw).plan(None, make_problems(occ, start, goal))


def test_potential_matches_reference():
    rng = np.random.default_rng(0)
    occ = rng.random((2, 20, 30)) < 0.15
    goal = np.array([[3, 4], [19, 29]])
    occ[0, 3, 4] = occ[1, 19, 29] = False
    got = np.asarray(pf_mod.potential(occ, goal, attractive=2.0, repulsive=3.0, influence=2.5))
    for i in range(2):
        np.testing.assert_allclose(got[i], reference_potential(occ[i], goal[i], 2.0, 3.0, 2.5), rtol=2e-6)


@pytest.mark.parametrize("shape", [(20, 20), (9, 10, 11)])
def test_descent_rule_step_by_step(shape):
    # every step goes to the legal neighbour of lowest potential, first in move order on ties,
    # and strictly lowers the potential; the stop is at the goal or where no neighbour is lower
    rng = np.random.default_rng(len(shape))
    occ = rng.random(shape) < 0.1
    start, goal = np.zeros(len(shape), int), np.array(shape) - 1
    occ[tuple(start)] = occ[tuple(goal)] = False
    r = plan(occ, start, goal)
    U = reference_potential(occ, goal)
    traj = np.asarray(r.path[0, : int(r.extras["trajectory_len"][0])]).astype(int)
    assert tuple(traj[0]) == tuple(start)
    for a, b in zip(traj[:-1], traj[1:]):
        cands = [a + m for m in moves(occ.ndim) if step_is_legal(occ, a, a + m)]
        vals = [U[tuple(c)] for c in cands]
        assert tuple(b) == tuple(cands[int(np.argmin(vals))])
        assert U[tuple(b)] < U[tuple(a)]
    last = traj[-1]
    if int(r.path_len[0]):
        assert tuple(last) == tuple(goal)
        assert path_is_legal(occ, r.path[0], int(r.path_len[0]), start=start, goal=goal)
    else:
        assert bool(r.extras["stuck"][0])
        assert all(U[tuple(last + m)] >= U[tuple(last)] for m in moves(occ.ndim) if step_is_legal(occ, last, last + m))
    assert int(r.expansions[0]) == len(traj) - 1


def test_open_map_and_detour_succeed():
    occ = np.zeros((2, 24, 24), bool)
    occ[1, 6:12, 11:13] = True  # a block just beside the straight line: the field flows past it
    r = plan(occ, np.array([[12, 2], [12, 2]]), np.array([[12, 21], [12, 21]]))
    for i in range(2):
        n = int(r.path_len[i])
        assert n > 0 and path_is_legal(occ[i], r.path[i], n, start=[12, 2], goal=[12, 21])
    assert int(r.path_len[0]) == 20  # straight line on the empty map
    assert not bool(np.asarray(r.extras["stuck"]).any())


def test_u_shaped_trap_is_a_failure():
    occ = np.zeros((20, 20), bool)
    occ[5:15, 12] = True
    occ[5, 6:13] = True
    occ[14, 6:13] = True  # a U whose bottom faces the goal: its inside is a local minimum
    r = plan(occ, [10, 8], [10, 18])
    assert int(r.path_len[0]) == 0 and bool(r.extras["stuck"][0]) and not bool(r.extras["capped"][0])
    last = np.asarray(r.path[0, int(r.extras["trajectory_len"][0]) - 1]).astype(int)
    assert 5 < last[0] < 14 and 6 <= last[1] < 12  # it stopped inside the U
    assert bool(np.asarray(r.visited[0])[10, 8])


def test_unreachable_step_cap_and_shapes():
    occ = np.zeros((2, 10, 12), bool)
    occ[0, :, 6] = True
    r = plan(occ, np.array([[5, 1], [0, 0]]), np.array([[5, 10], [9, 11]]), max_steps=4)
    assert r.path.shape == (2, 5, 2) and r.visited.shape == (2, 10, 12) and r.expansions.shape == (2,)
    np.testing.assert_array_equal(np.asarray(r.path_len), [0, 0])
    assert bool(r.extras["stuck"][0])  # against the wall
    assert bool(r.extras["capped"][1]) and int(r.expansions[1]) == 4


def test_3d_and_one_trace_per_shape():
    occ = np.zeros((2, 8, 8, 8), bool)
    occ[1, 3:5, 0:3, :] = True  # a slab beside the straight line
    s, g = np.array([[0, 4, 4]] * 2), np.array([[7, 4, 4]] * 2)
    r = plan(occ, s, g)
    n0 = pf_mod._pf_jit._cache_size()
    for i in range(2):
        n = int(r.path_len[i])
        assert n > 0 and path_is_legal(occ[i], r.path[i], n, start=s[i], goal=g[i])
    occ[1, 6, 6, 6] = True
    plan(occ, s, g)
    assert pf_mod._pf_jit._cache_size() == n0


def test_bad_options():
    with pytest.raises(ValueError, match="influence"):
        planners.make("potential_field", influence=0)
    with pytest.raises(ValueError, match="repulsive"):
        planners.make("potential_field", repulsive=-1)
