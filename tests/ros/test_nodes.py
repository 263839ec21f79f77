"""The planner and simulator nodes against a real rosmaster (127.0.0.1, a free port).

One rosmaster and one planner node serve the whole module (the node imports JAX once); each
test starts its own simulator and sends its goal with ``rostopic pub``, as the README does.
What is checked comes from outside the nodes: the simulator's pose trace against the ground
truth map (distance of every pose to every blocked cell's square, scipy), the goal distance of
the last pose, and start/goal pairs picked with scipy's connected components.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.ndimage as ndi

from conftest import CROP, WILLOW, cell_centre, min_clearance, read_trace, requires_ros, write_crop

pytestmark = requires_ros()

ROBOT_RADIUS = 0.1
GOAL_TOLERANCE = 0.15
FAST = ["--max-linear", "2.0", "--max-angular", "4.0"]
# crop cells (row, col): the open area at the top and the corridor at the bottom left
START, GOAL = (40, 110), (180, 55)
NEAR = (35, 100)  # 1.2 m from START
MID = (110, 120)  # 7 m from START
OPEN = (110, 60)  # 8.6 m from START, behind the free-standing obstacles
POCKET = (157, 125)  # a free cell enclosed by occupied and unknown cells


@pytest.fixture(scope="module")
def crop(tmp_path_factory, data):
    from pbjax.maps.io.ros import load_ros

    y = write_crop(data / WILLOW, CROP[:2], CROP[2:], tmp_path_factory.mktemp("crop"))
    occ, meta = load_ros(y)
    return y, occ, meta


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    """A private rosmaster and one planner node (astar), stopped at the end of the module."""
    from pbjax.ros.launch import Launch, pbjax_command

    launch = Launch(tmp_path_factory.mktemp("ros"))
    try:
        launch.start_master()
        node = launch.spawn("planner", pbjax_command("ros", "plan", "--planner", "astar", "--goal-tolerance",
                                                     str(GOAL_TOLERANCE), "--replan-interval", "0.5", *FAST))
        node.wait_for(r"pbjax planner: ready", 90)
        launch.wait_subscribed("/move_base_simple/goal", "/pbjax_planner", 30)
        yield launch, node
    finally:
        launch.close()


def start_sim(launch, node, map_yaml, start_xy, trace, *extra):
    from pbjax.ros.launch import pbjax_command

    mark = len(node.lines)
    sim = launch.spawn("sim", pbjax_command("ros", "sim", "--map", str(map_yaml), "--start", f"{start_xy[0]},{start_xy[1]},0",
                                            "--robot-radius", str(ROBOT_RADIUS), "--trace", str(trace), *extra))
    node.wait_for(r"map accepted", 60, start=mark)
    return sim


def drive(launch, node, goal_xy, timeout):
    """Sends a goal and waits for the node's verdict; returns ``(verdict line, its index)``."""
    mark = len(node.lines)
    launch.publish_goal(*goal_xy)
    node.wait_for(r"goal received", 20, start=mark)
    i, line = node.wait_for(r"pbjax planner: (reached|unreachable|aborted)", timeout, start=mark)
    return line, i


def check_run(sim, trace, meta, goal_xy):
    sim.stop()  # flushes the trace
    t = read_trace(trace)
    assert t.shape[0] > 10
    assert "collision" not in sim.output, sim.output[-2000:]
    assert not t[:, 6].any()
    assert min_clearance(meta, t[::2, 1:3]) >= ROBOT_RADIUS - 1e-6
    assert math.dist(t[-1, 1:3], goal_xy) <= GOAL_TOLERANCE + 0.05
    return t


def _pair_on(occ, meta, a, b):
    """(a, b) as world points after checking, with scipy, that they are connected with 0.4 m clearance."""
    clear = ndi.distance_transform_edt(~occ) * meta["resolution"] >= 0.4
    lab, _ = ndi.label(clear, structure=np.ones((3, 3)))
    assert lab[a] and lab[a] == lab[b], "test setup: start and goal are not connected"
    return cell_centre(meta, *a), cell_centre(meta, *b)


def test_astar_drives_across_the_crop_without_collision(ros, crop, tmp_path):
    launch, node = ros
    y, occ, meta = crop
    s, g = _pair_on(occ, meta, START, GOAL)
    launch.set_param("/pbjax_planner/planner", "astar")
    launch.set_param("/pbjax_planner/unknown", "blocked")
    sim = start_sim(launch, node, y, s, tmp_path / "trace.csv")
    line, _ = drive(launch, node, g, 90)
    assert "reached" in line, node.output[-3000:]
    t = check_run(sim, tmp_path / "trace.csv", meta, g)
    travelled = np.hypot(*np.diff(t[:, 1:3], axis=0).T).sum()
    assert travelled >= math.dist(s, g)


