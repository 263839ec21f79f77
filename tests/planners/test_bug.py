"""Bug1 / Bug2: hand-worked maps, completeness against scipy connectivity, legality, shapes."""

import numpy as np
import pytest
from scipy import ndimage

import pbjax.planners as planners
from pbjax.moves import path_is_legal
from pbjax.planners import bug as bug_mod
from pbjax.types import make_problems


def wall_map():
    occ = np.zeros((12, 16), bool)
    occ[2:10, 7] = True  # a wall of 8 cells between start and goal
    return occ


START, GOAL = np.array([6, 2]), np.array([6, 13])


def plan(name, occ, start, goal, **kw):
    occ = np.asarray(occ)
    if occ.ndim == 2:
        occ, start, goal = occ[None], np.asarray(start)[None], np.asarray(goal)[None]
    return planners.make(name, **kw).plan(None, make_problems(occ, start, goal))


def cells(r, i=0):
    return [tuple(c) for c in np.asarray(r.path[i, : int(r.path_len[i])]).astype(int)]


def test_bug2_hand_worked_path():
    # motion east to the wall, left-hand boundary walk round its bottom end, leave on the m-line
    r = plan("bug2", wall_map(), START, GOAL)
    expect = [(6, c) for c in range(2, 7)] + [(7, 6), (8, 6), (9, 6), (10, 6), (10, 7), (10, 8)]
    expect += [(9, 8), (8, 8), (7, 8), (6, 8)] + [(6, c) for c in range(9, 14)]
    assert cells(r) == expect
    assert int(r.expansions[0]) == len(expect) - 1
    v = np.asarray(r.visited[0])
    assert v[5, 2] and v[11, 7] and not v[0, 0]  # the 3x3 sensor footprint along the path


def test_bug1_circumnavigates_then_leaves_at_closest_point():
    occ = wall_map()
    r = plan("bug1", occ, START, GOAL)
    path = cells(r)
    assert path[0] == tuple(START) and path[-1] == tuple(GOAL)
    assert path_is_legal(occ, r.path[0], int(r.path_len[0]), start=START, goal=GOAL)
    assert (1, 7) in path and (10, 7) in path  # went all the way round the wall
    # the boundary cell closest to the goal is (6, 8); motion to goal resumes from there
    assert path[-6:] == [(6, c) for c in range(8, 14)]
    assert (1, 7) not in cells(plan("bug2", occ, START, GOAL))  # Bug2 does not go round


@pytest.mark.parametrize("name", ["bug1", "bug2"])
def test_u_shaped_obstacle(name):
    occ = np.zeros((16, 16), bool)
    occ[3:13, 9] = True
    occ[3, 4:10] = True
    occ[12, 4:10] = True  # a U open towards the start: the robot drives into it
    r = plan(name, occ, [8, 1], [8, 14])
    assert int(r.path_len[0]) > 0
    assert path_is_legal(occ, r.path[0], int(r.path_len[0]), start=[8, 1], goal=[8, 14])


@pytest.mark.parametrize("name", ["bug1", "bug2"])
def test_unreachable_goal_gives_empty_path(name):
    occ = wall_map()
    occ[:, 7] = True  # the wall now spans the map
    pocket = np.zeros((12, 16), bool)
    pocket[4:7, 3:6] = True
    pocket[5, 4] = False  # start enclosed in a one-cell pocket
    r = plan(name, np.stack([occ, pocket]), np.stack([START, [5, 4]]), np.stack([GOAL, GOAL]))
    np.testing.assert_array_equal(np.asarray(r.path_len), [0, 0])
    assert not bool(np.asarray(r.extras["capped"]).any())  # declared unreachable, not capped
    assert int(r.expansions[0]) > 0  # it did walk round before giving up


@pytest.mark.parametrize("name", ["bug1", "bug2"])
def test_complete_on_random_maps(name):
    # Bug1 and Bug2 are complete: success exactly when the goal is reachable (4-connected free
    # space = 8-connected moves without corner cutting), per scipy's connected components
    rng = np.random.default_rng(7)
    b, shape = 24, (24, 24)
    occ = rng.random((b,) + shape) < 0.22
    start, goal = [], []
    for o in occ:
        free = np.argwhere(~o)
        i, j = rng.choice(len(free), 2, replace=False)
        start.append(free[i])
        goal.append(free[j])
    start, goal = np.array(start), np.array(goal)
    r = planners.make(name, max_steps=4 * 24 * 24).plan(None, make_problems(occ, start, goal))
    assert r.path.shape == (b, 4 * 24 * 24 + 1, 2) and r.visited.shape == (b,) + shape
    assert not bool(np.asarray(r.extras["capped"]).any())
    for i in range(b):
        lab, _ = ndimage.label(~occ[i])
        reachable = lab[tuple(start[i])] == lab[tuple(goal[i])]
        n = int(r.path_len[i])
        assert (n > 0) == reachable, f"problem {i}: reachable={reachable}, path_len={n}"
        if n:
            assert path_is_legal(occ[i], r.path[i], n, start=start[i], goal=goal[i])
            np.testing.assert_array_equal(np.asarray(r.path[i, n:]), np.broadcast_to(goal[i], (r.path.shape[1] - n, 2)))


def test_step_cap():
    r = plan("bug1", wall_map(), START, GOAL, max_steps=10)
    assert int(r.path_len[0]) == 0 and bool(r.extras["capped"][0])
    assert int(r.extras["trajectory_len"][0]) == 11


@pytest.mark.parametrize("name", ["bug1", "bug2"])
def test_3d_is_a_clear_error(name):
    occ = np.zeros((1, 4, 4, 4), bool)
    p = make_problems(occ, np.array([[0, 0, 0]]), np.array([[3, 3, 3]]))
    with pytest.raises(ValueError, match=name):
        planners.make(name).plan(None, p)
    assert planners.info(name).dims == (2,)


def test_one_trace_per_shape():
    rng = np.random.default_rng(1)
    p = planners.make("bug2")
    occ = np.zeros((3, 10, 11), bool)
    p.plan(None, make_problems(occ, np.array([[0, 0]] * 3), np.array([[9, 10]] * 3)))
    n = bug_mod._bug_jit._cache_size()
    occ[:, 3:6, 5] = rng.random((3, 3)) < 2
    p.plan(None, make_problems(occ, np.array([[4, 0]] * 3), np.array([[4, 10]] * 3)))
    assert bug_mod._bug_jit._cache_size() == n
