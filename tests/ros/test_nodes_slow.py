"""Slow runs on the whole Willow Garage map (72 m of corridors): astar and rrt_connect, each
with its own rosmaster and nodes; the planner node's exit takes its OMPL worker with it."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from conftest import WILLOW, cell_centre, requires_ros
from test_nodes import ROBOT_RADIUS, GOAL_TOLERANCE, FAST, _pair_on, check_run, drive, ompl_workers

pytestmark = [requires_ros(), pytest.mark.slow]

# full-map cells: the top corridor and the far end of the lower building
FAR_START, FAR_GOAL = (60, 190), (540, 320)


@pytest.mark.parametrize("planner", ["astar", "rrt_connect"])
def test_robot_crosses_willow_garage(planner, data, tmp_path):
    from pbjax.maps.io.ros import load_ros
    from pbjax.ros.launch import Launch, pbjax_command

    occ, meta = load_ros(data / WILLOW)
    s, g = _pair_on(occ, meta, FAR_START, FAR_GOAL)
    with Launch(tmp_path / "ros") as launch:
        node = launch.spawn("planner", pbjax_command("ros", "plan", "--planner", planner,
                                                     "--goal-tolerance", str(GOAL_TOLERANCE), *FAST))
        sim = launch.spawn("sim", pbjax_command("ros", "sim", "--map", str(data / WILLOW), "--start", f"{s[0]},{s[1]},0",
                                                "--robot-radius", str(ROBOT_RADIUS), "--trace", str(tmp_path / "trace.csv")))
        node.wait_for(r"pbjax planner: ready", 90)
        node.wait_for(r"map accepted", 60)
        launch.wait_subscribed("/move_base_simple/goal", "/pbjax_planner", 30)
        line, _ = drive(launch, node, g, 240)
        assert "reached" in line, node.output[-3000:]
        check_run(sim, tmp_path / "trace.csv", meta, g)
        workers = ompl_workers(node.popen.pid)
        assert bool(workers) == (planner == "rrt_connect")
        os.kill(node.popen.pid, signal.SIGINT)  # the node alone, not its process group
        assert node.popen.wait(30) == 0
        deadline = time.monotonic() + 10
        while any(Path(f"/proc/{w}").exists() for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(Path(f"/proc/{w}").exists() for w in workers)
