"""Labels against an independent heapq Dijkstra over the reference move checker."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from train_oracle import dijkstra, optimal_moves, random_maps

from pbjax.moves import MovementModel, moves, path_cost, path_is_legal, step_is_legal
from pbjax.train import label as L


@pytest.mark.parametrize("connectivity,corner_cutting,unit_cost", [(8, False, False), (8, True, False), (4, False, False),
                                                                    (8, True, True), (8, False, True)])
def test_cost_to_go_and_labels_match_dijkstra(connectivity, corner_cutting, unit_cost):
    occ, _, goal = random_maps(1, 6, (12, 13), fill=0.3)
    mm = MovementModel(connectivity, corner_cutting, unit_cost)
    d = np.asarray(L.cost_to_go(occ, goal, movement=mm))
    lab = np.asarray(L.dense_labels(occ, d, movement=mm))
    for i in range(len(occ)):
        ref = dijkstra(occ[i], goal[i], connectivity, corner_cutting, unit_cost)
        np.testing.assert_array_equal(np.isfinite(d[i]), np.isfinite(ref))
        fin = np.isfinite(ref)
        np.testing.assert_allclose(d[i][fin], ref[fin], atol=1e-4)
        np.testing.assert_array_equal(lab[i], optimal_moves(occ[i], ref, connectivity, corner_cutting, unit_cost=unit_cost))
    assert lab[np.arange(len(occ)), goal[:, 0], goal[:, 1]].sum() == 0  # no move at the goal
    assert not lab[occ].any()


def test_labels_3d_match_dijkstra():
    occ, _, goal = random_maps(2, 2, (4, 5, 5), fill=0.25)
    d = np.asarray(L.cost_to_go(occ, goal))
    lab = np.asarray(L.dense_labels(occ, d))
    for i in range(2):
        ref = dijkstra(occ[i], goal[i], 26)
        fin = np.isfinite(ref)
        np.testing.assert_allclose(d[i][fin], ref[fin], atol=1e-4)
        np.testing.assert_array_equal(lab[i], optimal_moves(occ[i], ref, 26))


def test_tied_optimal_moves_are_all_labelled():
    occ = np.zeros((1, 3, 3), bool)
    d = L.cost_to_go(occ, np.array([[0, 0]]))
    assert float(d[0, 2, 1]) == pytest.approx(1 + math.sqrt(2), abs=1e-6)
    lab = np.asarray(L.dense_labels(occ, d))[0, 2, 1]
    mv = [tuple(m) for m in moves(2)]
    assert {mv[k] for k in np.flatnonzero(lab)} == {(-1, -1), (-1, 0)}  # via (1, 0) or via (1, 1)


def test_unit_cost_counts_moves_by_hand():
    """On an open 3x3 map with the goal at (0, 0), counting moves: (2, 2) is 2 moves away (two
    diagonals, the only way), and so is (2, 1) (up-left then up, or up then up-left), where
    Euclidean costs would give 2 sqrt 2 and 1 + sqrt 2."""
    occ = np.zeros((1, 3, 3), bool)
    paper = MovementModel(corner_cutting=True, unit_cost=True)
    d = np.asarray(L.cost_to_go(occ, np.array([[0, 0]]), movement=paper))[0]
    np.testing.assert_array_equal(d, [[0, 1, 2], [1, 1, 2], [2, 2, 2]])
    lab = np.asarray(L.dense_labels(occ, d[None], movement=paper))[0]
    mv = [tuple(m) for m in moves(2)]
    assert {mv[k] for k in np.flatnonzero(lab[2, 1])} == {(-1, -1), (-1, 0)}
    assert {mv[k] for k in np.flatnonzero(lab[2, 2])} == {(-1, -1)}
    # (1, 2): to (0, 1) diagonally or (1, 1) leftwards, both a cell at 1 move
    assert {mv[k] for k in np.flatnonzero(lab[1, 2])} == {(-1, -1), (0, -1)}


def test_legal_moves_match_reference():
    occ, _, _ = random_maps(3, 2, (7, 6), fill=0.35)
    for conn, cc in [(8, False), (8, True), (4, False)]:
        mm = MovementModel(conn, cc)
        lm = np.asarray(L.legal_moves(occ, movement=mm))
        for i in range(2):
            for c in np.ndindex(occ.shape[1:]):
                for k, m in enumerate(moves(2, conn)):
                    want = step_is_legal(occ[i], c, np.add(c, m), movement=mm)
                    assert lm[(i,) + c + (k,)] == want


def test_trajectories_are_optimal_padded_and_masked():
    occ, start, goal = random_maps(4, 8, (14, 14), fill=0.25)
    occ[0, :, 7] = True  # problem 0: a wall cuts the map in two
    start[0], goal[0] = (3, 2), (3, 11)
    occ[0, 3, 2] = occ[0, 3, 11] = False
    d = L.cost_to_go(occ, goal)
    lab = L.dense_labels(occ, d)
    t = {k: np.asarray(v) for k, v in L.optimal_trajectories(lab, start, goal, max_len=60).items()}
    assert t["cells"].shape == (8, 61, 2) and t["mask"].shape == (8, 60)
    assert not t["reached"][0] and t["length"][0] == 0 and (t["actions"][0] == -1).all()
    for i in range(1, 8):
        ref = dijkstra(occ[i], goal[i], 8)
        if not np.isfinite(ref[tuple(start[i])]):
            assert not t["reached"][i]
            continue
        n = t["length"][i]
        assert t["reached"][i] and t["mask"][i].sum() == n and t["mask"][i][:n].all()
        path = t["cells"][i]
        assert path_is_legal(occ[i], path, n + 1, start=start[i], goal=goal[i])
        assert path_cost(path, n + 1) == pytest.approx(ref[tuple(start[i])], abs=1e-4)
        assert (path[n:] == goal[i]).all()  # padding repeats the last cell
        assert (t["actions"][i][n:] == -1).all()


def test_features_by_hand():
    occ = np.zeros((1, 5, 6), bool)
    occ[0, 1, 3] = True
    pos = np.array([[[1, 1], [0, 0]]])
    goal = np.array([[4, 5]])
    f = {k: np.asarray(v) for k, v in L.step_features(occ, pos, goal, view=3).items()}
    assert set(f) == set(L.FEATURE_NAMES)
    np.testing.assert_allclose(f["goal_dir"][0, 0], [3, 4])
    np.testing.assert_allclose(f["goal_dist"][0, 0], [5.0])
    np.testing.assert_allclose(f["goal_dir_unit"][0, 0], [0.6, 0.8], atol=1e-6)
    np.testing.assert_allclose(f["goal_dist_norm"][0, 0], [5 / math.hypot(4, 5)], atol=1e-6)
    np.testing.assert_allclose(f["goal_angle"][0, 0], [math.atan2(3, 4)], atol=1e-6)
    rays = dict(zip(map(tuple, L.ray_directions(2)), f["rays"][0, 0]))
    assert rays[(0, 1)] == 1  # (1, 2) free, (1, 3) blocked
    assert rays[(0, -1)] == 1 and rays[(-1, 0)] == 1 and rays[(1, 0)] == 3 and rays[(1, 1)] == 3
    view = f["local_view"][0, 1]  # at the corner (0, 0): outside the map counts as blocked
    np.testing.assert_array_equal(view, [[1, 1, 1], [1, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(f["local_view"][0, 0], occ[0, 0:3, 0:3])
    want = [step_is_legal(occ[0], (1, 1), np.add((1, 1), m)) for m in moves(2)]
    np.testing.assert_array_equal(f["valid_moves"][0, 0], want)


def test_bad_inputs_name_the_argument():
    occ = np.zeros((1, 4, 4), bool)
    with pytest.raises(TypeError, match="occupancy"):
        L.legal_moves(occ.astype(np.int32))
    with pytest.raises(ValueError, match="goal"):
        L.cost_to_go(occ, np.array([0, 0]))
    with pytest.raises(ValueError, match="dist"):
        L.dense_labels(occ, jnp.zeros((1, 3, 4)))
    with pytest.raises(ValueError, match="view"):
        L.step_features(occ, np.zeros((1, 1, 2), int), np.zeros((1, 2), int), view=4)
