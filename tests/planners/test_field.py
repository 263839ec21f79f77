"""``pbjax.grid.field``: distance-field kernel and descent against scipy's Dijkstra and hand-computed cases."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from field_oracle import random_maps, scipy_field
from pbjax.grid import field as F
from pbjax.moves import MovementModel, path_cost, path_is_legal

SQ2, SQ3 = math.sqrt(2), math.sqrt(3)


def _compare(d, ref):
    d = np.asarray(d, np.float64)
    assert np.array_equal(np.isinf(d), np.isinf(ref)), "reachability differs from scipy"
    fin = np.isfinite(ref)
    np.testing.assert_allclose(d[fin], ref[fin], rtol=2e-6, atol=1e-5)


def test_hand_computed_2d():
    occ = np.zeros((1, 3, 3), bool)
    occ[0, 0, 1] = True  # blocks the diagonal (0,0)->(1,1) without corner cutting
    src = np.array([[0, 0]], np.int32)
    d = np.asarray(F.distance_field(occ, src))[0]
    assert d[0, 0] == 0 and np.isinf(d[0, 1])
    assert d[1, 0] == 1 and abs(d[1, 1] - 2) < 1e-6  # around the corner: down, right
    assert abs(d[2, 1] - (1 + SQ2)) < 1e-6 and abs(d[2, 2] - (2 + SQ2)) < 1e-6
    assert d[1, 2] == 3 and d[0, 2] == 4  # (1,1)->(0,2) would cut the blocked (0,1)
    dc = np.asarray(F.distance_field(occ, src, movement=MovementModel(corner_cutting=True)))[0]
    assert abs(dc[1, 1] - SQ2) < 1e-6 and abs(dc[0, 2] - 2 * SQ2) < 1e-6
    d4 = np.asarray(F.distance_field(occ, src, movement=MovementModel(connectivity=4)))[0]
    assert d4[2, 2] == 4 and d4[0, 2] == 4
    du = np.asarray(F.distance_field(occ, src, movement=MovementModel(unit_cost=True)))[0]
    assert du[1, 1] == 2 and du[2, 2] == 3 and du[0, 2] == 4


def test_hand_computed_3d_corner_rule():
    occ = np.zeros((1, 2, 2, 2), bool)
    src = np.array([[0, 0, 0]], np.int32)
    d = np.asarray(F.distance_field(occ, src))[0]
    assert abs(d[1, 1, 1] - SQ3) < 1e-6 and abs(d[0, 1, 1] - SQ2) < 1e-6
    occ[0, 0, 0, 1] = True  # a cell of the corner move's box
    d = np.asarray(F.distance_field(occ, src))[0]
    assert abs(d[1, 1, 1] - (1 + SQ2)) < 1e-6
    d6 = np.asarray(F.distance_field(occ, src, movement=MovementModel(connectivity=6)))[0]
    assert d6[1, 1, 1] == 3


def test_blocked_or_outside_source_gives_inf():
    occ = np.zeros((2, 4, 4), bool)
    occ[0, 1, 1] = True
    d = np.asarray(F.distance_field(occ, np.array([[1, 1], [9, 0]], np.int32)))
    assert np.isinf(d).all()


@pytest.mark.parametrize(
    "conn,cc,unit", [(8, False, False), (8, True, False), (4, False, False), (8, False, True)]
)
def test_matches_scipy_2d(conn, cc, unit):
    occ, src = random_maps(1, 12, (23, 31))
    d = F.distance_field(occ, src, movement=MovementModel(connectivity=conn, corner_cutting=cc, unit_cost=unit))
    for i in range(len(occ)):
        _compare(d[i], scipy_field(occ[i], src[i], conn, cc, unit))


@pytest.mark.parametrize("conn,cc", [(26, False), (18, False), (6, False), (26, True)])
def test_matches_scipy_3d(conn, cc):
    occ, src = random_maps(2, 6, (9, 11, 10))
    d = F.distance_field(occ, src, movement=MovementModel(connectivity=conn, corner_cutting=cc))
    for i in range(len(occ)):
        _compare(d[i], scipy_field(occ[i], src[i], conn, cc))


def test_generated_families_match_scipy():
    import pbjax.maps as maps
    for fam in ("uniform", "block", "house"):
        p = maps.generate(fam, jax.random.key(3), 10, shape=(64, 64))
        d = F.distance_field(p.occupancy, p.start)
        occ, src = np.asarray(p.occupancy), np.asarray(p.start)
        for i in range(len(occ)):
            _compare(d[i], scipy_field(occ[i], src[i], 8))


def test_chunking_and_batch_padding_do_not_change_results():
    occ, src = random_maps(4, 7, (16, 16))
    a = np.asarray(F.distance_field(occ, src, chunk=1))
    b = np.asarray(F.distance_field(occ, src, chunk=4))  # 7 -> padded to 8
    np.testing.assert_array_equal(a, b)


def test_one_compile_per_shape():
    occ, src = random_maps(5, 4, (13, 17))
    F.distance_field(occ, src)
    n0 = F._distance_field_jit._cache_size()
    occ2, src2 = random_maps(6, 4, (13, 17))
    F.distance_field(jnp.asarray(occ2), jnp.asarray(src2))
    assert F._distance_field_jit._cache_size() == n0


def test_bad_inputs_name_the_argument():
    occ = np.zeros((2, 4, 4), bool)
    with pytest.raises(ValueError, match="source"):
        F.distance_field(occ, np.zeros((3, 2), np.int32))
    with pytest.raises(TypeError, match="occupancy"):
        F.distance_field(occ.astype(np.int32), np.zeros((2, 2), np.int32))
    with pytest.raises(ValueError, match="connectivity"):
        F.distance_field(occ, np.zeros((2, 2), np.int32), movement=MovementModel(connectivity=6))
    with pytest.raises(ValueError, match="field"):
        F.descend(np.zeros((2, 3, 3), np.float32), np.zeros((2, 2), np.int32), occupancy=occ)


def test_descend_is_a_legal_shortest_path():
    occ, src = random_maps(7, 9, (20, 20))
    rng = np.random.default_rng(0)
    tgt = np.stack([np.argwhere(~m)[rng.integers(0, (~m).sum())] for m in occ]).astype(np.int32)
    d = F.distance_field(occ, src)
    path, n, trunc = F.descend(d, tgt, src, occupancy=occ, return_truncated=True)
    assert not np.asarray(trunc).any()
    for i in range(len(occ)):
        ref = scipy_field(occ[i], src[i], 8)[tuple(tgt[i])]
        if np.isinf(ref):
            assert int(n[i]) == 0
            continue
        p = np.asarray(path[i])
        assert path_is_legal(occ[i], p, int(n[i]), start=tgt[i], goal=src[i])
        assert abs(path_cost(p, int(n[i])) - ref) <= 1e-9 * max(1, ref) + 1e-9
        assert (p[int(n[i]) :] == p[int(n[i]) - 1]).all()  # padding repeats the last cell


def test_descend_tie_breaking_rule():
    # empty 3x3, unit step counts from (2, 0); from (0, 1) both (1, 0) (diagonal, move
    # (1,-1), 6th in moves() order) and (1, 1) (straight, move (1,0), 7th) have 1 step left.
    occ = np.zeros((1, 3, 3), bool)
    d = F.distance_field(occ, np.array([[2, 0]], np.int32), movement=MovementModel(unit_cost=True))
    start = np.array([[0, 1]], np.int32)
    path, n = F.descend(d, start, occupancy=occ, movement=MovementModel(unit_cost=True))
    assert np.asarray(path[0, : int(n[0])]).tolist() == [[0, 1], [1, 0], [2, 0]]  # first in order
    path, n = F.descend(d, start, occupancy=occ, movement=MovementModel(unit_cost=True), prefer_straight=True)
    assert np.asarray(path[0, : int(n[0])]).tolist() == [[0, 1], [1, 1], [2, 0]]  # straight first
    # with Euclidean scores on the Euclidean field from (2, 2), (0, 0) -> (1, 1) is the unique best
    de = F.distance_field(occ, np.array([[2, 2]], np.int32))
    path, n = F.descend(de, np.array([[0, 0]], np.int32), occupancy=occ)
    assert np.asarray(path[0, : int(n[0])]).tolist() == [[0, 0], [1, 1], [2, 2]]


def test_descend_never_truncates_silently():
    occ = np.zeros((1, 1, 12), bool)
    d = F.distance_field(occ, np.array([[0, 11]], np.int32))
    path, n, trunc = F.descend(d, np.array([[0, 0]], np.int32), occupancy=occ, max_len=5, return_truncated=True)
    assert int(n[0]) == 0 and bool(trunc[0])
    path, n, trunc = F.descend(d, np.array([[0, 0]], np.int32), occupancy=occ, max_len=12, return_truncated=True)
    assert int(n[0]) == 12 and not bool(trunc[0])
