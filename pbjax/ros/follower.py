"""A pure-pursuit path follower for a unicycle (differential-drive) robot, without ROS.

Each call looks ``lookahead`` metres ahead along the path from the closest point the robot has
reached, steers on the arc through that point (curvature ``2 sin(alpha) / d``, Coulter 1992),
and keeps both speed limits: the linear speed is lowered until ``|v * curvature|`` fits the
angular limit and near the goal until it can stop there. With the target more than
``rotate_threshold`` off the heading it turns on the spot first, at ``turn_gain`` times the
heading error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PurePursuit", "Command", "densify", "wrap_angle"]


def wrap_angle(a: float) -> float:
    """``a`` wrapped to ``[-pi, pi)``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def densify(path, spacing: float) -> np.ndarray:
    """``path`` (``float[N, 2]``) with points inserted so that no two consecutive points are
    more than ``spacing`` apart (every original point kept, repeated points dropped)."""
    path = np.asarray(path, np.float64).reshape(-1, 2)
    if not (spacing > 0):
        raise ValueError(f"spacing: expected a positive distance, got {spacing!r}")
    if path.shape[0] < 2:
        return path.copy()
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = int(math.ceil(np.linalg.norm(b - a) / spacing))
        if n > 0:
            t = np.arange(1, n + 1)[:, None] / n
            out.append(a + t * (b - a))
    return np.concatenate(out)


@dataclass(frozen=True)
class Command:
    """One control step: ``linear`` (m/s) and ``angular`` (rad/s) velocity, the path index the
    robot has reached, and ``done`` when it is within the goal tolerance of the path's end."""

    linear: float
    angular: float
    index: int
    done: bool


@dataclass(frozen=True)
class PurePursuit:
    """Pure pursuit with speed limits.

    Attributes:
      lookahead: distance to the target point (m), > 0.
      max_linear: linear speed limit (m/s), > 0.
      max_angular: angular speed limit (rad/s), > 0.
      goal_tolerance: stop within this distance of the path's last point (m), > 0.
      rotate_threshold: turn on the spot while the target is more than this off the heading (rad).
      decel: deceleration used to slow down before the goal (m/s^2).
      turn_gain: turning on the spot, the angular speed is ``turn_gain * alpha`` (1/s), clipped.
    """

    lookahead: float = 0.4
    max_linear: float = 0.8
    max_angular: float = 2.0
    goal_tolerance: float = 0.15
    rotate_threshold: float = 0.9
    decel: float = 1.5
    turn_gain: float = 2.0

    def __post_init__(self):
        for name in ("lookahead", "max_linear", "max_angular", "goal_tolerance", "rotate_threshold", "decel", "turn_gain"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: expected a positive finite number, got {v!r}")

    def command(self, pose, path, index: int = 0) -> Command:
        """The velocity command for ``pose`` ``(x, y, yaw)`` on ``path`` (``float[N, 2]`` world
        points no more than ``lookahead / 2`` apart: see :func:`densify`), given the path index reached so far (the search for the closest point moves
        forward from it, so a path that passes near itself is followed in order)."""
        path = np.asarray(path, np.float64).reshape(-1, 2)
        if path.shape[0] == 0:
            return Command(0.0, 0.0, 0, True)
        x, y, yaw = (float(v) for v in pose)
        p = np.array([x, y])
        goal_dist = float(np.linalg.norm(path[-1] - p))
        if goal_dist <= self.goal_tolerance:
            return Command(0.0, 0.0, path.shape[0] - 1, True)
        index = int(min(max(index, 0), path.shape[0] - 1))
        # the closest point among those within reach of the last one (2 lookaheads of arc)
        seg = np.linalg.norm(np.diff(path[index:], axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        window = index + int(np.searchsorted(arc, 2.0 * self.lookahead + 1e-9, side="right"))
        d = np.linalg.norm(path[index:window + 1] - p, axis=1)
        index += int(np.argmin(d))
        # the first point at least `lookahead` away, past the closest one
        far = np.nonzero(np.linalg.norm(path[index:] - p, axis=1) >= self.lookahead)[0]
        target = path[index + int(far[0])] if far.size else path[-1]
        dx, dy = target - p
        dist = math.hypot(dx, dy)
        alpha = wrap_angle(math.atan2(dy, dx) - yaw)
        if abs(alpha) > self.rotate_threshold:
            w = float(np.clip(self.turn_gain * alpha, -self.max_angular, self.max_angular))
            return Command(0.0, w, index, False)
        curvature = 2.0 * math.sin(alpha) / max(dist, 1e-9)
        v = min(self.max_linear, math.sqrt(2.0 * self.decel * goal_dist))
        if abs(v * curvature) > self.max_angular:
            v = self.max_angular / abs(curvature)
        return Command(v, v * curvature, index, False)
