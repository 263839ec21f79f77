"""Planning latency of the ROS planner node on a 512x512 ROS map: OccupancyGrid in, Path out.

A 512x512 window of the Willow Garage map (0.1 m cells) is published as ``nav_msgs/OccupancyGrid``
to a running ``pbjax ros plan`` node (private rosmaster on 127.0.0.1) that has a goal across the
window and a fixed ``/odom`` pose; every new map makes the node replan
(``--replan-interval 0``) and publish ``nav_msgs/Path`` on ``/plan``. The latency is the wall
time from ``publish(map)`` here to the ``/plan`` callback here: serialisation, TCP, the node's
conversion and checks, inflation, planning, the path message. The node polls at ``--rate`` Hz,
which adds up to one period (reported).

In the same run, on the same grid: the node's planning function alone
(:meth:`pbjax.ros.navigation.Navigator.plan`: conversion, inflation, planning, the reference
check) and the plain ``astar`` plan call on the inflated occupancy as a one-problem batch.
Each figure is the median over ``--repeats`` runs after one warm-up (compilation).

    python benchmarks/ros_latency.py [--planner astar] [--repeats 20]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WILLOW = "ros_maps/turtlebot_apps/willow-2010-02-18-0.10.yaml"
WINDOW = (48, 560, 27, 539)  # rows, cols of the full 608 x 566 map
START, GOAL = (60 - 48, 190 - 27), (540 - 48, 320 - 27)  # window cells


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="astar", help="the node's planner (default astar)")
    ap.add_argument("--repeats", type=int, default=20, help="timed runs per figure (default 20)")
    ap.add_argument("--rate", type=float, default=500.0, help="the node's loop rate, Hz (default 500)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats: must be >= 1")

    from pbjax.data import data_dir
    from pbjax.maps.io.ros import load_ros
    from pbjax.ros import _rospy
    from pbjax.ros.grid import Grid, grid_to_fields
    from pbjax.ros.launch import Launch, pbjax_command

    why = _rospy.why_unavailable()
    if why:
        print(f"ROS 1 is not available: {why}", file=sys.stderr)
        return 2
    _, meta = load_ros(data_dir(required=True) / WILLOW)
    r0, r1, c0, c1 = WINDOW
    values = meta["values"][r0:r1, c0:c1]
    res = meta["resolution"]
    origin = (meta["origin"][0] + c0 * res, meta["origin"][1] + (meta["values"].shape[0] - r1) * res, 0.0)
    grid = Grid(values=values, resolution=res, origin=origin)
    start_xy, goal_xy = grid.cell_to_world(START), grid.cell_to_world(GOAL)
    print(f"map: Willow Garage window {values.shape[0]} x {values.shape[1]} cells of {res} m; "
          f"start ({start_xy[0]:.2f}, {start_xy[1]:.2f}), goal ({goal_xy[0]:.2f}, {goal_xy[1]:.2f}); planner {args.planner}")

    with Launch(tempfile.mkdtemp(prefix="pbjax-ros-bench-")) as launch:
        launch.start_master()
        node = launch.spawn("planner", pbjax_command("ros", "plan", "--planner", args.planner, "--replan-interval", "0",
                                                     "--rate", str(args.rate), "--stuck-timeout", "1e9"))
        node.wait_for(r"pbjax planner: ready", 120)
        os.environ.update({k: launch.env[k] for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOSTNAME", "ROS_HOME", "ROS_LOG_DIR")})
        ros = _rospy.load()
        rospy = ros.rospy
        rospy.init_node("pbjax_latency_bench", disable_signals=True)
        map_pub = rospy.Publisher("/map", ros.nav_msgs.OccupancyGrid, queue_size=1)
        odom_pub = rospy.Publisher("/odom", ros.nav_msgs.Odometry, queue_size=1)
        goal_pub = rospy.Publisher("/move_base_simple/goal", ros.geometry_msgs.PoseStamped, queue_size=1)
        got = {"n": 0, "t": 0.0, "poses": 0}
        cond = threading.Condition()

        def on_plan(msg):
            with cond:
                got.update(n=got["n"] + 1, t=time.perf_counter(), poses=len(msg.poses))
                cond.notify_all()

        rospy.Subscriber("/plan", ros.nav_msgs.Path, on_plan, queue_size=10)
        for topic in ("/map", "/odom", "/move_base_simple/goal"):
            launch.wait_subscribed(topic, "/pbjax_planner", 30)
        f = grid_to_fields(values, res, origin)
        msg = ros.nav_msgs.OccupancyGrid()
        msg.header.frame_id = "map"
        msg.info.resolution, msg.info.width, msg.info.height = f["resolution"], f["width"], f["height"]
        msg.info.origin.position.x, msg.info.origin.position.y = f["position"][:2]
        msg.info.origin.orientation.w = 1.0
        msg.data = f["data"].tolist()
        od = ros.nav_msgs.Odometry()
        od.header.frame_id = "map"
        od.pose.pose.position.x, od.pose.pose.position.y = float(start_xy[0]), float(start_xy[1])
        od.pose.pose.orientation.w = 1.0
        time.sleep(0.5)  # let the publishers' connections settle
        odom_pub.publish(od)
        map_pub.publish(msg)
        time.sleep(0.5)
        gp = ros.geometry_msgs.PoseStamped()
        gp.header.frame_id = "map"
        gp.pose.position.x, gp.pose.position.y = float(goal_xy[0]), float(goal_xy[1])
        gp.pose.orientation.w = 1.0

        def one_plan(publish) -> float:
            with cond:
                n0 = got["n"]
            t0 = time.perf_counter()
            publish()
            with cond:
                if not cond.wait_for(lambda: got["n"] > n0, timeout=120):
                    raise TimeoutError(f"no /plan within 120 s; node output:\n{node.output[-3000:]}")
                return got["t"] - t0

        warm = one_plan(lambda: goal_pub.publish(gp))  # the first plan compiles
        if got["poses"] == 0:
            raise RuntimeError(f"the node found no path; node output:\n{node.output[-3000:]}")
        ros_times = []
        for _ in range(args.repeats):
            odom_pub.publish(od)
            ros_times.append(one_plan(lambda: map_pub.publish(msg)))
            time.sleep(0.05)
        rospy.signal_shutdown("done")

    import jax

    from pbjax import planners
    from pbjax.maps.io.common import problems_on_map
    from pbjax.ros.navigation import Navigator

    nav = Navigator(args.planner)
    nav.plan(grid, start_xy, goal_xy)
    nav_times, out = [], None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out = nav.plan(grid, start_xy, goal_xy)
        nav_times.append(time.perf_counter() - t0)
    nav.close()
    s_cell, g_cell = grid.world_to_cell(start_xy), grid.world_to_cell(goal_xy)
    occ = nav.planning_occupancy(grid, s_cell, g_cell, "blocked")
    problems = problems_on_map(occ, s_cell[None], g_cell[None], resolution=res, pad=64)
    astar = planners.make("astar")
    key = jax.random.key(0)
    jax.block_until_ready(astar.plan(key, problems).path)
    astar_times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        r = astar.plan(key, problems)
        jax.block_until_ready(r.path)
        astar_times.append(time.perf_counter() - t0)

    med = lambda xs: statistics.median(xs) * 1e3
    print(f"path: {got['poses']} poses over ROS, {out.path_xy.shape[0]} in-process, {out.length:.2f} m; "
          f"astar on the same grid: {int(r.path_len[0])} cells")
    print(f"first ROS plan (compilation included): {warm * 1e3:.1f} ms")
    print(f"{'figure (median of ' + str(args.repeats) + ')':<58} {'ms':>9}")
    print(f"{'ROS: OccupancyGrid published -> nav_msgs/Path received':<58} {med(ros_times):>9.1f}")
    print(f"{'  (node loop period, part of the above, at most)':<58} {1e3 / args.rate:>9.1f}")
    print(f"{'in-process: Navigator.plan (convert, inflate, plan, check)':<58} {med(nav_times):>9.1f}")
    print(f"{'baseline: astar.plan on the same inflated grid':<58} {med(astar_times):>9.1f}")
    print(f"ROS latency / astar plan call: {med(ros_times) / med(astar_times):.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
