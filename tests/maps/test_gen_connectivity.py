"""Reachability, cell sampling, point clouds and the modify hook against independent oracles."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

from gen_oracle import move_graph_labels
from pbjax.maps import connected, modify, reachable, to_point_cloud
from pbjax.maps.connectivity import pack_bits, unpack_bits
from pbjax.maps.sampling import sample_cells
from pbjax.moves import MovementModel
from pbjax.types import make_problems

MODELS_2D = [(4, False), (8, False), (8, True), (4, True)]
MODELS_3D = [(6, False), (18, False), (26, False), (18, True), (26, True)]


def _random_maps(seed, b, shape, rate):
    return np.random.default_rng(seed).random((b,) + shape) < rate


@pytest.mark.parametrize("width", [1, 31, 32, 33, 64, 70])
def test_pack_roundtrip(width):
    m = _random_maps(0, 3, (5, width), 0.5)
    w = pack_bits(jnp.asarray(m))
    assert w.dtype == jnp.uint32 and w.shape == (3, 5, -(-width // 32))
    np.testing.assert_array_equal(np.asarray(unpack_bits(w, width)), m)
    # bit j of word k is column 32k + j
    assert int(pack_bits(jnp.asarray(np.eye(1, 40, 33, dtype=bool)))[0, 1]) == 2


@pytest.mark.parametrize("shape,models", [((23, 37), MODELS_2D), ((7, 9, 35), MODELS_3D)])
def test_reachable_matches_move_graph(shape, models):
    """The flood fill equals the seed's component in scipy's legal-move graph, for every model."""
    b = 6
    occ = _random_maps(1, b, shape, 0.35)
    rng = np.random.default_rng(2)
    seeds = np.zeros_like(occ)
    for i in range(b):
        free = np.argwhere(~occ[i])
        seeds[(i,) + tuple(free[rng.integers(len(free))])] = True
    for conn, cc in models:
        got = np.asarray(reachable(jnp.asarray(occ), jnp.asarray(seeds), movement=MovementModel(conn, cc)))
        for i in range(b):
            lab = move_graph_labels(occ[i], conn, cc)
            want = lab == lab[seeds[i]][0]
            np.testing.assert_array_equal(got[i], want, err_msg=f"model {conn}, corner_cutting={cc}, map {i}")


def test_no_corner_cutting_is_not_plain_8_labelling():
    """Two free cells touching only diagonally: linked with corner cutting, not without."""
    occ = np.ones((1, 4, 4), bool)
    occ[0, 1, 1] = occ[0, 2, 2] = False
    seeds = np.zeros_like(occ)
    seeds[0, 1, 1] = True
    lab8, _ = ndimage.label(~occ[0], structure=np.ones((3, 3)))
    assert lab8[1, 1] == lab8[2, 2]  # plain 8-labelling would call them connected
    a, b = jnp.array([[1, 1]]), jnp.array([[2, 2]])
    assert not bool(connected(jnp.asarray(occ), a, b)[0])
    assert bool(connected(jnp.asarray(occ), a, b, movement=MovementModel(corner_cutting=True))[0])
    assert not bool(connected(jnp.asarray(occ), a, b, movement=MovementModel(4, corner_cutting=True))[0])
    assert not bool(connected(jnp.asarray(occ), a, jnp.array([[9, 9]]))[0])  # outside the map


@pytest.mark.parametrize("n", [50, 4096, 4100])
def test_sample_cells_uniform_and_empty(n):
    """Exact uniform draws over each row's candidates, including sparse and single ones."""
    rng = np.random.default_rng(n)
    mask = np.zeros((6000, n), bool)
    cells = rng.choice(n, 5, replace=False)
    mask[:3000, cells] = True  # 5 candidates
    mask[3000:, cells[0]] = True  # a single candidate
    mask[5999, :] = True  # all cells
    mask[0, :] = False  # empty
    idx, found = jax.jit(sample_cells)(jax.random.key(0), jnp.asarray(mask))
    idx, found = np.asarray(idx), np.asarray(found)
    assert not found[0] and found[1:].all()
    assert (idx[3000:5999] == cells[0]).all() and 0 <= idx[5999] < n
    counts = np.bincount(idx[1:3000], minlength=n)
    assert counts.sum() == 2999 and set(np.flatnonzero(counts)) == set(cells)
    assert np.all(np.abs(counts[cells] - 2999 / 5) < 5 * np.sqrt(2999 * 0.2 * 0.8))
    full = np.asarray(jax.jit(sample_cells)(jax.random.key(1), jnp.ones((20000, n), bool))[0])
    assert full.min() >= 0 and full.max() < n
    hist = np.bincount(full * 10 // n, minlength=10)  # deciles of the index range
    assert np.all(np.abs(hist - 2000) < 5 * np.sqrt(2000))


@pytest.mark.parametrize("shape", [(16, 20), (5, 6, 7)])
def test_point_cloud_in_blocked_cells(shape):
    occ = _random_maps(3, 4, shape, 0.2)
    occ[1] = False  # empty map -> NaN
    pts = np.asarray(to_point_cloud(jax.random.key(0), jnp.asarray(occ), 3000))
    assert pts.shape == (4, 3000, len(shape)) and pts.dtype == np.float32
    assert np.isnan(pts[1]).all()
    for i in (0, 2, 3):
        cells = np.floor(pts[i] + 0.5).astype(int)
        assert occ[(i,) + tuple(cells.T)].all()
        assert np.all(np.abs(pts[i] - cells) <= 0.5)
        # uniform over blocked cells: each of the k cells gets about 3000 / k points
        counts = np.bincount(np.ravel_multi_index(tuple(cells.T), shape), minlength=occ[i].size)[occ[i].ravel()]
        k = counts.size
        assert abs(counts.mean() - 3000 / k) < 1e-9 and counts.std() < 3 * np.sqrt(3000 / k)
    centres = np.asarray(to_point_cloud(jax.random.key(0), jnp.asarray(occ), 10, jitter=False))
    np.testing.assert_array_equal(centres[0], np.round(centres[0]))


def _two_rooms():
    occ = np.zeros((2, 8, 8), bool)
    occ[:, :, 4] = True
    occ[:, 3, 4] = False  # a one-cell door
    return make_problems(occ, np.array([[0, 0], [1, 1]]), np.array([[7, 7], [6, 6]]))


def test_modify_moves_and_revalidates():
    p = _two_rooms()

    def move_goal(occ, start, goal):
        return occ, start, jnp.array([0, 7], jnp.int32)

    q = modify(p, move_goal)
    np.testing.assert_array_equal(np.asarray(q.goal), [[0, 7], [0, 7]])
    assert np.isnan(np.asarray(q.optimal)).all()

    def close_door(occ, start, goal):
        return occ.at[3, 4].set(True), start, goal

    with pytest.raises(ValueError, match="no longer connected"):
        modify(p, close_door)
    closed = modify(p, close_door, check_connected=False)
    assert np.asarray(closed.occupancy)[:, 3, 4].all()

    def goal_on_wall(occ, start, goal):
        return occ, start, jnp.array([2, 4], jnp.int32)

    with pytest.raises(ValueError, match="goal: problem 0: cell \\[2, 4\\] is blocked"):
        modify(p, goal_on_wall)

    def random_start(key, occ, start, goal):
        return occ, jnp.array([jax.random.randint(key, (), 0, 8), 0], jnp.int32), goal

    r = modify(p, random_start, key=jax.random.key(3))
    assert (np.asarray(r.start)[:, 1] == 0).all()


def test_modify_a_shared_batch():
    """Problems on a map table keep sharing it while ``fn`` leaves the maps alone; a changed
    map gives each problem its own."""
    two = _two_rooms()
    p = make_problems(two.maps[:1], np.array([[0, 0], [1, 1], [2, 0]]), np.array([[7, 7], [6, 6], [0, 6]]),
                      map_index=np.zeros(3, np.int32))

    def move_goal(occ, start, goal):
        return occ, start, jnp.array([0, 7], jnp.int32)

    q = modify(p, move_goal)
    assert q.num_maps == 1 and np.asarray(q.map_index).tolist() == [0, 0, 0]
    np.testing.assert_array_equal(np.asarray(q.goal), [[0, 7]] * 3)

    def add_wall(occ, start, goal):
        return occ.at[7, 0].set(start[0] == 1), start, goal

    r = modify(p, add_wall)
    assert r.map_index is None and r.num_maps == 3
    assert np.asarray(r.occupancy)[:, 7, 0].tolist() == [False, True, False]
