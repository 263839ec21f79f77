"""A unicycle robot simulator on a ground-truth occupancy grid, and its ROS node.

:class:`Simulator` (numpy only) integrates velocity commands exactly (arcs), refuses any motion
that would bring the robot's disk into a blocked cell (and says so), casts a planar laser
against the ground truth, and in exploration mode builds the map the laser has seen: every
cell starts unknown (-1), cells a beam passes through become free (0), the cell a beam stops
in occupied (100).

:func:`run` is ``pbjax ros sim``: it publishes ``/odom`` (``nav_msgs/Odometry`` in the map
frame: the true pose, no tf), ``/scan`` (``sensor_msgs/LaserScan``), ``/map`` (the ground truth
latched once, or the explored map at ``map_rate``) and ``/sim/collision``
(``std_msgs/String``, one message per refused motion); it reads ``/cmd_vel``
(``geometry_msgs/Twist``) and stops when commands are older than ``cmd_timeout``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from pbjax.ros.grid import Grid

__all__ = ["Simulator", "StepResult", "run"]


@dataclass(frozen=True)
class StepResult:
    """The outcome of :meth:`Simulator.step`: the new pose and whether a motion was refused."""

    pose: tuple
    collided: bool


class Simulator:
    """A disk robot on ``grid`` (ground truth: :meth:`Grid.occupancy` with unknown blocked).

    Args:
      grid: the ground-truth map.
      pose: start ``(x, y, yaw)`` in the map frame; the disk must be clear there.
      robot_radius: disk radius (m).
      laser_range: maximum laser range (m).
      laser_beams: number of beams over 360 degrees.
      max_linear, max_angular: the robot's own limits; commands beyond them are clipped.
    """

    def __init__(self, grid: Grid, pose, *, robot_radius: float = 0.1, laser_range: float = 8.0,
                 laser_beams: int = 360, max_linear: float = 2.0, max_angular: float = 4.0):
        for name, v in (("robot_radius", robot_radius), ("laser_range", laser_range),
                        ("max_linear", max_linear), ("max_angular", max_angular)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive finite number, got {v!r}")
        if isinstance(laser_beams, bool) or not isinstance(laser_beams, int) or laser_beams < 1:
            raise ValueError(f"laser_beams: expected a positive int, got {laser_beams!r}")
        self.grid = grid
        self.blocked = grid.occupancy("blocked")
        self.radius = float(robot_radius)
        self.laser_range = float(laser_range)
        self.laser_beams = int(laser_beams)
        self.max_linear = float(max_linear)
        self.max_angular = float(max_angular)
        x, y, yaw = (float(v) for v in pose)
        if self.collides(x, y):
            raise ValueError(f"start pose: the robot (radius {self.radius} m) at ({x}, {y}) overlaps a blocked "
                             f"or unknown cell of the map")
        self.pose = (x, y, yaw)
        self.known = np.full(grid.shape, -1, np.int16)
        self.collisions = 0
        self._mark_footprint()

    # ------------------------------------------------------------------ geometry
    def _is_blocked(self, rows, cols) -> np.ndarray:
        h, w = self.blocked.shape
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        out = np.ones(np.shape(rows), bool)
        out[inside] = self.blocked[rows[inside], cols[inside]]
        return out

    def collides(self, x: float, y: float) -> bool:
        """Whether the disk at ``(x, y)`` overlaps a blocked cell (outside the map is blocked)."""
        rc = self.grid.world_to_cell_float(np.array([x, y]))
        rr = self.radius / self.grid.resolution
        rows = np.arange(math.floor(rc[0] - rr + 0.5), math.floor(rc[0] + rr + 0.5) + 1)
        cols = np.arange(math.floor(rc[1] - rr + 0.5), math.floor(rc[1] + rr + 0.5) + 1)
        dr = np.clip(rc[0], rows - 0.5, rows + 0.5) - rc[0]
        dc = np.clip(rc[1], cols - 0.5, cols + 0.5) - rc[1]
        near = (dr[:, None] ** 2 + dc[None, :] ** 2) < rr * rr
        R, C = np.meshgrid(rows, cols, indexing="ij")
        return bool(np.any(near & self._is_blocked(R, C)))

    # ------------------------------------------------------------------ motion
    def step(self, linear: float, angular: float, dt: float, *, substep: float = 0.01) -> StepResult:
        """Integrates ``(linear, angular)`` (clipped to the limits) for ``dt`` seconds.

        The motion is cut into sub-steps of at most ``substep`` seconds; the first sub-step
        whose end pose overlaps a blocked cell is refused and the robot stays where it was.
        """
        v = float(np.clip(linear, -self.max_linear, self.max_linear))
        w = float(np.clip(angular, -self.max_angular, self.max_angular))
        n = max(1, math.ceil(dt / substep))
        h = dt / n
        x, y, yaw = self.pose
        for _ in range(n):
            if abs(w) > 1e-9:
                nyaw = yaw + w * h
                nx = x + v / w * (math.sin(nyaw) - math.sin(yaw))
                ny = y - v / w * (math.cos(nyaw) - math.cos(yaw))
            else:
                nyaw, nx, ny = yaw, x + v * h * math.cos(yaw), y + v * h * math.sin(yaw)
            if (nx, ny) != (x, y) and self.collides(nx, ny):
                self.pose = (x, y, _wrap(yaw))
                self.collisions += 1
                return StepResult(self.pose, True)
            x, y, yaw = nx, ny, nyaw
        self.pose = (x, y, _wrap(yaw))
        return StepResult(self.pose, False)

    # ------------------------------------------------------------------ sensing
    def beam_angles(self) -> np.ndarray:
        """Beam angles relative to the heading: ``-pi + i * 2 pi / N``."""
        return -math.pi + np.arange(self.laser_beams) * (2.0 * math.pi / self.laser_beams)

    def scan(self, *, update_map: bool = True) -> np.ndarray:
        """Laser ranges (m) of every beam from the current pose; ``inf`` past ``laser_range``.

        A beam is marched in steps of a quarter cell; it stops at the first sample in a
        blocked cell. With ``update_map`` the cells sampled before that become free in
        :attr:`known` and the stopping cell occupied.
        """
        x, y, yaw = self.pose
        step = self.grid.resolution / 4.0
        t = np.arange(1, int(math.ceil(self.laser_range / step)) + 1) * step  # [T]
        ang = yaw + self.beam_angles()  # [N]
        px = x + np.cos(ang)[:, None] * t[None, :]
        py = y + np.sin(ang)[:, None] * t[None, :]
        rc = self.grid.world_to_cell_float(np.stack([px, py], axis=-1))
        cells = np.floor(rc + 0.5).astype(np.int64)  # [N, T, 2]
        hit = self._is_blocked(cells[..., 0], cells[..., 1])
        any_hit = hit.any(axis=1)
        first = np.where(any_hit, hit.argmax(axis=1), t.size)
        ranges = np.where(any_hit, t[np.minimum(first, t.size - 1)], np.inf)
        if update_map:
            h, w = self.known.shape
            seen = np.arange(t.size)[None, :] < first[:, None]
            fr = cells[seen]
            self.known[fr[:, 0], fr[:, 1]] = 0
            hc = cells[np.arange(self.laser_beams)[any_hit], first[any_hit]]
            ok = (hc[:, 0] >= 0) & (hc[:, 0] < h) & (hc[:, 1] >= 0) & (hc[:, 1] < w)
            self.known[hc[ok, 0], hc[ok, 1]] = 100
            self._mark_footprint()
        return ranges

    def _mark_footprint(self) -> None:
        """The cells under the robot are seen free (the robot stands on them)."""
        rc = np.floor(self.grid.world_to_cell_float(np.array(self.pose[:2])) + 0.5).astype(np.int64)
        r, c = int(rc[0]), int(rc[1])
        if self.grid.inside((r, c)) and not self.blocked[r, c]:
            self.known[r, c] = 0


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ---------------------------------------------------------------------- the ROS node
def run(args) -> int:
    """Runs the simulator node until ROS shuts down (``pbjax ros sim``; see :mod:`pbjax.ros.cli`)."""
    from pbjax.maps.io.ros import load_ros
    from pbjax.ros import _rospy
    from pbjax.ros.grid import grid_to_fields, quaternion_from_yaw

    occ, meta = load_ros(args.map)
    grid = Grid(values=meta["values"], resolution=meta["resolution"], origin=meta["origin"], frame_id=args.frame)
    sim = Simulator(grid, args.start, robot_radius=args.robot_radius, laser_range=args.laser_range,
                    laser_beams=args.laser_beams, max_linear=args.max_linear, max_angular=args.max_angular)
    ros = _rospy.load()
    rospy = ros.rospy
    Grid_msg = ros.nav_msgs.OccupancyGrid  # plain: genpy's numpy_msg serialiser calls tostring(), gone in numpy 2
    rospy.init_node(args.node_name, anonymous=False, disable_signals=False)
    map_pub = rospy.Publisher("/map", Grid_msg, queue_size=1, latch=True)
    odom_pub = rospy.Publisher("/odom", ros.nav_msgs.Odometry, queue_size=5)
    scan_pub = rospy.Publisher("/scan", ros.sensor_msgs.LaserScan, queue_size=2)
    col_pub = rospy.Publisher("/sim/collision", ros.std_msgs.String, queue_size=10)
    cmd = {"v": 0.0, "w": 0.0, "t": -math.inf}

    def on_cmd(msg):
        cmd.update(v=float(msg.linear.x), w=float(msg.angular.z), t=time.monotonic())

    rospy.Subscriber("/cmd_vel", ros.geometry_msgs.Twist, on_cmd, queue_size=1)

    def grid_msg(values):
        f = grid_to_fields(values, grid.resolution, grid.origin)
        m = Grid_msg()
        m.header.stamp = rospy.Time.now()
        m.header.frame_id = args.frame
        m.info.map_load_time = m.header.stamp
        m.info.resolution = f["resolution"]
        m.info.width, m.info.height = f["width"], f["height"]
        m.info.origin.position.x, m.info.origin.position.y, m.info.origin.position.z = f["position"]
        o = m.info.origin.orientation
        o.x, o.y, o.z, o.w = f["orientation"]
        m.data = f["data"].tolist()
        return m

    trace = open(args.trace, "w", buffering=1 << 16) if args.trace else None
    if trace:
        trace.write("t,x,y,yaw,v,w,collision\n")

    def close_trace():
        if trace and not trace.closed:
            trace.flush()
            trace.close()

    rospy.on_shutdown(close_trace)
    if not args.explore:
        map_pub.publish(grid_msg(grid.values))
    rospy.loginfo(f"pbjax sim: map {args.map} ({grid.shape[0]} x {grid.shape[1]} cells of {grid.resolution} m), "
                  f"robot at {sim.pose}, {'exploration (map from the laser)' if args.explore else 'known map'}")
    rate = rospy.Rate(args.rate)
    t0 = last = time.monotonic()
    next_scan = next_map = next_flush = t0
    in_contact = False
    angles = sim.beam_angles()
    while not rospy.is_shutdown():
        now = time.monotonic()
        dt = min(now - last, 0.1)
        last = now
        fresh = now - cmd["t"] <= args.cmd_timeout
        v, w = (cmd["v"], cmd["w"]) if fresh else (0.0, 0.0)
        res = sim.step(v, w, dt)
        if res.collided and not in_contact:
            text = f"collision: refused to drive into an obstacle at x={res.pose[0]:.3f} y={res.pose[1]:.3f}"
            rospy.logwarn(f"pbjax sim: {text}")
            col_pub.publish(ros.std_msgs.String(data=text))
        in_contact = res.collided
        x, y, yaw = sim.pose
        stamp = rospy.Time.now()
        od = ros.nav_msgs.Odometry()
        od.header.stamp = stamp
        od.header.frame_id = args.frame
        od.child_frame_id = "base_link"
        od.pose.pose.position.x, od.pose.pose.position.y = x, y
        q = od.pose.pose.orientation
        q.x, q.y, q.z, q.w = quaternion_from_yaw(yaw)
        if not res.collided:
            od.twist.twist.linear.x, od.twist.twist.angular.z = v, w
        odom_pub.publish(od)
        if trace:
            trace.write(f"{now - t0:.4f},{x:.5f},{y:.5f},{yaw:.5f},{v:.4f},{w:.4f},{int(res.collided)}\n")
            if now >= next_flush:
                trace.flush()
                next_flush = now + 0.5
        if now >= next_scan:
            ranges = sim.scan(update_map=args.explore)
            sc = ros.sensor_msgs.LaserScan()
            sc.header.stamp = stamp
            sc.header.frame_id = "base_link"
            sc.angle_min, sc.angle_max = float(angles[0]), float(angles[-1])
            sc.angle_increment = float(angles[1] - angles[0]) if angles.size > 1 else 0.0
            sc.scan_time = 1.0 / args.scan_rate
            sc.range_min, sc.range_max = 0.0, float(sim.laser_range)
            sc.ranges = ranges.astype(np.float32).tolist()
            scan_pub.publish(sc)
            next_scan = now + 1.0 / args.scan_rate
        if args.explore and now >= next_map:
            map_pub.publish(grid_msg(sim.known))
            next_map = now + 1.0 / args.map_rate
        try:
            rate.sleep()
        except rospy.ROSInterruptException:
            break
    close_trace()
    rospy.loginfo(f"pbjax sim: stopped; {sim.collisions} refused motion(s)")
    return 0
