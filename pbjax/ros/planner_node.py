"""``pbjax ros plan``: a ROS 1 node that drives a robot to goals with any pbjax planner.

Subscribes to ``/map`` (``nav_msgs/OccupancyGrid``), ``/odom`` (``nav_msgs/Odometry``, the
pose in the map frame) and ``/move_base_simple/goal`` (``geometry_msgs/PoseStamped``);
publishes ``nav_msgs/Path`` on ``/plan``, ``geometry_msgs/Twist`` on ``/cmd_vel`` (a
:class:`~pbjax.ros.follower.PurePursuit` follower) and ``std_msgs/String`` on ``/pbjax/status``
(latched; the same lines go to the log):

- ``map accepted: H x W cells ...`` / ``map rejected: <reason>`` (a malformed grid is logged as
  an error and ignored; the node keeps the last good map and keeps running),
- ``planning ...``, ``following: N poses, L m ...``, ``replanning: <why>``,
- ``reached: ...``, ``unreachable: <reason>``, ``aborted: <reason>``.

Planning (:class:`~pbjax.ros.navigation.Navigator`) runs when a goal arrives, again when a new
map arrives (at most every ``replan_interval`` seconds) and at once when a new map blocks the
rest of the path. A failure that proves the goal unreachable (a grid planner found nothing,
the goal lies outside the map or in an occupied cell) ends the goal; other failures (a
sampling planner's budget ran out) are retried up to ``plan_attempts`` times. A robot that
does not move for ``stuck_timeout`` seconds is replanned from where it stands, three times at
most. The private parameters (``~planner``, ``~planner_options``, ``~unknown``,
``~inflation_radius``, ``~max_linear``, ``~max_angular``, ``~lookahead``, ``~goal_tolerance``)
start at the command-line values and are read again at every new goal.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from pbjax.ros.follower import densify

__all__ = ["run", "PARAMS"]

#: Private parameters read at every goal, with the command-line attribute that sets their start value.
PARAMS = {
    "planner": "planner",
    "planner_options": "planner_options",
    "unknown": "unknown",
    "inflation_radius": "inflation_radius",
    "max_linear": "max_linear",
    "max_angular": "max_angular",
    "lookahead": "lookahead",
    "goal_tolerance": "goal_tolerance",
}

STATUS_TOPIC = "/pbjax/status"


class _Node:
    def __init__(self, args, ros):
        from rospy.numpy_msg import numpy_msg

        from pbjax.ros.follower import PurePursuit
        from pbjax.ros.navigation import Navigator

        self.args = args
        self.ros = ros
        rospy = ros.rospy
        self.rospy = rospy
        self._Navigator = Navigator
        self._PurePursuit = PurePursuit
        self.lock = threading.Lock()
        self.pending_grid = None
        self.pending_goal = None
        self.pose = None
        self.grid = None
        self.goal = None
        self.nav = None
        self.nav_key = None
        self.follower = None
        self.outcome = None
        self.track = None
        self.index = 0
        self.attempts = 0
        self.need_plan = False
        self.last_plan = -math.inf
        self.stuck_since = None
        self.stuck_ref = None
        self.stuck_replans = 0
        self.moving = False
        self.closed = False
        for name, attr in PARAMS.items():
            if not rospy.has_param("~" + name):
                rospy.set_param("~" + name, getattr(args, attr))
        self.cmd_pub = rospy.Publisher("/cmd_vel", ros.geometry_msgs.Twist, queue_size=1)
        self.path_pub = rospy.Publisher("/plan", ros.nav_msgs.Path, queue_size=1, latch=True)
        self.status_pub = rospy.Publisher(STATUS_TOPIC, ros.std_msgs.String, queue_size=10, latch=True)
        self._configure()  # builds the planner now: bad options fail at start, not at the first goal
        rospy.Subscriber("/map", numpy_msg(ros.nav_msgs.OccupancyGrid), self.on_map, queue_size=1, buff_size=1 << 24)
        rospy.Subscriber("/odom", ros.nav_msgs.Odometry, self.on_odom, queue_size=1)
        rospy.Subscriber("/move_base_simple/goal", ros.geometry_msgs.PoseStamped, self.on_goal, queue_size=1)

    # ------------------------------------------------------------------ callbacks (ROS threads)
    def on_map(self, msg):
        from pbjax.ros.grid import GridError, grid_from_msg

        try:
            grid = grid_from_msg(msg)
        except GridError as e:
            self.status(f"map rejected: {e}", level="error")
            return
        with self.lock:
            self.pending_grid = grid

    def on_odom(self, msg):
        from pbjax.ros.grid import yaw_from_quaternion

        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        pose = (p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w))
        if all(math.isfinite(v) for v in pose):
            with self.lock:
                self.pose = pose

    def on_goal(self, msg):
        p = msg.pose.position
        if not (math.isfinite(p.x) and math.isfinite(p.y)):
            self.status(f"goal rejected: non-finite position ({p.x}, {p.y})", level="error")
            return
        frame = msg.header.frame_id
        if frame and frame != self.args.frame:
            self.rospy.logwarn(f"pbjax planner: goal in frame {frame!r}, taken as {self.args.frame!r} (no tf here)")
        with self.lock:
            self.pending_goal = (float(p.x), float(p.y))

    # ------------------------------------------------------------------ helpers
    def status(self, text: str, level: str = "info"):
        {"info": self.rospy.loginfo, "warn": self.rospy.logwarn, "error": self.rospy.logerr}[level](f"pbjax planner: {text}")
        self.status_pub.publish(self.ros.std_msgs.String(data=text))

    def stop(self):
        self.cmd_pub.publish(self.ros.geometry_msgs.Twist())
        self.moving = False

    def _param(self, name):
        return self.rospy.get_param("~" + name, getattr(self.args, PARAMS[name]))

    def _configure(self):
        """(Re)builds the planner and follower from the private parameters."""
        opts = self._param("planner_options") or {}
        if not isinstance(opts, dict):
            raise ValueError(f"~planner_options: expected a dict, got {opts!r}")
        key = (self._param("planner"), tuple(sorted(opts.items())), self._param("unknown"), float(self._param("inflation_radius")))
        if key != self.nav_key:
            if self.nav is not None:
                self.nav.close()
            self.nav = self._Navigator(key[0], dict(opts), inflation_radius=key[3], unknown=key[2], seed=self.args.seed)
            self.nav_key = key
        self.follower = self._PurePursuit(lookahead=float(self._param("lookahead")), max_linear=float(self._param("max_linear")),
                                          max_angular=float(self._param("max_angular")),
                                          goal_tolerance=float(self._param("goal_tolerance")))

    def publish_path(self, xy):
        Path, PoseStamped = self.ros.nav_msgs.Path, self.ros.geometry_msgs.PoseStamped
        from pbjax.ros.grid import quaternion_from_yaw

        msg = Path()
        msg.header.stamp = self.rospy.Time.now()
        msg.header.frame_id = self.args.frame
        for i, (x, y) in enumerate(xy):
            j = min(i + 1, len(xy) - 1)
            k = j - 1 if j > 0 else 0
            yaw = math.atan2(xy[j][1] - xy[k][1], xy[j][0] - xy[k][0]) if len(xy) > 1 else 0.0
            ps = PoseStamped()
            ps.header = msg.header
            ps.pose.position.x, ps.pose.position.y = float(x), float(y)
            q = ps.pose.orientation
            q.x, q.y, q.z, q.w = quaternion_from_yaw(yaw)
            msg.poses.append(ps)
        self.path_pub.publish(msg)

    def _source_index(self) -> int:
        """The waypoint of the planned path the follower's (densified) index lies on."""
        arc = lambda p: np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        return int(np.searchsorted(arc(self.outcome.path_xy), arc(self.track)[self.index] + 1e-9, side="right")) - 1

    def end_goal(self, text, level="info"):
        self.stop()
        self.status(text, level)
        self.goal = None
        self.outcome = None

    # ------------------------------------------------------------------ planning
    def do_plan(self, why: str):
        self.last_plan = time.monotonic()
        self.status(f"planning ({why}) with {self.nav.name} from ({self.pose[0]:.2f}, {self.pose[1]:.2f}) "
                    f"to ({self.goal[0]:.2f}, {self.goal[1]:.2f})")
        out = self.nav.plan(self.grid, self.pose[:2], self.goal)
        self.need_plan = False
        if out.ok:
            self.outcome, self.index, self.attempts = out, 0, 0
            self.track = densify(out.path_xy, self.follower.lookahead / 4.0)
            self.stuck_since, self.stuck_ref = time.monotonic(), self.pose
            self.publish_path(out.path_xy)
            self.status(f"following: {out.path_xy.shape[0]} poses, {out.length:.2f} m, planned in {out.seconds * 1e3:.1f} ms"
                        + (" through unknown cells" if out.unknown == "free" and self.nav.unknown != "free" else ""))
            return
        self.attempts += 1
        self.outcome = None
        self.stop()
        limit = self.args.plan_attempts if self.args.plan_attempts else (1 if self.nav.complete else 3)
        if out.final or self.attempts >= limit:
            self.publish_path(np.zeros((0, 2)))
            self.end_goal(f"unreachable: {out.reason}" + ("" if out.final else f" ({self.attempts} attempts)"), "warn")
        else:
            self.status(f"replanning: {out.reason} (attempt {self.attempts} of {limit})", "warn")
            self.need_plan = True

    def step(self):
        with self.lock:
            grid, self.pending_grid = self.pending_grid, None
            goal, self.pending_goal = self.pending_goal, None
            pose = self.pose
        self.pose = pose
        new_map = grid is not None
        if new_map:
            self.grid = grid
            h, w = grid.shape
            self.rospy.loginfo(f"pbjax planner: map accepted: {h} x {w} cells of {grid.resolution:g} m, "
                               f"origin ({grid.origin[0]:g}, {grid.origin[1]:g}, {grid.origin[2]:g})")
        if goal is not None:
            try:
                self._configure()
            except (ValueError, TypeError, KeyError) as e:
                msg = e.args[0] if isinstance(e, KeyError) and e.args else e
                self.end_goal(f"aborted: bad parameter: {msg}", "error")
                return
            self.goal, self.outcome, self.attempts, self.stuck_replans = goal, None, 0, 0
            self.need_plan = True
            self.status(f"goal received: ({goal[0]:.2f}, {goal[1]:.2f})")
        if self.goal is None:
            if self.moving:
                self.stop()
            return
        if self.grid is None or self.pose is None:
            return
        now = time.monotonic()
        if self.need_plan:
            self.do_plan("new goal" if self.attempts == 0 and self.outcome is None else "retry")
        elif new_map and self.outcome is not None:
            if now - self.last_plan >= self.args.replan_interval:
                self.do_plan("new map")
            elif self.nav.path_blocked(self.grid, self.outcome, self._source_index(), self.pose[:2], self.goal):
                self.stop()
                self.status("replanning: the new map blocks the path")
                self.do_plan("path blocked")
        if self.goal is None or self.outcome is None:
            return
        cmd = self.follower.command(self.pose, self.track, self.index)
        self.index = cmd.index
        if cmd.done:
            d = math.hypot(self.pose[0] - self.goal[0], self.pose[1] - self.goal[1])
            self.end_goal(f"reached: ({self.goal[0]:.2f}, {self.goal[1]:.2f}), {d:.3f} m away")
            return
        tw = self.ros.geometry_msgs.Twist()
        tw.linear.x, tw.angular.z = cmd.linear, cmd.angular
        self.cmd_pub.publish(tw)
        self.moving = True
        # stuck: no progress for stuck_timeout seconds
        moved = math.hypot(self.pose[0] - self.stuck_ref[0], self.pose[1] - self.stuck_ref[1])
        turned = abs((self.pose[2] - self.stuck_ref[2] + math.pi) % (2 * math.pi) - math.pi)
        if moved > 0.05 or turned > 0.3:
            self.stuck_since, self.stuck_ref = now, self.pose
        elif now - self.stuck_since > self.args.stuck_timeout:
            self.stuck_replans += 1
            if self.stuck_replans > 3:
                self.end_goal(f"aborted: the robot has not moved for {self.args.stuck_timeout:g} s, {self.stuck_replans - 1} replans", "error")
                return
            self.stop()
            self.status(f"replanning: the robot has not moved for {self.args.stuck_timeout:g} s")
            self.do_plan("stuck")

    def close(self):
        if self.closed:
            return
        self.closed = True
        try:
            self.stop()
        except Exception:  # the publisher may be gone at shutdown
            pass
        if self.nav is not None:
            self.nav.close()


def run(args) -> int:
    """Runs the planner node until ROS shuts down (``pbjax ros plan``; see :mod:`pbjax.ros.cli`)."""
    from pbjax.ros import _rospy

    ros = _rospy.load()
    rospy = ros.rospy
    rospy.init_node(args.node_name, anonymous=False)
    node = _Node(args, ros)
    rospy.on_shutdown(node.close)
    opts = {k: v for k, v in node.nav.options.items() if k != "executor"}
    rospy.loginfo(f"pbjax planner: ready: planner {node.nav.name} {opts or ''}, unknown cells {node.nav.unknown}, "
                  f"inflation {node.nav.inflation_radius:g} m; waiting for /map, /odom and /move_base_simple/goal")
    rate = rospy.Rate(args.rate)
    try:
        while not rospy.is_shutdown():
            node.step()
            try:
                rate.sleep()
            except rospy.ROSInterruptException:
                break
    finally:
        node.close()
    return 0
