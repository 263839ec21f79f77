"""GridPlanner, and the movement model every grid planner takes through ``planners.make``."""

import jax.numpy as jnp
import numpy as np
import pytest

import pbjax.planners as planners
from pbjax.moves import MOVINGAI, MovementModel
from pbjax.planners.common import KernelOutput, make_grid_planner
from pbjax.types import make_problems

GRID = ["astar", "dijkstra", "wavefront", "potential_field"]


@pytest.mark.parametrize("name", GRID)
def test_loose_movement_fields_fold_into_one_model(name):
    assert planners.make(name).movement == MOVINGAI
    assert planners.make(name, connectivity=4).movement == MovementModel(connectivity=4)
    both = MovementModel(corner_cutting=True, unit_cost=True)
    assert planners.make(name, corner_cutting=True, unit_cost=True).movement == both
    m = MovementModel(connectivity=26, corner_cutting=True)
    assert planners.make(name, movement=m).movement == m
    assert planners.make(name, movement=m.to_dict()).movement == m
    assert planners.movement_of(planners.make(name, connectivity=4)) == MovementModel(connectivity=4)


@pytest.mark.parametrize("name", GRID)
def test_bad_movement_options_name_the_field(name):
    with pytest.raises(TypeError, match="corner_cutting"):
        planners.make(name, corner_cutting="no")  # refused, not taken as true
    with pytest.raises(ValueError, match="connectivity"):
        planners.make(name, connectivity=5)
    with pytest.raises(TypeError, match="not both"):
        planners.make(name, movement=MovementModel(), connectivity=4)


@pytest.mark.parametrize("name", ["bug1", "bug2"])
def test_bug_moves_are_fixed(name):
    p = planners.make(name)
    assert p.movement == MOVINGAI and p.movement.connectivity_for(2) == 8
    with pytest.raises(TypeError, match=name):
        planners.make(name, connectivity=4)


def test_repr_and_step_caps():
    r = repr(planners.make("astar", connectivity=4, lanes=8))
    assert "'astar'" in r and "connectivity=4" in r and "lanes=8" in r
    a, b = planners.make("astar", lanes=8), planners.make("astar", lanes=8)
    assert a == b and hash(a) == hash(b) and a != planners.make("astar", lanes=4)  # usable as keys
    assert planners.make("potential_field", max_steps=5).max_path_len == 6  # the start plus 5 moves
    assert planners.make("bug1", max_steps=7).max_path_len == 8
    with pytest.raises(ValueError, match="max_path_len"):
        planners.make("dijkstra", max_path_len=0)


def test_grid_planner_passes_resolved_movement_length_and_options():
    seen = {}

    def kernel(occupancy, start, goal, *, movement, max_len, flavour):
        seen.update(movement=movement, max_len=max_len, flavour=flavour)
        b, nd = start.shape
        path = jnp.broadcast_to(start[:, None, :], (b, max_len, nd))
        return KernelOutput(path, jnp.ones((b,), jnp.int16), None, jnp.zeros((b,), jnp.int16), {"x": jnp.ones(b)})

    p = make_grid_planner("toy", kernel, MovementModel(corner_cutting=True), options={"flavour": 1}, dims=(3,))
    problems = make_problems(np.zeros((2, 3, 4, 5), bool), np.zeros((2, 3), np.int32), np.ones((2, 3), np.int32))
    r = p.plan(None, problems)
    assert seen == {"movement": MovementModel(connectivity=26, corner_cutting=True), "max_len": 60, "flavour": 1}
    assert r.path.shape == (2, 60, 3) and r.path.dtype == jnp.float32
    assert r.path_len.dtype == jnp.int32 and r.expansions.dtype == jnp.int32 and set(r.extras) == {"x"}
    flat = make_problems(np.zeros((1, 4, 4), bool), np.zeros((1, 2), np.int32), np.ones((1, 2), np.int32))
    with pytest.raises(ValueError, match="toy: only 3D"):
        p.plan(None, flat)
