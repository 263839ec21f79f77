"""Core types and the reference movement model, against hand-computed cases."""

import math

import numpy as np
import pytest

from pbjax import PlanResult, make_problems
from pbjax.moves import (
    MovementModel,
    continuous_path_is_legal,
    move_costs,
    moves,
    path_cost,
    path_is_legal,
    segment_cells,
    step_is_legal,
    sweep_offsets,
)
from pbjax.types import validate_result


def test_moves_counts_and_costs():
    assert len(moves(2)) == 8 and len(moves(2, 4)) == 4
    assert len(moves(3)) == 26 and len(moves(3, 6)) == 6 and len(moves(3, 18)) == 18
    c = sorted(set(np.round(move_costs(3), 6)))
    assert c == [1.0, round(math.sqrt(2), 6), round(math.sqrt(3), 6)]
    with pytest.raises(ValueError, match="connectivity"):
        moves(2, 6)


def test_sweep_offsets():
    assert sorted(map(tuple, sweep_offsets((1, 1)))) == [(0, 1), (1, 0), (1, 1)]
    assert len(sweep_offsets((1, -1, 1))) == 7
    assert sweep_offsets((0, 1)).tolist() == [[0, 1]]


def test_corner_cutting_rule():
    occ = np.zeros((3, 3), bool)
    occ[0, 1] = True
    assert not step_is_legal(occ, (0, 0), (1, 1))
    assert step_is_legal(occ, (0, 0), (1, 1), movement=MovementModel(corner_cutting=True))
    assert not step_is_legal(occ, (0, 0), (1, 1), movement=MovementModel(connectivity=4))
    assert step_is_legal(occ, (1, 0), (2, 1))
    assert not step_is_legal(occ, (0, 0), (0, 2))  # not a unit move
    assert not step_is_legal(occ, (0, 0), (-1, 0))  # outside is blocked


def test_path_is_legal_and_cost():
    occ = np.zeros((4, 4), bool)
    occ[1, 1:3] = True
    path = np.array([[0, 0], [0, 1], [0, 2], [0, 3], [1, 3], [2, 3], [3, 2]], float)
    assert path_is_legal(occ, path, start=(0, 0), goal=(3, 2))
    # (1, 3) -> (2, 2) would sweep the blocked (1, 2): corner cutting
    assert not path_is_legal(occ, np.array([[1, 3], [2, 2]], float))
    assert not path_is_legal(occ, path, goal=(3, 3))
    assert abs(path_cost(path) - (5 + math.sqrt(2))) < 1e-12
    through_wall = np.array([[0, 1], [1, 1], [2, 1]], float)
    assert not path_is_legal(occ, through_wall)
    assert not path_is_legal(occ, path[:0])
    assert not path_is_legal(occ, np.array([[0.5, 0.0], [1.0, 0.0]]))


def test_make_problems_reads_unbatched_cells_by_their_coordinate_count():
    one = make_problems(np.zeros((4, 4), bool), [0, 0], [3, 3])
    assert one.batch_size == 1 and one.shape == (4, 4)
    # [1, 4, 4] with 2-coordinate cells: a batch of one 2D map, not one 3D map
    b1 = make_problems(np.zeros((1, 4, 4), bool), [0, 0], [3, 3])
    assert b1.batch_size == 1 and b1.shape == (4, 4)
    # with 3-coordinate cells the same array is one 3D map
    v = make_problems(np.zeros((1, 4, 4), bool), [0, 0, 0], [0, 3, 3])
    assert v.batch_size == 1 and v.shape == (1, 4, 4)
    # a batch of maps sharing one start and goal
    b3 = make_problems(np.zeros((3, 4, 4), bool), [0, 1], [3, 2])
    assert b3.batch_size == 3
    np.testing.assert_array_equal(np.asarray(b3.start), [[0, 1]] * 3)
    np.testing.assert_array_equal(np.asarray(b3.goal), [[3, 2]] * 3)
    with pytest.raises(ValueError, match=r"occupancy: start and goal have 2 coordinates.*got shape \(2, 2, 4, 4\)"):
        make_problems(np.zeros((2, 2, 4, 4), bool), [0, 0], [3, 3])


