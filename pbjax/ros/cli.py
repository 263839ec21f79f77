"""``pbjax ros``: the ROS 1 nodes.

    pbjax ros sim --map ../shared/data/ros_maps/turtlebot_apps/willow-2010-02-18-0.10.yaml --start 20.5,12.3,0
    pbjax ros sim --map MAP.yaml --start X,Y[,YAW] --explore     # /map built from the laser only
    pbjax ros plan --planner astar [--planner-option KEY=VALUE ...] [--unknown free]

Both need ROS 1 (rospy and the nav/geometry/sensor/std messages; see :mod:`pbjax.ros._rospy`)
and a running ``rosmaster`` (``$ROS_MASTER_URI``). ROS is imported when a command runs, never
when the parser is built.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from pbjax.cliargs import UsageError, check_int, check_number, parse_value

__all__ = ["add_parser", "run_plan", "run_sim"]


def _kv(text: str) -> tuple:
    key, eq, value = text.partition("=")
    key = key.strip()
    if not eq or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"--planner-option: expected KEY=VALUE, got {text!r}")
    return key, parse_value(value)


def _pose(text: str) -> tuple:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (2, 3) or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"--start: expected X,Y or X,Y,YAW (metres, radians), got {text!r}")
    return tuple(vals) if len(vals) == 3 else (vals[0], vals[1], 0.0)


def _positive(args, names):
    for n in names:
        v = getattr(args, n)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise UsageError(f"--{n.replace('_', '-')}: must be a positive finite number, got {v!r}")


def _ros_or_exit():
    from pbjax.ros import _rospy

    try:
        _rospy.load()
    except _rospy.RosUnavailable as e:
        raise UsageError(str(e)) from None


def run_plan(args) -> int:
    from pbjax import planners
    from pbjax.ros.navigation import UNKNOWN_MODES

    _positive(args, ("max_linear", "max_angular", "lookahead", "goal_tolerance", "rate", "stuck_timeout"))
    check_number(args.replan_interval, "--replan-interval", lo=0.0)
    check_number(args.inflation_radius, "--inflation-radius", lo=0.0)
    check_int(args.seed, "--seed", lo=0)
    check_int(args.plan_attempts, "--plan-attempts", lo=0)
    if args.unknown not in UNKNOWN_MODES:
        raise UsageError(f"--unknown: expected one of {', '.join(UNKNOWN_MODES)}, got {args.unknown!r}")
    if args.planner not in planners.names():
        try:
            planners.info(args.planner)
        except KeyError as e:
            raise UsageError(f"--planner: {e.args[0]}") from None
    args.planner_options = dict(args.planner_option)
    _ros_or_exit()
    from pbjax.ros import planner_node

    return planner_node.run(args)


def run_sim(args) -> int:
    _positive(args, ("robot_radius", "laser_range", "max_linear", "max_angular", "rate", "scan_rate", "map_rate", "cmd_timeout"))
    check_int(args.laser_beams, "--laser-beams", lo=1)
    if not Path(args.map).is_file():
        raise UsageError(f"--map: {args.map!r}: no such file")
    if args.start is None:
        raise UsageError("--start: give the robot's start X,Y[,YAW] in the map frame (metres, radians)")
    if args.trace:
        parent = Path(args.trace).resolve().parent
        if not parent.is_dir():
            raise UsageError(f"--trace: folder {str(parent)!r} does not exist")
    _ros_or_exit()
    from pbjax.ros import sim

    return sim.run(args)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Adds the ``ros`` subcommand (``plan`` and ``sim``) to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("ros", help="ROS 1 nodes: a planner node and a robot simulator",
                              description="ROS 1 nodes (need rospy and a running rosmaster; see README 'ROS').")
    sub = p.add_subparsers(dest="ros_command", metavar="NODE")
    sub.required = True

    pl = sub.add_parser(
        "plan", help="plan with a pbjax planner on /map and drive the robot (/cmd_vel)",
        description=("Subscribe to /map, /odom and /move_base_simple/goal; plan with a registered pbjax planner; publish "
                     "/plan, /cmd_vel (pure pursuit) and /pbjax/status. Replans on new maps and when the path is blocked; "
                     "the private parameters ~planner, ~planner_options, ~unknown, ~inflation_radius, ~max_linear, "
                     "~max_angular, ~lookahead, ~goal_tolerance are read again at every goal."))
    pl.add_argument("--planner", default="astar", help="a registered planner (see `pbjax planners`; default astar)")
    pl.add_argument("--planner-option", action="append", type=_kv, default=[], metavar="KEY=VALUE",
                    help="an option for pbjax.planners.make (repeatable; bool, int, float, JSON or text)")
    pl.add_argument("--unknown", default="blocked",
                    help="unknown cells (-1): blocked (default), free (optimistic exploration) or cautious (blocked while "
                         "a path through known cells exists)")
    pl.add_argument("--inflation-radius", type=float, default=0.3, help="clearance kept from blocked cells, m (default 0.3)")
    pl.add_argument("--max-linear", type=float, default=0.8, help="linear speed limit, m/s (default 0.8)")
    pl.add_argument("--max-angular", type=float, default=2.0, help="angular speed limit, rad/s (default 2.0)")
    pl.add_argument("--lookahead", type=float, default=0.4, help="pure-pursuit lookahead, m (default 0.4)")
    pl.add_argument("--goal-tolerance", type=float, default=0.15, help="goal reached within this distance, m (default 0.15)")
    pl.add_argument("--rate", type=float, default=20.0, help="control rate, Hz (default 20)")
    pl.add_argument("--replan-interval", type=float, default=1.0,
                    help="replan on a new map at most this often, s (a map that blocks the path replans at once; default 1)")
    pl.add_argument("--plan-attempts", type=int, default=0,
                    help="failed plans before a goal is unreachable (0 = 1 for grid planners, 3 for the others)")
    pl.add_argument("--stuck-timeout", type=float, default=5.0, help="replan when the robot has not moved for this long, s")
    pl.add_argument("--seed", type=int, default=0, help="seed of the planners' keys (default 0)")
    pl.add_argument("--frame", default="map", help="the map frame id (default map)")
    pl.add_argument("--node-name", default="pbjax_planner", help="ROS node name (default pbjax_planner)")
    pl.set_defaults(func=run_plan)

    s = sub.add_parser(
        "sim", help="simulate a unicycle robot on a map_server map",
        description=("Integrate /cmd_vel on the map's ground truth (unknown cells count as blocked), refuse motions into "
                     "obstacles (reported on /sim/collision), publish /odom (pose in the map frame, no tf), /scan and "
                     "/map (the map latched once, or with --explore the map the laser has seen, unknown = -1)."))
    s.add_argument("--map", required=True, help="ROS map_server YAML file")
    s.add_argument("--start", type=_pose, default=None, help="start pose X,Y[,YAW] in the map frame (m, rad); required")
    s.add_argument("--explore", action="store_true", help="publish only what the laser has seen as /map")
    s.add_argument("--robot-radius", type=float, default=0.1, help="robot disk radius, m (default 0.1)")
    s.add_argument("--laser-range", type=float, default=8.0, help="laser range, m (default 8)")
    s.add_argument("--laser-beams", type=int, default=360, help="beams over 360 degrees (default 360)")
    s.add_argument("--max-linear", type=float, default=2.0, help="the robot's linear speed limit, m/s (default 2)")
    s.add_argument("--max-angular", type=float, default=4.0, help="the robot's angular speed limit, rad/s (default 4)")
    s.add_argument("--rate", type=float, default=50.0, help="simulation and /odom rate, Hz (default 50)")
    s.add_argument("--scan-rate", type=float, default=10.0, help="/scan rate, Hz (default 10)")
    s.add_argument("--map-rate", type=float, default=2.0, help="/map rate with --explore, Hz (default 2)")
    s.add_argument("--cmd-timeout", type=float, default=0.5, help="stop when /cmd_vel is older than this, s (default 0.5)")
    s.add_argument("--trace", default=None, help="write the robot's poses to this CSV file (t,x,y,yaw,v,w,collision)")
    s.add_argument("--frame", default="map", help="the map frame id (default map)")
    s.add_argument("--node-name", default="pbjax_sim", help="ROS node name (default pbjax_sim)")
    s.set_defaults(func=run_sim)
    return p
