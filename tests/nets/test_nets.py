"""VIN and GPPN: the shift convolution against lax.conv, shapes, receptive field = K iterations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from pbjax.nets import GPPN, VIN, grid_inputs, shift_conv


def rngs(seed=0):
    return nnx.Rngs(params=jax.random.key(seed, impl="rbg"))  # rbg: fast-compiling initialisers


@nnx.jit
def forward(model, occ, goal):  # one compile per model instead of one per eager op
    return model(occ, goal)


@pytest.mark.parametrize("f", [1, 3, 5])
def test_shift_conv_equals_lax_conv(f):
    kx, kw = jax.random.split(jax.random.key(0))
    x = jax.random.normal(kx, (2, 7, 9))
    w = jax.random.normal(kw, (f, f, 4))
    ref = jax.lax.conv_general_dilated(x[..., None], w[:, :, None, :], (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    np.testing.assert_allclose(np.asarray(shift_conv(x, w)), np.asarray(ref), atol=1e-5)


def test_grid_inputs():
    occ = jnp.zeros((1, 3, 4), bool).at[0, 1, 1].set(True)
    x = np.asarray(grid_inputs(occ, jnp.asarray([[2, 3]])))
    assert x.shape == (1, 3, 4, 2) and x[0, 1, 1, 0] == 0 and x[0, 0, 0, 0] == 1
    assert x[0, :, :, 1].sum() == 1 and x[0, 2, 3, 1] == 1


@pytest.mark.parametrize("conn", [4, 8])
def test_output_shapes(conn):
    occ = jnp.zeros((2, 10, 12), bool)
    g = jnp.asarray([[1, 1], [5, 7]])
    for m in (VIN(k=3, h_channels=6, connectivity=conn, rngs=rngs()), GPPN(k=2, hidden=6, kernel=3, connectivity=conn, rngs=rngs())):
        out = forward(m, occ, g)
        assert out.shape == (2, 10, 12, conn) and out.dtype == jnp.float32
        assert np.isfinite(np.asarray(out)).all()


def _reach(model, radius_ok, radius_far):
    """Logits at cell (0, 0) must ignore a goal beyond the receptive field, and see one inside."""
    occ = jnp.zeros((1, 40, 40), bool)
    at = lambda r: np.asarray(forward(model, occ, jnp.asarray([[r, r]])))[0, 0, 0]  # noqa: E731
    np.testing.assert_array_equal(at(radius_far), at(radius_far + 3))
    assert not np.allclose(at(radius_ok), at(radius_far), atol=0, rtol=0)


def test_vin_receptive_field_is_k_iterations():
    k = 5  # h (3x3), the q conv of r (3x3), k q-convs of v (3x3): goal influence reaches k + 2 cells
    _reach(VIN(k=k, h_channels=4, w_init=1.0, rngs=rngs(1)), k + 2, k + 3)  # w_init 1: no underflow


def test_gppn_receptive_field_is_k_iterations():
    k, f = 3, 5  # hid, h0/c0 (3x3) + k convs of radius f // 2
    _reach(GPPN(k=k, hidden=4, kernel=f, rngs=rngs(1)), 2 + k * (f // 2), 3 + k * (f // 2))


def test_bad_options():
    with pytest.raises(ValueError, match="k:"):
        VIN(k=0, rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="kernel:"):
        GPPN(kernel=4, rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="connectivity"):
        VIN(connectivity=6, rngs=nnx.Rngs(0))