def test_make_problems_validation_names_field():
    occ = np.zeros((2, 5, 5), bool)
    s = np.zeros((2, 2), np.int32)
    g = np.full((2, 2), 4, np.int32)
    p = make_problems(occ, s, g)
    assert p.batch_size == 2 and p.shape == (5, 5) and np.isnan(np.asarray(p.optimal)).all()
    with pytest.raises(TypeError, match="occupancy"):
        make_problems(occ.astype(np.int8), s, g)
    with pytest.raises(ValueError, match="goal"):
        make_problems(occ, s, g[:1])
    occ2 = occ.copy()
    occ2[1, 4, 4] = True
    with pytest.raises(ValueError, match="goal: problem 1"):
        make_problems(occ2, s, g)
    with pytest.raises(ValueError, match=r"start: problem 0.*outside the map of shape \(\d+, \d+\)$"):
        make_problems(occ, s - 1, g)


def test_validate_result_names_field():
    p = make_problems(np.zeros((2, 5, 5), bool), np.zeros((2, 2), np.int32), np.ones((2, 2), np.int32))
    good = PlanResult(np.zeros((2, 3, 2), np.float32), np.zeros(2, np.int32), None, np.zeros(2, np.int32))
    validate_result(good, p)
    bad = good.replace(visited=np.zeros((2, 4, 5), bool))
    with pytest.raises(ValueError, match="visited"):
        validate_result(bad, p)


def test_segment_cells_supercover():
    # a grid diagonal passes through the shared corner: both orthogonal cells are touched
    assert sorted(map(tuple, segment_cells((0, 0), (1, 1)))) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    # (0,0) -> (1,3) crosses the corner point (0.5, 1.5) at t = 1/2: four cells meet there
    assert sorted(map(tuple, segment_cells((0, 0), (1, 3)))) == [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (1, 3)]
    # (0,0) -> (1,2) crosses row 0.5 at t=1/2 where col = 1 (inside a cell): no corner
    assert sorted(map(tuple, segment_cells((0, 0), (1, 2)))) == [(0, 0), (0, 1), (1, 1), (1, 2)]
    assert segment_cells((0.2, 0.1), (0.3, 0.4)).tolist() == [[0, 0]]
    assert len(segment_cells((0, 0, 0), (1, 1, 1))) == 8
    assert segment_cells((0, 0), (0, 3)).tolist() == [[0, 0], [0, 1], [0, 2], [0, 3]]


def test_continuous_path_is_legal():
    occ = np.zeros((4, 4), bool)
    occ[0, 1] = True
    assert not continuous_path_is_legal(occ, [[0, 0], [1, 1]])  # clips the blocked corner
    assert continuous_path_is_legal(occ, [[0, 0], [1, 0], [3, 3]], goal=(3, 3))
    assert continuous_path_is_legal(occ, [[0, 0], [1, 0], [2.8, 2.7]], goal=(3, 3))
    assert not continuous_path_is_legal(occ, [[0, 0], [1, 0], [2.0, 2.0]], goal=(3, 3))
    assert not continuous_path_is_legal(occ, [[0, 0], [-1, 0]])


def _shared_batch():
    """Three 6x6 maps and seven problems on them (map_index), with the copies made by hand."""
    maps = np.zeros((3, 6, 6), bool)
    maps[0, 2, :5] = True
    maps[1, :, 3] = True
    maps[1, 5, 3] = False
    maps[2, 1:5, 1:5] = True
    index = np.array([2, 0, 0, 1, 2, 1, 0], np.int32)
    start = np.array([[0, 0], [0, 0], [5, 5], [0, 0], [5, 0], [1, 5], [3, 0]], np.int32)
    goal = np.array([[5, 5], [5, 0], [0, 5], [0, 5], [0, 5], [4, 0], [0, 0]], np.int32)
    return maps, index, start, goal


def test_map_table_and_index():
    maps, index, start, goal = _shared_batch()
    p = make_problems(maps, start, goal, map_index=index)
    assert p.batch_size == 7 and p.num_maps == 3 and p.shape == (6, 6) and p.ndim == 2
    np.testing.assert_array_equal(np.asarray(p.occupancy), maps[index])  # read-only per-problem view
    np.testing.assert_array_equal(np.asarray(p.map_id), index)  # map ids default to the table rows
    for i in range(7):
        np.testing.assert_array_equal(np.asarray(p.map_of(i)), maps[index[i]])
    # one map shared by every problem: a table of one
    one = make_problems(maps[0], start[1:3], goal[1:3], map_index=np.zeros(2, np.int32))
    assert one.num_maps == 1 and one.batch_size == 2
    # generated batches: one map per problem, no index, no gather
    own = make_problems(maps, start[:3], goal[:3])
    assert own.map_index is None and own.occupancy is own.maps


