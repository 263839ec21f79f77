"""Generator invariants over many keys, checked with scipy oracles (2D and 3D)."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

import pbjax
import pbjax.maps as maps
from pbjax.moves import MovementModel
from gen_oracle import move_graph_labels

N = 24  # one batch size for every test, so compiled kernels are shared
SHAPES = [(64, 64), (16, 16, 16)]
FAMILIES = ["uniform", "block", "house"]


@pytest.fixture(scope="module")
def batches():
    """Three keys' batches per (family, shape): 72 problems each."""
    out = {}
    for fam, shape in itertools.product(FAMILIES, SHAPES):
        out[fam, shape] = [maps.generate(fam, jax.random.key(k), N, shape=shape) for k in range(3)]
    return out


def test_registry_names_and_errors():
    assert {"uniform", "block", "house"} <= set(maps.generator_names())
    with pytest.raises(ValueError, match="unknown map family 'maze'; valid: .*block.*house.*uniform"):
        maps.generate("maze", jax.random.key(0), 2)
    with pytest.raises(TypeError, match="key: expected one PRNG key"):
        maps.generate("uniform", 0, 2)
    with pytest.raises(ValueError, match="shape"):
        maps.generate("uniform", jax.random.key(0), 2, shape=(64,))
    with pytest.raises(ValueError, match="connectivity"):
        maps.generate("uniform", jax.random.key(0), 2, movement=MovementModel(connectivity=26))
    with pytest.raises(TypeError, match=r"connectivity: pass the movement model as one value, movement=MovementModel"):
        maps.generate("uniform", jax.random.key(0), 2, connectivity=4)
    with pytest.raises(ValueError, match="fill"):
        maps.generate("uniform", jax.random.key(0), 2, fill=(0.5, 0.2))
    with pytest.raises(ValueError, match="fil: not an option of map family 'block'; valid: blocks, fill"):
        maps.generate("block", jax.random.key(0), 2, fil=(0.1, 0.2))


@pytest.mark.parametrize("fam,shape", list(itertools.product(FAMILIES, SHAPES)))
def test_invariants(batches, fam, shape):
    nd = len(shape)
    for p in batches[fam, shape]:
        assert isinstance(p, pbjax.Problems)
        occ, start, goal = np.asarray(p.occupancy), np.asarray(p.start), np.asarray(p.goal)
        assert occ.shape == (N,) + shape and occ.dtype == np.bool_
        assert start.shape == goal.shape == (N, nd) and start.dtype == goal.dtype == np.int32
        assert p.families == (fam,) and p.family_of(0) == fam and (np.asarray(p.family_id) == 0).all()
        np.testing.assert_array_equal(np.asarray(p.extent), np.broadcast_to(shape, (N, nd)))
        assert np.all((start >= 0) & (start < shape)) and np.all((goal >= 0) & (goal < shape))
        rate = occ.reshape(N, -1).mean(axis=1)
        if fam in ("uniform", "block"):
            assert rate.min() >= 0.1 - 1e-12 and rate.max() <= 0.3 + 1e-12, (rate.min(), rate.max())
        else:
            assert rate.min() > 0  # walls exist on every map
        for i in range(N):
            s, g = tuple(start[i]), tuple(goal[i])
            assert not occ[i][s] and not occ[i][g] and s != g
            lab = move_graph_labels(occ[i])  # 8/26-connected, no corner cutting
            assert lab[s] == lab[g], f"{fam} {shape} map {i}: start and goal not connected"


def test_fill_rates_cover_range(batches):
    for fam in ("uniform", "block"):
        rates = np.concatenate([np.asarray(p.occupancy).reshape(N, -1).mean(1) for p in batches[fam, (64, 64)]])
        assert rates.min() < 0.15 and rates.max() > 0.25, fam  # spread over [0.1, 0.3], not pinned


def test_uniform_exact_count():
    occ = np.asarray(maps.uniform_maps(jax.random.key(5), 8, (10, 10), fill=(0.37, 0.37)))
    np.testing.assert_array_equal(occ.reshape(8, -1).sum(1), 37)


def test_block_single_box():
    """With one block the blocked set is exactly one axis-aligned box."""
    occ = np.asarray(maps.block_maps(jax.random.key(2), 40, (64, 64), blocks=(1, 1)))
    for m in occ:
        r, c = np.nonzero(m)
        assert m[r.min(): r.max() + 1, c.min(): c.max() + 1].all() and m.sum() == (np.ptp(r) + 1) * (np.ptp(c) + 1)


def test_block_maps_are_few_boxes(batches):
    """Default block maps: 1 to 6 boxes, so at most 6 blobs, and many maps have more than one."""
    for shape in SHAPES:
        structure = ndimage.generate_binary_structure(len(shape), 1)
        blobs = [ndimage.label(m, structure=structure)[1] for p in batches["block", shape] for m in np.asarray(p.occupancy)]
        assert max(blobs) <= 6 and sum(n > 1 for n in blobs) >= 10


@pytest.mark.parametrize("shape", SHAPES)
def test_house_one_component(batches, shape):
    """Doors make every free cell reachable (axis connectivity, the weakest model)."""
    structure = ndimage.generate_binary_structure(len(shape), 1)
    for p in batches["house", shape]:
        for m in np.asarray(p.occupancy):
            assert ndimage.label(~m, structure=structure)[1] == 1