def test_ompl_planner_drives_on_the_crop_without_collision_and_its_worker_goes(ros, crop, tmp_path):
    launch, node = ros
    y, occ, meta = crop
    s, g = _pair_on(occ, meta, START, MID)
    launch.set_param("/pbjax_planner/planner", "rrt_connect")
    launch.set_param("/pbjax_planner/unknown", "blocked")
    sim = start_sim(launch, node, y, s, tmp_path / "trace.csv")
    try:
        line, i = drive(launch, node, g, 60)
        workers = ompl_workers(node.popen.pid)
    finally:
        launch.set_param("/pbjax_planner/planner", "astar")
    assert "reached" in line, node.output[-3000:]
    assert any("planning" in ln and "rrt_connect" in ln for ln in node.lines[:i])
    check_run(sim, tmp_path / "trace.csv", meta, g)
    # the OMPL worker process goes when the node switches planners (at its next goal)
    assert workers
    line, _ = drive(launch, node, g, 30)
    deadline = time.monotonic() + 10
    while any(Path(f"/proc/{w}").exists() for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(Path(f"/proc/{w}").exists() for w in workers)


def ompl_workers(pid: int) -> list:
    """Pids of the OMPL worker processes (pbjax.planners._procpool) among ``pid``'s children."""
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids += [int(k) for k in (task / "children").read_text().split()]
    out = []
    for k in kids:
        try:
            if "_procpool" in Path(f"/proc/{k}/cmdline").read_bytes().decode(errors="replace"):
                out.append(k)
        except OSError:
            pass
    return out


def test_exploration_reaches_the_goal_on_an_unseen_map(ros, crop, tmp_path):
    launch, node = ros
    y, occ, meta = crop
    s, g = _pair_on(occ, meta, START, OPEN)
    launch.set_param("/pbjax_planner/planner", "astar")
    launch.set_param("/pbjax_planner/unknown", "free")
    try:
        mark = len(node.lines)
        sim = start_sim(launch, node, y, s, tmp_path / "trace.csv", "--explore", "--map-rate", "4")
        line, i = drive(launch, node, g, 120)
    finally:
        launch.set_param("/pbjax_planner/unknown", "blocked")
    assert "reached" in line, node.output[-3000:]
    maps = [ln for ln in node.lines[mark:i] if "map accepted" in ln]
    plans = [ln for ln in node.lines[mark:i] if "planning (" in ln]
    assert len(maps) >= 3 and len(plans) >= 2  # the map grew and the node replanned on it
    check_run(sim, tmp_path / "trace.csv", meta, g)


def test_unreachable_goal_is_reported_once_and_not_retried(ros, crop, tmp_path):
    launch, node = ros
    y, occ, meta = crop
    lab, _ = ndi.label(~occ, structure=np.ones((3, 3)))  # 8-connected: a superset of the legal moves
    assert not occ[POCKET] and lab[POCKET] != lab[START]
    s, g = cell_centre(meta, *START), cell_centre(meta, *POCKET)
    sim = start_sim(launch, node, y, s, tmp_path / "trace.csv")
    line, i = drive(launch, node, g, 30)
    assert "unreachable" in line and "found no path" in line, node.output[-3000:]
    time.sleep(2.0)
    later = node.lines[i + 1:]
    assert not any("planning" in ln for ln in later), later
    sim.stop()
    t = read_trace(tmp_path / "trace.csv")
    assert np.hypot(*(t[:, 1:3] - t[0, 1:3]).T).max() < 0.05  # it never set off


def test_malformed_maps_are_rejected_and_the_node_keeps_running(ros, crop, tmp_path):
    launch, node = ros
    y, occ, meta = crop
    s = cell_centre(meta, *START)
    sim = start_sim(launch, node, y, s, tmp_path / "trace.csv")
    bad = {
        "data": "{info: {resolution: 0.1, width: 3, height: 2}, data: [0, 0, 0]}",
        "info.resolution": "{info: {resolution: -0.5, width: 2, height: 1}, data: [0, 0]}",
    }
    for field, msg in bad.items():
        mark = len(node.lines)
        launch.spawn("rostopic pub map", ["rostopic", "pub", "-1", "/map", "nav_msgs/OccupancyGrid", msg])
        _, line = node.wait_for(r"map rejected", 20, start=mark)
        assert "[ERROR]" in line and f"map rejected: {field}" in line
    assert node.popen.poll() is None
    # still planning on the last good map: a short drive
    _, g = _pair_on(occ, meta, START, NEAR)
    line, _ = drive(launch, node, g, 30)
    assert "reached" in line, node.output[-3000:]
    check_run(sim, tmp_path / "trace.csv", meta, g)
