"""The LSTM planners' features and sequence labels against hand-computed cases."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from pbjax.moves import MOVINGAI
from pbjax.nets.lstm import n_step_features
from pbjax.train import label as L

MOVES = [tuple(m) for m in MOVINGAI.moves(2).tolist()]
RAYS = [tuple(d) for d in L.ray_directions(2).tolist()]


def _map():
    # 4 x 5, blocked: (0, 3), (2, 1); agent at (1, 1), goal at (3, 4)
    occ = np.zeros((4, 5), bool)
    occ[0, 3] = True
    occ[2, 1] = True
    return occ


def test_features_hand_case_2d():
    occ = _map()
    x = np.asarray(L.sequence_features(occ[None], np.array([[[1, 1]]]), np.array([[3, 4]]), ray_clip=2.0))[0, 0]
    assert x.shape == (n_step_features(2, 8),) == (21,)
    # rays from (1, 1): free cells before a blocked cell or the edge, then clipped at 2, / 2
    want_rays = {(-1, -1): 1, (-1, 0): 1, (-1, 1): 1, (0, -1): 1, (0, 1): 3, (1, -1): 1, (1, 0): 0, (1, 1): 2}
    np.testing.assert_allclose(x[:8], [min(want_rays[d], 2) / 2 for d in RAYS])
    d = math.hypot(2, 3)
    np.testing.assert_allclose(x[8:10], [2 / d, 3 / d], rtol=1e-6)  # unit direction (row, col)
    np.testing.assert_allclose(x[10], d / 9, rtol=1e-6)  # / (H + W)
    np.testing.assert_allclose(x[11], 1.0)  # min(d, 2) / 2
    np.testing.assert_allclose(x[12], math.atan2(2, 3) / math.pi, rtol=1e-6)
    # legal moves from (1, 1): down (2, 1) is blocked, so are both down diagonals (corner)
    legal = {m: True for m in MOVES}
    legal[(1, 0)] = legal[(1, -1)] = legal[(1, 1)] = False
    np.testing.assert_array_equal(x[13:], [float(legal[m]) for m in MOVES])


def test_features_at_goal_and_shape_errors():
    occ = np.zeros((3, 3), bool)
    x = np.asarray(L.sequence_features(occ[None], np.array([[[1, 1]]]), np.array([[1, 1]])))[0, 0]
    np.testing.assert_allclose(x[8:13], 0.0)  # no direction, zero distance and angle at the goal
    with pytest.raises(ValueError, match="positions"):
        L.sequence_features(occ[None], np.array([[1, 1]]), np.array([[1, 1]]))
    with pytest.raises(ValueError, match="ray_clip"):
        L.sequence_features(occ[None], np.array([[[1, 1]]]), np.array([[1, 1]]), ray_clip=0)


def test_feature_vector_3d_hand_case():
    rays = np.arange(26, dtype=np.float32)
    legal = np.zeros(26, bool)
    legal[3] = True
    x = np.asarray(L.sequence_feature_vector(rays, legal, np.array([0, 0, 0]), np.array([0, 3, 4]), (8, 8, 8), ray_clip=10.0))
    assert x.shape == (n_step_features(3, 26),)
    np.testing.assert_allclose(x[:26], np.minimum(rays, 10) / 10)
    np.testing.assert_allclose(x[26:29], [0, 0.6, 0.8], rtol=1e-6)
    np.testing.assert_allclose(x[29:31], [5 / 24, 0.5], rtol=1e-6)
    np.testing.assert_allclose(x[31:33], [math.atan2(3, 4) / math.pi, 0.0], atol=1e-7)
    np.testing.assert_array_equal(x[33:], legal.astype(np.float32))


def test_sequence_labels_keep_tied_optimal_moves():
    # open 3 x 3, start (0, 0), goal (2, 1): S then SE and SE then S both cost 1 + sqrt 2
    occ = np.zeros((1, 3, 3), bool)
    t = L.sequence_labels(occ, np.array([[0, 0]]), np.array([[2, 1]]), max_len=4)
    lab = np.asarray(t["step_labels"])[0]
    mask = np.asarray(t["mask"])[0]
    assert mask.tolist() == [True, True, False, False] and int(t["length"][0]) == 2 and bool(t["reached"][0])
    assert {MOVES[k] for k in np.flatnonzero(lab[0])} == {(1, 0), (1, 1)}
    assert not lab[2:].any()  # padding has no labels
    cells = np.asarray(t["cells"])[0]
    assert cells[2].tolist() == [2, 1] and cells[-1].tolist() == [2, 1]
    # the second step: from whichever cell the first reached, the one move that finishes
    assert lab[1].sum() == 1
    # a wall in the way of the diagonal start leaves S only
    occ[0, 0, 1] = True
    t = L.sequence_labels(occ, np.array([[0, 0]]), np.array([[2, 1]]), max_len=4)
    assert {MOVES[k] for k in np.flatnonzero(np.asarray(t["step_labels"])[0, 0])} == {(1, 0)}


def test_trajectory_labels_checks_shapes():
    lab = jnp.zeros((1, 3, 3, 8), bool)
    with pytest.raises(ValueError, match="mask"):
        L.trajectory_labels(lab, jnp.zeros((1, 4, 2), jnp.int32), jnp.zeros((1, 3), bool))


def test_clipped_rays_equal_the_full_rays_clipped():
    from pbjax import maps

    occ = maps.generate("block", __import__("jax").random.key(3), 2, shape=(20, 20)).occupancy
    full = np.asarray(L.ray_distances(occ))
    for clip in (1, 3, 7):
        np.testing.assert_array_equal(np.asarray(L.clipped_ray_distances(occ, clip)), np.minimum(full, clip))