def test_house_room_sizes(batches):
    """64x64 defaults: rooms >= 8 wide between one-cell walls, doors <= 4 wide, some wall."""
    for p in batches["house", (64, 64)]:
        for m in np.asarray(p.occupancy):
            assert not m.all(axis=1).any() and not m.all(axis=0).any()  # every wall has a door
            assert (m.sum(axis=1) > 8).any() or (m.sum(axis=0) > 8).any()  # 64 > max room forces a wall
            for line in list(m) + list(m.T):
                # free runs between blocked cells: a room span (>= 8) or a door gap (<= 4; the
                # 2..4 door is clipped where it meets the room's end)
                edges = np.flatnonzero(np.diff(np.r_[1, line.astype(int), 1]) != 0)
                runs = np.diff(edges)[::2]
                assert np.all((runs >= 8) | (runs <= 4)), runs


def test_same_key_same_arrays_different_keys_differ(batches):
    for fam, shape in itertools.product(FAMILIES, SHAPES):
        a = batches[fam, shape][0]
        b = maps.generate(fam, jax.random.key(0), N, shape=shape)
        for f in ("occupancy", "start", "goal"):
            np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))
        occ0, occ1 = np.asarray(a.occupancy), np.asarray(batches[fam, shape][1].occupancy)
        assert not np.array_equal(occ0, occ1)
        flat = occ0.reshape(N, -1)
        assert len({m.tobytes() for m in flat}) == N  # the maps of a batch differ too


def test_one_trace_per_shape():
    calls = []

    def counting(key, n, shape, **opts):
        calls.append(shape)  # Python side effect: runs once per trace
        return maps.uniform_maps(key, n, shape, **opts)

    maps.register_family("counting_uniform", counting, overwrite=True)
    for k in range(3):
        maps.generate("counting_uniform", jax.random.key(k), 8, shape=(20, 20))
    assert calls == [(20, 20)]
    for k in range(2):
        maps.generate("counting_uniform", jax.random.key(k), 8, shape=(6, 6, 6))
    assert calls == [(20, 20), (6, 6, 6)]


def test_min_distance(batches):
    p = maps.generate("uniform", jax.random.key(4), N, shape=(64, 64), min_distance=60.0)
    d = np.linalg.norm(np.asarray(p.start) - np.asarray(p.goal), axis=1)
    assert d.min() >= 60.0
    p0 = batches["uniform", (64, 64)][0]
    assert np.linalg.norm(np.asarray(p0.start) - np.asarray(p0.goal), axis=1).min() < 40.0


def test_movement_model_options():
    """Connected under the requested model (4-connected, corner cutting), per the oracle."""
    for conn, cc in [(4, False), (8, True)]:
        p = maps.generate("uniform", jax.random.key(6), 32, shape=(24, 24), movement=MovementModel(conn, cc),
                          fill=(0.35, 0.45))
        occ, s, g = np.asarray(p.occupancy), np.asarray(p.start), np.asarray(p.goal)
        for i in range(32):
            lab = move_graph_labels(occ[i], conn, cc)
            assert lab[tuple(s[i])] == lab[tuple(g[i])]


def _halves(key, n, shape):
    """Two sealed halves: a full wall down the middle."""
    occ = jnp.zeros((n,) + shape, bool)
    return occ.at[..., shape[-1] // 2].set(True)


def _blocked(key, n, shape):
    return jnp.ones((n,) + shape, bool)


def test_allow_unsolvable_and_failure():
    maps.register_family("halves", _halves, overwrite=True)
    maps.register_family("all_blocked", _blocked, overwrite=True)
    p = maps.generate("halves", jax.random.key(0), 200, shape=(9, 9))
    side = lambda c: np.asarray(c)[:, 1] < 4  # noqa: E731
    assert (side(p.start) == side(p.goal)).all()
    q = maps.generate("halves", jax.random.key(0), 200, shape=(9, 9), allow_unsolvable=True)
    apart = side(q.start) != side(q.goal)
    assert 0.3 < apart.mean() < 0.7  # independent draws: about half the pairs are cut off
    with pytest.raises(ValueError, match="200 of 200 maps .* no valid start/goal pair after 4 attempts"):
        maps.generate("all_blocked", jax.random.key(0), 200, shape=(9, 9), max_attempts=4)
    with pytest.raises(ValueError, match="no valid start/goal pair"):
        maps.generate("uniform", jax.random.key(0), N, shape=(64, 64), min_distance=100.0, max_attempts=2)


def test_paper_3d_size():
    """28x28x28 house maps (the paper's 3D size): walls scaled down, still one component."""
    occ = np.asarray(maps.house_maps(jax.random.key(0), 4, (28, 28, 28)))
    assert occ.shape == (4, 28, 28, 28)
    for m in occ:
        assert 0 < m.mean() < 0.5
        assert ndimage.label(~m, structure=ndimage.generate_binary_structure(3, 1))[1] == 1


def test_map_batch_matches_family():
    a = maps.map_batch("block", jax.random.key(9), 5, shape=(12, 12, 12), blocks=[2, 3])
    b = maps.block_maps(jax.random.key(9), 5, (12, 12, 12), blocks=(2, 3))
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
