"""The README's ROS picture: a real run of the simulator and the planner node, drawn.

Starts a private rosmaster, ``pbjax ros sim`` on the Willow Garage map and ``pbjax ros plan``,
sends a goal across the map with ``rostopic pub``, records every ``/plan`` and (with
``--explore``) the last ``/map``, and draws the map, the last plan and the robot's trace with
matplotlib.

    python experiments/ros_run_picture.py --explore --out docs/images/ros_run.png
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

WILLOW = "ros_maps/turtlebot_apps/willow-2010-02-18-0.10.yaml"
START, GOAL = (60, 190), (540, 320)  # cells of the full map


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="astar")
    ap.add_argument("--explore", action="store_true", help="the simulator publishes only what the laser has seen")
    ap.add_argument("--out", default="docs/images/ros_run.png")
    ap.add_argument("--timeout", type=float, default=300.0)
    args = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pbjax.data import data_dir
    from pbjax.maps.io.ros import load_ros
    from pbjax.ros import _rospy
    from pbjax.ros.grid import Grid, grid_from_msg
    from pbjax.ros.launch import Launch, pbjax_command

    yaml = data_dir(required=True) / WILLOW
    _, meta = load_ros(yaml)
    grid = Grid(meta["values"], meta["resolution"], meta["origin"])
    s, g = grid.cell_to_world(START), grid.cell_to_world(GOAL)
    work = Path(tempfile.mkdtemp(prefix="pbjax-ros-picture-"))
    plans, last_map = [], {}
    with Launch(work) as launch:
        node = launch.spawn("planner", pbjax_command("ros", "plan", "--planner", args.planner, "--max-linear", "2.0",
                                                     "--max-angular", "4.0", *(["--unknown", "free"] if args.explore else [])))
        sim_args = ["--map", str(yaml), "--start", f"{s[0]},{s[1]},0", "--trace", str(work / "trace.csv")]
        sim = launch.spawn("sim", pbjax_command("ros", "sim", *sim_args, *(["--explore"] if args.explore else [])))
        node.wait_for(r"pbjax planner: ready", 120)
        os.environ.update({k: launch.env[k] for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOSTNAME", "ROS_HOME", "ROS_LOG_DIR")})
        ros = _rospy.load()
        rospy = ros.rospy
        rospy.init_node("pbjax_picture", disable_signals=True)
        lock = threading.Lock()

        def on_plan(msg):
            with lock:
                plans.append(np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses]).reshape(-1, 2))

        def on_map(msg):
            with lock:
                last_map["grid"] = msg

        rospy.Subscriber("/plan", ros.nav_msgs.Path, on_plan, queue_size=100)
        rospy.Subscriber("/map", ros.nav_msgs.OccupancyGrid, on_map, queue_size=1, buff_size=1 << 24)
        node.wait_for(r"map accepted", 60)
        launch.wait_subscribed("/move_base_simple/goal", "/pbjax_planner", 30)
        launch.publish_goal(float(g[0]), float(g[1]))
        _, verdict = node.wait_for(r"pbjax planner: (reached|unreachable|aborted)", args.timeout)
        print(verdict)
        sim.stop()
        rospy.signal_shutdown("done")
    trace = np.loadtxt(work / "trace.csv", delimiter=",", skiprows=1, ndmin=2)
    with lock:
        shown = grid_from_msg(last_map["grid"]) if args.explore and "grid" in last_map else grid
        plan = next((p for p in reversed(plans) if p.shape[0]), np.zeros((0, 2)))
        n_plans = sum(1 for p in plans if p.shape[0])
    v = shown.values
    img = np.where(v == 0, 1.0, np.where(v >= 100, 0.0, 0.75))
    h, w = v.shape
    res, (ox, oy, _) = shown.resolution, shown.origin
    fig, ax = plt.subplots(figsize=(7, 7.5))
    ax.imshow(img, cmap="gray", vmin=0, vmax=1, extent=(ox, ox + w * res, oy, oy + h * res), interpolation="nearest")
    if plan.shape[0]:
        ax.plot(plan[:, 0], plan[:, 1], "-", color="tab:blue", lw=1.2, label=f"last /plan ({n_plans} plans)")
    ax.plot(trace[:, 1], trace[:, 2], "-", color="tab:red", lw=1.6, label="robot trace (/odom)")
    ax.plot(*s, "o", color="tab:green", ms=8, label="start")
    ax.plot(*g, "*", color="tab:orange", ms=14, label="goal")
    mode = "exploration: /map from the laser, unknown cells free" if args.explore else "known map"
    ax.set_title(f"pbjax ros: {args.planner} on Willow Garage ({mode})\n{verdict.split('pbjax planner: ')[-1]}, "
                 f"{trace[-1, 0]:.0f} s", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"picture: {args.out}")
    return 0 if "reached" in verdict else 1


if __name__ == "__main__":
    sys.exit(main())