def test_slicing_a_shared_batch_keeps_only_the_maps_it_uses():
    maps, index, start, goal = _shared_batch()
    p = make_problems(maps, start, goal, map_index=index)
    for idx in (slice(1, 3), slice(3, 6), np.array([6, 3, 3]), 4, -1, slice(None)):
        q = p[idx]
        want = index[idx] if not isinstance(idx, int) else index[[idx]]
        assert q.num_maps == len(np.unique(want))
        np.testing.assert_array_equal(np.asarray(q.occupancy), maps[np.atleast_1d(want)])
        np.testing.assert_array_equal(np.asarray(q.start), start[idx].reshape(-1, 2))
    assert p[1:3].num_maps == 1  # two problems on map 0: one map
    # inside jit the table cannot be compacted: it is kept whole
    import jax

    n_maps = jax.jit(lambda p: p[1:3].maps.shape[0])(p)
    assert int(n_maps) == 3


def test_validation_reads_the_table():
    maps, index, start, goal = _shared_batch()
    bad = goal.copy()
    bad[4] = [2, 2]  # blocked on map 2 (problem 4's), free on map 0
    with pytest.raises(ValueError, match=r"goal: problem 4: cell \[2, 2\] is blocked"):
        make_problems(maps, start, bad, map_index=index)
    with pytest.raises(ValueError, match="map_index: problem 1: row 3 is outside the table of 3 maps"):
        make_problems(maps, start, goal, map_index=np.where(np.arange(7) == 1, 3, index))
    with pytest.raises(ValueError, match="map_index"):
        make_problems(maps, start, goal, map_index=index[:5])
    with pytest.raises(TypeError, match="map_index"):
        make_problems(maps, start, goal, map_index=index.astype(np.float32))
    with pytest.raises(ValueError, match=r"occupancy \(maps\): without map_index, expected one map per problem \(B=7, as start has\), got 3"):
        make_problems(maps, start, goal)


def test_make_problems_rejects_bad_values_naming_the_argument():
    """Values no map, scenario or generator produces fail at entry, naming the argument and problem."""
    occ = np.zeros((2, 5, 6), bool)
    s = np.zeros((2, 2), np.int32)
    g = np.full((2, 2), 4, np.int32)
    ok = make_problems(occ, s, g, extent=[[5, 6], [3, 4]], optimal=[np.nan, 0.0], resolution=0.05, family_id=[1, 0],
                       families=("a", "b"), map_id=[0, 0], map_names=("m",))
    assert ok.family_of(0) == "b" and ok.map_name_of(1) == "m"
    with pytest.raises(ValueError, match="start: the batch is empty"):
        make_problems(occ[:0], s[:0], g[:0])
    with pytest.raises(ValueError, match="map_index: the batch is empty"):
        make_problems(occ, s[:0], g[:0], map_index=np.zeros(0, np.int32))
    with pytest.raises(ValueError, match=r"resolution: problem 0: -0.5 is not a finite number"):
        make_problems(occ, s, g, resolution=-0.5)
    with pytest.raises(ValueError, match="resolution: problem 1"):
        make_problems(occ, s, g, resolution=[1.0, np.inf])
    with pytest.raises(ValueError, match=r"optimal: problem 1: -3.0 is not a length >= 0"):
        make_problems(occ, s, g, optimal=[2.0, -3.0])
    with pytest.raises(ValueError, match=r"extent: problem 1: \[5, 7\] is not within 1 .. the grid shape \(5, 6\)"):
        make_problems(occ, s, g, extent=[[5, 6], [5, 7]])
    with pytest.raises(ValueError, match="extent: problem 0"):
        make_problems(occ, s, g, extent=[[0, 6], [5, 6]])
    with pytest.raises(ValueError, match=r"family_id: problem 1: 2 is not an index into the 2 names of families \('a', 'b'\)"):
        make_problems(occ, s, g, family_id=[0, 2], families=("a", "b"))
    with pytest.raises(ValueError, match="family_id: problem 0: -1"):
        make_problems(occ, s, g, family_id=[-1, 0])
    with pytest.raises(ValueError, match="map_id: problem 0: 1 is not an index into the 1 names of map_names"):
        make_problems(occ, s, g, map_id=[1, 0], map_names=("m",))
