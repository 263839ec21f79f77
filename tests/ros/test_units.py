"""The ROS package's parts that need no ROS: grid messages, the follower, the simulator, planning.

Oracles: hand-computed cells, poses and speeds; the map_server loader's own output for the
conversion; scipy's distance transform for clearance; the reference path checker.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import scipy.ndimage as ndi

from pbjax.ros.follower import PurePursuit, densify
from pbjax.ros.grid import Grid, GridError, grid_from_fields, grid_to_fields, quaternion_from_yaw, yaw_from_quaternion
from pbjax.ros.sim import Simulator

Q0 = (0.0, 0.0, 0.0, 1.0)


def test_importing_the_package_imports_no_ros():
    import pbjax.ros.cli  # noqa: F401
    import pbjax.ros.navigation  # noqa: F401

    assert not [m for m in sys.modules if m == "rospy" or m.startswith(("rospy.", "rosgraph", "genpy"))]


def test_grid_fields_flip_rows_and_keep_the_origin():
    # message rows bottom-up: row 0 of the message is the lowest world y
    data = [0, 100, -1,
            0, 0, 50]
    g = grid_from_fields(3, 2, 0.5, (1.0, 2.0, 0.0), Q0, data)
    assert g.values.tolist() == [[0, 0, 50], [0, 100, -1]]
    # loader layout (row 0 = top): cell (0, 2) is the message's (row 1, col 2), centre (1 + 2.5 * 0.5, 2 + 1.5 * 0.5)
    np.testing.assert_allclose(g.cell_to_world([0, 2]), [2.25, 2.75])
    assert tuple(g.world_to_cell([2.25, 2.75])) == (0, 2)
    np.testing.assert_allclose(g.world_to_cell_float([2.25, 2.75]), [0.0, 2.0])
    assert g.occupancy("blocked").tolist() == [[False, False, True], [False, True, True]]
    assert g.occupancy("free").tolist() == [[False, False, False], [False, True, False]]
    f = grid_to_fields(g.values, g.resolution, g.origin)
    assert f["data"].tolist() == data and (f["width"], f["height"]) == (3, 2)


def test_grid_yaw_and_the_loader_round_trip(data):
    from pbjax.maps.io.ros import load_ros

    for yaw in (0.0, 1.0, -2.5):
        assert yaw_from_quaternion(*quaternion_from_yaw(yaw)) == pytest.approx(yaw)
    occ, meta = load_ros(data / "ros_maps/navigation2/testmap.yaml")  # origin yaw 1.0
    f = grid_to_fields(meta["values"], meta["resolution"], meta["origin"])
    g = grid_from_fields(f["width"], f["height"], f["resolution"], f["position"], f["orientation"], f["data"])
    np.testing.assert_array_equal(g.occupancy(), occ)
    assert g.origin == pytest.approx(meta["origin"])
    cells = np.array([[0, 0], [3, 7], [occ.shape[0] - 1, occ.shape[1] - 1]])
    from pbjax.maps.io.ros import ros_cell_to_world

    np.testing.assert_allclose(g.cell_to_world(cells), ros_cell_to_world(meta, cells))
    np.testing.assert_array_equal(g.world_to_cell(g.cell_to_world(cells)), cells)


@pytest.mark.parametrize("kw, field", [
    (dict(data=[0, 0, 0]), "data"),
    (dict(resolution=0.0), "info.resolution"),
    (dict(resolution=-0.1), "info.resolution"),
    (dict(resolution=float("nan")), "info.resolution"),
    (dict(width=0, data=[]), "info.width"),
    (dict(data=[0, 0, 0, 101]), "data"),
    (dict(data=[0, 0, -2, 0]), "data"),
    (dict(orientation=(0.7071, 0.0, 0.0, 0.7071)), "info.origin.orientation"),
    (dict(position=(float("inf"), 0.0, 0.0)), "info.origin"),
])
def test_malformed_grids_are_rejected_naming_the_field(kw, field):
    args = dict(width=2, height=2, resolution=0.1, position=(0.0, 0.0, 0.0), orientation=Q0, data=[0, 0, 0, 0])
    args.update(kw)
    with pytest.raises(GridError, match=field.replace(".", r"\.")):
        grid_from_fields(args["width"], args["height"], args["resolution"], args["position"], args["orientation"], args["data"])


def test_pure_pursuit_hand_computed():
    pp = PurePursuit(lookahead=1.0, max_linear=1.0, max_angular=2.0, goal_tolerance=0.1, rotate_threshold=1.0, decel=100.0)
    path = densify([[0.0, 0.0], [10.0, 0.0]], 0.25)
    assert path.shape == (41, 2) and np.allclose(np.diff(path[:, 0]), 0.25)
    c = pp.command((0.0, 0.0, 0.0), path)
    assert (c.linear, c.angular, c.done) == (1.0, 0.0, False)
    # 0.5 m to the left of the path, heading along it: target (1, 0) at distance sqrt(1.25)
    c = pp.command((0.0, 0.5, 0.0), path)
    alpha = math.atan2(-0.5, 1.0)
    k = 2 * math.sin(alpha) / math.hypot(1.0, 0.5)
    assert c.angular == pytest.approx(c.linear * k) and c.angular < 0 and c.linear == pytest.approx(1.0)
    # facing away: turn on the spot, clipped to the angular limit
    c = pp.command((0.0, 0.0, math.pi / 2 + 0.5), path)
    assert c.linear == 0.0 and c.angular == pytest.approx(-2.0)
    # the angular limit caps the speed on a sharp arc
    c = pp.command((1.0, 0.9, -0.8), path)
    assert abs(c.angular) <= 2.0 + 1e-9
    assert pp.command((9.95, 0.0, 0.0), path).done
    with pytest.raises(ValueError, match="lookahead"):
        PurePursuit(lookahead=0.0)


def _open_grid(h=40, w=40, res=0.1):
    v = np.zeros((h, w), np.int16)
    return v, res


def test_simulator_moves_exactly_and_refuses_walls():
    v, res = _open_grid()
    v[:, 30] = 100  # a wall at column 30: x from 3.0 to 3.1 m
    g = Grid(v, res, (0.0, 0.0, 0.0))
    sim = Simulator(g, (1.0, 2.0, 0.0), robot_radius=0.2)
    r = sim.step(0.5, 0.0, 1.0)
    assert not r.collided and sim.pose == pytest.approx((1.5, 2.0, 0.0))
    # a quarter circle of radius 0.5 m: from (1.5, 2.0, 0) to (2.0, 2.5, pi/2)
    sim.step(0.5 * math.pi / 2, math.pi / 2, 1.0)
    assert sim.pose == pytest.approx((2.0, 2.5, math.pi / 2), abs=1e-9)
    sim.step(0.0, -math.pi / 2, 1.0)
    for _ in range(20):
        r = sim.step(1.0, 0.0, 0.1)
    assert r.collided and sim.collisions > 0
    assert 2.8 - 0.01 - 1e-9 <= sim.pose[0] <= 2.8  # stopped one sub-step short of touching x = 3.0
    assert sim.collides(2.81, 2.5) and not sim.collides(2.79, 2.5)
    with pytest.raises(ValueError, match="start pose"):
        Simulator(g, (3.05, 2.0, 0.0))


def test_laser_ranges_and_the_explored_map():
    v, res = _open_grid()
    v[:, 30] = 100
    g = Grid(v, res, (0.0, 0.0, 0.0))
    sim = Simulator(g, (1.0, 2.05, 0.0), laser_range=10.0, laser_beams=4)  # beams at -pi, -pi/2, 0, pi/2
    r = sim.scan()
    # straight ahead the wall starts at x = 3.0 (2.0 m), behind the map edge at x = 0 (1.0 m),
    # left/right the edges at y = 4.0 / 0 (1.95 / 2.05 m); within the march step of a quarter cell
    np.testing.assert_allclose(r, [1.0, 2.05, 2.0, 1.95], atol=res / 4 + 1e-9)
    row = 40 - 1 - int(2.05 / res)  # the robot's row
    assert (sim.known[row, 10:30] == 0).all() and sim.known[row, 30] == 100
    assert (sim.known[row, 31:] == -1).all() and sim.known[0, 0] == -1


def test_navigator_keeps_clearance_and_proves_unreachable():
    from pbjax.moves import path_is_legal
    from pbjax.ros.navigation import Navigator

    v = np.zeros((30, 40), np.int16)
    v[:, 20] = 100
    v[12:18, 20] = 0  # a 0.6 m gap
    g = Grid(v, 0.1, (0.0, 0.0, 0.0))
    nav = Navigator("astar", inflation_radius=0.2)
    s, e = g.cell_to_world([15, 5]), g.cell_to_world([15, 35])
    out = nav.plan(g, s, e)
    assert out.ok and out.unknown == "blocked"
    occ = nav.planning_occupancy(g, (15, 5), (15, 35), "blocked")
    assert path_is_legal(occ, out.path_cells, start=(15, 5), goal=(15, 35))
    edt = ndi.distance_transform_edt(v == 0) * 0.1
    cells = out.path_cells.astype(int)
    assert edt[cells[:, 0], cells[:, 1]].min() >= 0.2 - 1e-9
    np.testing.assert_allclose(out.path_xy, g.cell_to_world(out.path_cells))
    v2 = v.copy()
    v2[:, 20] = 100
    bad = nav.plan(Grid(v2, 0.1, (0.0, 0.0, 0.0)), s, e)
    assert not bad.ok and bad.final and "no path" in bad.reason
    assert nav.path_blocked(Grid(v2, 0.1, (0.0, 0.0, 0.0)), out, 0, s, e)
    assert not nav.path_blocked(g, out, 0, s, e)
    outside = nav.plan(g, s, (100.0, 1.0))
    assert not outside.ok and outside.final and "outside the map" in outside.reason


def test_unknown_cells_blocked_free_or_cautious():
    from pbjax.ros.navigation import Navigator

    # known free: a detour along the top rows; the direct way crosses unknown cells
    v = np.full((20, 30), -1, np.int16)
    v[0:4, :] = 0
    v[:, 0:4] = 0
    v[:, 26:] = 0
    g = Grid(v, 0.1, (0.0, 0.0, 0.0))
    s, e = g.cell_to_world([18, 1]), g.cell_to_world([18, 28])
    lengths = {}
    for mode in ("blocked", "free", "cautious"):
        out = Navigator("astar", inflation_radius=0.0, unknown=mode).plan(g, s, e)
        assert out.ok, (mode, out.reason)
        lengths[mode] = out.length
    assert lengths["free"] == pytest.approx(2.7)  # straight along row 18
    assert lengths["cautious"] == pytest.approx(lengths["blocked"]) and lengths["blocked"] > 4.0
    v[0:4, 10] = -1  # the known detour is cut: cautious now goes through unknown cells
    g = Grid(v, 0.1, (0.0, 0.0, 0.0))
    assert not Navigator("astar", inflation_radius=0.0, unknown="blocked").plan(g, s, e).ok
    out = Navigator("astar", inflation_radius=0.0, unknown="cautious").plan(g, s, e)
    assert out.ok and out.unknown == "free"
