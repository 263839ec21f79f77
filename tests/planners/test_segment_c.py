"""The compiled segment test (pbjax/planners/_csrc/segment.c) against ExactGrid's Python walk,
its reference: the same answer for every query, on random and on the awkward segments (cell
boundaries, the margin's edge, corners, points, the map's edge, outside the map).

The Python walk itself is checked against the reference checker in test_ompl.py
(test_exact_grid_is_never_laxer_than_the_reference).
"""

import numpy as np
import pytest

from pbjax.planners import _grid
from pbjax.planners._grid import MARGIN, ExactGrid


def test_the_compiled_walk_is_built_and_used():
    assert _grid._free2_c is not None, "pbjax.planners._segment was not built (pip install -e .)"
    assert ExactGrid(np.zeros((3, 4), bool)).compiled and ExactGrid(np.zeros((2, 3, 4), bool)).compiled
    assert not ExactGrid(np.zeros((3, 4), bool), compiled=False).compiled


def _awkward(rng, shape, n):
    """Endpoints on cell boundaries +- the margin, on centres, just outside the map, plus uniform ones."""
    nd = len(shape)
    hi = np.asarray(shape, float) - 0.5
    pts = []
    for _ in range(n):
        kind = rng.integers(4)
        if kind == 0:  # a cell boundary, exactly or at the margin's edge
            p = rng.integers(0, np.asarray(shape) + 1) - 0.5 + rng.choice([0.0, MARGIN, -MARGIN, 2 * MARGIN], size=nd)
        elif kind == 1:  # a cell centre
            p = rng.integers(0, shape).astype(float)
        elif kind == 2:  # around the map's edge, inside and out
            p = rng.uniform(-1.0, hi + 0.5)
        else:
            p = rng.uniform(-0.5, hi)
        pts.append(p)
    return np.asarray(pts)


@pytest.mark.parametrize("shape", [(9, 11), (12, 7), (5, 6, 7), (7, 4, 6)])
def test_compiled_and_python_walks_agree(shape):
    rng = np.random.default_rng(sum(shape))  # test data only
    nd = len(shape)
    for fill in (0.1, 0.35):
        occ = rng.random(shape) < fill
        fast, ref = ExactGrid(occ), ExactGrid(occ, compiled=False)
        a = _awkward(rng, shape, 2500)
        b = _awkward(rng, shape, 2500)
        lattice = rng.integers(-3, 4, size=(2500, nd))
        b[::3] = a[::3] + lattice[::3]  # axis-aligned and exact diagonal segments
        b[1::7] = a[1::7]  # points
        answers = set()
        for p, q in zip(a, b):
            want = ref.segment_free(p, q)
            assert fast.segment_free(p, q) == want, (p.tolist(), q.tolist())
            answers.add(want)
        assert answers == {True, False}
        for p in a[:500]:  # the OMPL state validity callback
            assert fast.state_valid(p) == ref.state_valid(p), p.tolist()


def test_hand_cases():
    # a wall in column 2 of a 4x5 grid with a gap in row 1
    occ = np.zeros((4, 5), bool)
    occ[:, 2] = True
    occ[1, 2] = False
    g = ExactGrid(occ)
    assert g.segment_free2(1.0, 0.0, 1.0, 4.0)  # along the gap's row
    assert not g.segment_free2(0.0, 0.0, 0.0, 4.0)  # through the wall
    assert not g.segment_free2(1.0, 0.0, 2.0, 4.0)  # leaves the gap's row inside the wall column
    assert not g.segment_free2(0.5 + MARGIN / 2, 1.0, 0.5 + MARGIN / 2, 3.0)  # within the margin of row 0
    assert g.segment_free2(0.5 + 2 * MARGIN, 1.0, 0.5 + 2 * MARGIN, 3.0)  # just past it
    assert not g.segment_free2(-0.6, 0.0, 1.0, 0.0)  # starts outside the map
    assert not g.segment_free2(float("nan"), 0.0, 1.0, 0.0)  # a non-finite coordinate: not free
    # 3D: one blocked voxel at the centre of a 3x3x3 grid
    occ3 = np.zeros((3, 3, 3), bool)
    occ3[1, 1, 1] = True
    g3 = ExactGrid(occ3)
    assert not g3.segment_free3(0.0, 0.0, 0.0, 2.0, 2.0, 2.0)  # the main diagonal crosses it
    assert g3.segment_free3(0.0, 0.0, 0.0, 0.0, 2.0, 2.0)  # a face diagonal on the grid's side
    assert not g3.segment_free3(0.0, 1.0, 1.0, 2.0, 1.0, 1.0)  # the axis through the centre
    assert g3.state_valid([0.0, 0.0, 0.0]) and not g3.state_valid([1.0, 1.0, 1.0])
    assert g3.state_valid([0.0, 0.0, 0.5])  # on the face between two free voxels
    assert not g3.state_valid([0.5, 0.5, 0.5])  # a corner of the blocked voxel
