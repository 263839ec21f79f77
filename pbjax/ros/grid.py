"""ROS ``nav_msgs/OccupancyGrid`` contents as numpy arrays, without ROS.

An OccupancyGrid holds ``data`` row-major from the cell at ``info.origin`` (the lower-left corner
of the map, world ``y`` growing with the row index). The map_server loader
(:mod:`pbjax.maps.io.ros`) keeps image layout instead: row 0 is the top row, the largest world
``y``. :class:`Grid` holds the values in the loader's layout, so the loader's conversions apply
unchanged: :func:`pbjax.maps.io.ros.ros_occupancy` (the thresholds: ``>= 100`` blocked, ``0``
free, the rest by the ``unknown`` rule) and :func:`~pbjax.maps.io.ros.ros_cell_to_world` /
:func:`~pbjax.maps.io.ros.ros_world_to_cell` (the origin pose ``(x, y, yaw)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pbjax.maps.io.ros import ros_cell_to_world, ros_occupancy, ros_world_to_cell

__all__ = [
    "GridError",
    "Grid",
    "grid_from_fields",
    "grid_from_msg",
    "grid_to_fields",
    "yaw_from_quaternion",
    "quaternion_from_yaw",
    "MAX_GRID_CELLS",
]

#: Largest grid a node accepts (cells); a bigger message is rejected before it is copied.
MAX_GRID_CELLS = 1 << 26


class GridError(ValueError):
    """A malformed OccupancyGrid (the message names the field)."""


@dataclass(frozen=True)
class Grid:
    """An occupancy grid in the map_server loader's layout.

    Attributes:
      values: ``int16[H, W]`` OccupancyGrid values (-1 unknown, 0..100), row 0 = largest world y.
      resolution: metres per cell.
      origin: ``(x, y, yaw)`` of the lower-left corner of the map in the world frame.
      frame_id: the message's frame.
    """

    values: np.ndarray
    resolution: float
    origin: tuple
    frame_id: str = "map"

    @property
    def shape(self) -> tuple:
        return tuple(self.values.shape)

    @property
    def meta(self) -> dict:
        """The loader's ``meta`` keys that its coordinate functions read."""
        return {"values": self.values, "resolution": self.resolution, "origin": self.origin}

    def occupancy(self, unknown: str = "blocked") -> np.ndarray:
        """``bool[H, W]`` blocked cells by the map_server loader's rule (:func:`ros_occupancy`)."""
        return ros_occupancy(self.values, unknown=unknown)

    def cell_to_world(self, cells) -> np.ndarray:
        """``(row, col)`` cell coordinates ``[..., 2]`` (float allowed) -> world ``(x, y)``."""
        return ros_cell_to_world(self.meta, cells)

    def world_to_cell(self, xy) -> np.ndarray:
        """World ``(x, y)`` ``[..., 2]`` -> the containing cell ``(row, col)`` (``int32``)."""
        return ros_world_to_cell(self.meta, xy)

    def world_to_cell_float(self, xy) -> np.ndarray:
        """World ``(x, y)`` -> continuous cell coordinates (cell centres at integers)."""
        xy = np.asarray(xy, np.float64)
        ox, oy, yaw = self.origin
        dx, dy = xy[..., 0] - ox, xy[..., 1] - oy
        c, s = math.cos(yaw), math.sin(yaw)
        mx, my = c * dx + s * dy, -s * dx + c * dy
        col = mx / self.resolution - 0.5
        row = self.values.shape[0] - my / self.resolution - 0.5
        return np.stack([row, col], axis=-1)

    def inside(self, cell) -> bool:
        r, c = (int(v) for v in cell)
        return 0 <= r < self.values.shape[0] and 0 <= c < self.values.shape[1]


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Rotation about z (radians) of a quaternion (the yaw of a planar pose)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw: float) -> tuple:
    """``(x, y, z, w)`` of a rotation by ``yaw`` about z."""
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def grid_from_fields(width, height, resolution, origin_position, origin_orientation, data, *,
                     frame_id: str = "map") -> Grid:
    """Checks and converts the fields of an OccupancyGrid.

    Args:
      width, height: ``info.width`` / ``info.height`` (cells).
      resolution: ``info.resolution`` (m/cell), finite and > 0.
      origin_position: ``(x, y, z)`` of ``info.origin.position``.
      origin_orientation: ``(x, y, z, w)`` of ``info.origin.orientation`` (a rotation about z).
      data: ``width * height`` values in -1..100, row-major from the origin cell.

    Returns:
      A :class:`Grid` in the loader's layout (rows flipped).

    Raises:
      GridError: naming the bad field (zero or oversized dimensions, a resolution that is not a
        positive finite number, a non-finite or non-planar origin, a data length that is not
        ``width * height``, values outside -1..100).
    """
    for name, v in (("info.width", width), ("info.height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            raise GridError(f"{name}: expected a positive cell count, got {v!r}")
    width, height = int(width), int(height)
    if width * height > MAX_GRID_CELLS:
        raise GridError(f"info.width x info.height: {width} x {height} cells is more than the {MAX_GRID_CELLS} accepted")
    try:
        res = float(resolution)
    except (TypeError, ValueError):
        raise GridError(f"info.resolution: expected metres per cell, got {resolution!r}") from None
    if not (math.isfinite(res) and res > 0.0):
        raise GridError(f"info.resolution: expected a positive finite number of metres per cell, got {resolution!r}")
    pos = [float(v) for v in origin_position]
    quat = [float(v) for v in origin_orientation]
    if not all(math.isfinite(v) for v in pos + quat):
        raise GridError(f"info.origin: non-finite pose {pos} {quat}")
    norm = math.sqrt(sum(q * q for q in quat))
    if norm < 1e-6:
        quat, norm = [0.0, 0.0, 0.0, 1.0], 1.0  # an unset (all-zero) quaternion means no rotation
    qx, qy, qz, qw = (q / norm for q in quat)
    if abs(qx) > 1e-3 or abs(qy) > 1e-3:
        raise GridError(f"info.origin.orientation: {quat} is not a rotation about z (the grid must lie in the plane)")
    n = len(data)
    if n != width * height:
        raise GridError(f"data: {n} values, expected info.width x info.height = {width} x {height} = {width * height}")
    if isinstance(data, (bytes, bytearray)):  # rospy may hand int8[] over as bytes
        arr = np.frombuffer(bytes(data), dtype=np.int8)
    else:
        arr = np.asarray(data)
        if arr.dtype.kind not in "iu":
            raise GridError(f"data: expected integers, got {arr.dtype}")
    arr = arr.astype(np.int16)
    if arr.size and (arr.min() < -1 or arr.max() > 100):
        raise GridError(f"data: values must lie in -1..100, got {int(arr.min())}..{int(arr.max())}")
    values = arr.reshape(height, width)[::-1].copy()
    return Grid(values=values, resolution=res, origin=(pos[0], pos[1], yaw_from_quaternion(qx, qy, qz, qw)),
                frame_id=frame_id)


def grid_from_msg(msg) -> Grid:
    """:func:`grid_from_fields` of a ``nav_msgs/OccupancyGrid`` message."""
    info = msg.info
    p, q = info.origin.position, info.origin.orientation
    return grid_from_fields(info.width, info.height, info.resolution, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w),
                            msg.data, frame_id=msg.header.frame_id or "map")


def grid_to_fields(values, resolution: float, origin) -> dict:
    """The fields of an OccupancyGrid for ``values`` (``int[H, W]``, the loader's layout).

    Returns:
      ``{"width", "height", "resolution", "position": (x, y, 0), "orientation": (x, y, z, w),
      "data": int8[H * W]}`` (rows flipped back to the message's bottom-up order).
    """
    v = np.asarray(values)
    ox, oy, yaw = origin
    return {
        "width": int(v.shape[1]),
        "height": int(v.shape[0]),
        "resolution": float(resolution),
        "position": (float(ox), float(oy), 0.0),
        "orientation": quaternion_from_yaw(float(yaw)),
        "data": np.ascontiguousarray(v[::-1]).astype(np.int8).reshape(-1),
    }
