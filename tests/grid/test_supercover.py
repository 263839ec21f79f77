"""The batched supercover check (pbjax.grid.supercover) against the numpy reference
(pbjax.moves.segment_cells with the same boundary tolerance) and eval's own sampled check."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pbjax.eval.metrics import _supercover_blocked
from pbjax.grid.supercover import EPS, crossing_cap, point_blocked, segment_blocked, segment_tables
from pbjax.moves import segment_cells


def _segments(rng, n, nd, count):
    """Random segments in the box, a third snapped to half-cells (corners, boundaries) and a
    sixth axis-aligned, all float32."""
    a = rng.uniform(-0.5, n - 0.5, (count, nd))
    b = a + rng.normal(0, 3, (count, nd))
    m = count // 3
    a[:m] = np.round(a[:m] * 2) / 2
    b[:m] = np.round(b[:m] * 2) / 2
    b[m : m + count // 6, 0] = a[m : m + count // 6, 0]
    b = np.clip(b, -0.5, n - 0.5)
    return a.astype(np.float32), b.astype(np.float32)


def _ref_blocked(occ, a, b):
    for c in segment_cells(np.float64(a), np.float64(b), eps=EPS):
        if np.any(c < 0) or np.any(c >= occ.shape) or occ[tuple(c)]:
            return True
    return False


@pytest.mark.parametrize("nd, n", [(2, 20), (3, 8)])
def test_segment_check_matches_reference_and_metrics(nd, n):
    rng = np.random.default_rng(nd)
    occ = rng.random((n,) * nd) < 0.15
    a, b = _segments(rng, n, nd, 1500)
    cap = crossing_cap(float(np.abs(b - a).max()))
    t = segment_tables(jnp.asarray(occ))
    mine = np.asarray(jax.jit(jax.vmap(functools.partial(segment_blocked, t, cap=cap)))(a, b))
    metrics = np.asarray(jax.jit(jax.vmap(functools.partial(_supercover_blocked, jnp.asarray(occ), cap=cap)))(a, b))
    ref = np.array([_ref_blocked(occ, p, q) for p, q in zip(a, b)])
    assert 0.2 < ref.mean() < 0.95  # both outcomes well represented
    np.testing.assert_array_equal(mine, ref)
    np.testing.assert_array_equal(mine, metrics)


def test_hand_cases():
    occ = np.zeros((4, 4), bool)
    occ[1, 1] = True
    t = segment_tables(jnp.asarray(occ))
    check = jax.jit(functools.partial(segment_blocked, t, cap=6))
    f = lambda a, b: bool(check(jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32)))  # noqa: E731
    assert not f([0, 0], [0, 3])  # along row 0
    assert f([0, 0], [2, 2])  # through the blocked cell
    assert f([0, 2], [2, 0])  # a diagonal through the corner of (1, 1)... and (1, 1) itself
    assert f([0.5, 0], [0.5, 3])  # along the boundary of row 1: touches (1, 1)
    assert not f([0.5 - 2 * EPS, 0], [0.5 - 2 * EPS, 3])  # just clear of it
    assert f([0, 0], [-0.6, 0])  # leaves the map
    assert not bool(point_blocked(t, jnp.asarray([0.49, 0.49], jnp.float32)))
    assert bool(point_blocked(t, jnp.asarray([0.5, 0.5], jnp.float32)))  # the corner of (1, 1)
