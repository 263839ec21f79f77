"""Padding to bucketed shapes and stacking batches of different maps."""

import numpy as np
import pytest

from pbjax.maps.io import bucket_shape, pad_problems, problems_on_map, stack_problems


@pytest.mark.parametrize("shape,pad,expect", [
    ((209, 281), 64, (256, 320)), ((512, 512), 64, (512, 512)), ((1260, 1104), 64, (1280, 1152)),
    ((209, 281), "pow2", (256, 512)), ((1, 3), "pow2", (1, 4)), ((105, 132, 105), None, (105, 132, 105)),
    ((5, 6), (8, 6), (8, 6)), ((105, 132, 105), 64, (128, 192, 128)),
])
def test_bucket_shape(shape, pad, expect):
    assert bucket_shape(shape, pad) == expect


@pytest.mark.parametrize("pad", [(4, 4), "pow3", 0, (8,)])
def test_bucket_shape_errors(pad):
    with pytest.raises(ValueError, match="pad"):
        bucket_shape((5, 6), pad)


def _map(h, w, seed):
    occ = np.zeros((h, w), bool)
    occ[1, 1:] = True
    return occ


def test_stack_pads_blocked_and_merges_tables():
    a = problems_on_map(_map(3, 5, 0), [[0, 0], [2, 4]], [[2, 4], [0, 0]], optimal=[5.0, 5.0], family="street",
                        map_name="A.map")
    b = problems_on_map(_map(6, 2, 1), [[0, 0]], [[5, 1]], family="dao", map_name="B.map", resolution=0.5)
    c = problems_on_map(_map(3, 5, 0), [[2, 0]], [[2, 4]], family="street", map_name="A.map")
    s = stack_problems([a, b, c], pad=4)
    assert s.shape == (8, 8) and s.batch_size == 4
    assert s.families == ("street", "dao") and s.map_names == ("A.map", "B.map")
    assert np.asarray(s.family_id).tolist() == [0, 0, 1, 0] and np.asarray(s.map_id).tolist() == [0, 0, 1, 0]
    assert np.asarray(s.extent).tolist() == [[3, 5], [3, 5], [6, 2], [3, 5]]
    occ = np.asarray(s.occupancy)
    np.testing.assert_array_equal(occ[0, :3, :5], _map(3, 5, 0))
    assert occ[0, 3:].all() and occ[0, :, 5:].all() and occ[2, :, 2:].all() and occ[2, 6:].all()
    np.testing.assert_allclose(np.asarray(s.resolution), [1, 1, 0.5, 1])
    np.testing.assert_equal(np.asarray(s.optimal), [5.0, 5.0, np.nan, np.nan])
    assert s.family_of(2) == "dao" and s.map_name_of(3) == "A.map"


def test_pad_problems_and_errors():
    a = problems_on_map(_map(3, 5, 0), [[0, 0]], [[2, 4]])
    p = pad_problems(a, "pow2")
    assert p.shape == (4, 8) and np.asarray(p.occupancy)[0, 3].all() and np.asarray(p.extent).tolist() == [[3, 5]]
    with pytest.raises(ValueError, match="blocked"):
        problems_on_map(_map(3, 5, 0), [[1, 2]], [[2, 4]])
    with pytest.raises(ValueError, match="2D and 3D"):
        stack_problems([a, problems_on_map(np.zeros((2, 2, 2), bool), [[0, 0, 0]], [[1, 1, 1]])])
    with pytest.raises(ValueError, match="at least one"):
        stack_problems([])


def test_sample_problems_on_ros_map(data):
    """Sampled pairs are free, far enough apart and in one 4-connected component (scipy oracle:
    with no corner cutting, 8-connected reachability equals 4-connected components)."""
    import jax
    from scipy import ndimage

    from pbjax.maps.io import load_ros, sample_problems_on_map

    occ, meta = load_ros(data / "ros_maps" / "navigation_tutorials" / "lse_arena.yaml")
    kw = dict(min_distance=20.0, resolution=meta["resolution"], family="ros", map_name=meta["name"], pad=64)
    p = sample_problems_on_map(jax.random.key(3), occ, 6, **kw)
    assert p.shape == (64, 128) and p.families == ("ros",) and float(p.resolution[0]) == pytest.approx(0.05)
    s, g = np.asarray(p.start), np.asarray(p.goal)
    assert not occ[tuple(s.T)].any() and not occ[tuple(g.T)].any()
    assert (np.linalg.norm(s - g, axis=1) >= 20).all()
    labels, _ = ndimage.label(~occ)  # default structure: 4-connected
    np.testing.assert_array_equal(labels[tuple(s.T)], labels[tuple(g.T)])
    q = sample_problems_on_map(jax.random.key(3), occ, 6, **kw)
    np.testing.assert_array_equal(np.asarray(q.start), s)
    with pytest.raises(ValueError, match="could not be drawn"):
        sample_problems_on_map(jax.random.key(0), occ, 6, min_distance=200.0, max_tries=1)


def test_stack_and_pad_keep_the_map_table():
    from pbjax import make_problems

    a = problems_on_map(_map(3, 5, 0), [[0, 0], [2, 4], [2, 0]], [[2, 4], [0, 0], [2, 4]], map_name="A.map")
    assert a.num_maps == 1 and np.asarray(a.map_index).tolist() == [0, 0, 0]
    own = np.zeros((2, 4, 4), bool)
    own[1, 3, 0] = True
    g = make_problems(own, [[0, 0], [0, 0]], [[3, 3], [2, 0]])  # one map per problem, no index
    s = stack_problems([g, a, a], pad=4)
    assert s.num_maps == 2 + 1 + 1 and np.asarray(s.map_index).tolist() == [0, 1, 2, 2, 2, 3, 3, 3]
    occ = np.asarray(s.occupancy)
    np.testing.assert_array_equal(occ[1, :4, :4], own[1])
    np.testing.assert_array_equal(occ[4, :3, :5], _map(3, 5, 0))
    assert occ[4, 3:].all() and occ[0, :, 4:].all()
    p = pad_problems(a, (4, 8))
    assert p.num_maps == 1 and p.batch_size == 3 and p.maps.shape == (1, 4, 8) and p.occupancy.shape == (3, 4, 8)
    assert stack_problems([g, g]).map_index is None  # generated batches stay one map per problem
