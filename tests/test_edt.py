"""pbjax.edt against scipy.ndimage.distance_transform_edt (an independent oracle)."""

import numpy as np
import pytest
from scipy import ndimage

from pbjax.edt import distance_transform, squared_distance_transform


def _reference(occ: np.ndarray) -> np.ndarray:
    """scipy's exact EDT of each map padded with a blocked ring (outside = blocked)."""
    out = []
    for o in occ:
        padded = np.pad(o, 1, constant_values=True)
        d = ndimage.distance_transform_edt(~padded)
        out.append(d[(slice(1, -1),) * o.ndim])
    return np.stack(out)


@pytest.mark.parametrize(
    "shape,density",
    [((6, 64, 64), 0.2), ((4, 17, 40), 0.05), ((3, 28, 28, 28), 0.1), ((2, 9, 5, 12), 0.3), ((2, 50, 50), 0.0)],
)
def test_matches_scipy(shape, density):
    rng = np.random.default_rng(hash(shape) % 2**32)
    occ = rng.random(shape) < density
    got = np.asarray(distance_transform(occ))
    assert got.dtype == np.float32 and got.shape == shape
    np.testing.assert_allclose(got, _reference(occ), rtol=1e-7, atol=0)


def test_squared_is_exact_integer():
    rng = np.random.default_rng(1)
    occ = rng.random((3, 33, 47)) < 0.03
    got = np.asarray(squared_distance_transform(occ))
    ref = np.rint(_reference(occ) ** 2).astype(np.int64)
    np.testing.assert_array_equal(got, ref)


def test_hand_computed():
    occ = np.zeros((1, 3, 5), bool)
    np.testing.assert_array_equal(np.asarray(distance_transform(occ))[0, 1], [1, 2, 2, 2, 1])
    occ = np.zeros((1, 5, 5), bool)
    occ[0, 0, 0] = True
    d = np.asarray(distance_transform(occ))[0]
    assert d[0, 0] == 0 and d[1, 1] == np.float32(np.sqrt(2)) and d[2, 2] == np.float32(np.sqrt(8))  # nearer than the ring (3)
    assert np.all(np.asarray(distance_transform(np.ones((2, 4, 4), bool))) == 0)


def test_bad_input():
    with pytest.raises(TypeError, match="occupancy"):
        distance_transform(np.zeros((1, 4, 4), np.int32))
    with pytest.raises(ValueError, match="occupancy"):
        distance_transform(np.zeros((4, 4), bool))
