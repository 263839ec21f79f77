"""Shared helpers of the ROS tests: the skip rule, cropped maps and an independent trace check."""

from __future__ import annotations

import functools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

WILLOW = "ros_maps/turtlebot_apps/willow-2010-02-18-0.10.yaml"
# A 20 m x 20 m crop of the Willow Garage map (rows, cols of the full map) for the default run.
CROP = (330, 530, 240, 440)


@functools.lru_cache(maxsize=1)
def ros_skip_reason():
    """None when ROS 1 works here, else why not (with the apt-get line). Checked in a child
    process, so this test process's sys.path stays as it was."""
    code = "from pbjax.ros._rospy import why_unavailable as w; r = w(); print(r or '', end='')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    if out.returncode != 0:
        return f"cannot check for ROS: {out.stderr.strip()[-300:]}"
    return out.stdout.strip() or None


def requires_ros():
    reason = ros_skip_reason()
    return pytest.mark.skipif(reason is not None, reason=f"ROS 1 is not available: {reason}")


def write_crop(src_yaml: Path, rows: tuple, cols: tuple, out_dir: Path, name: str = "crop") -> Path:
    """Writes the ``rows`` x ``cols`` window of a map_server map as a new map_server map (PGM:
    254 free, 0 occupied, 205 unknown), placed where it lies in the original's world frame."""
    from pbjax.maps.io.ros import load_ros

    occ, meta = load_ros(src_yaml)
    v = meta["values"][rows[0]:rows[1], cols[0]:cols[1]]
    assert meta["origin"][2] == 0.0 and meta["mode"] == "trinary"
    px = np.where(v == 0, 254, np.where(v >= 100, 0, 205)).astype(np.uint8)
    out_dir.mkdir(parents=True, exist_ok=True)
    pgm = out_dir / f"{name}.pgm"
    pgm.write_bytes(b"P5\n%d %d\n255\n" % (px.shape[1], px.shape[0]) + px.tobytes())
    res = meta["resolution"]
    h = meta["values"].shape[0]
    ox = meta["origin"][0] + cols[0] * res
    oy = meta["origin"][1] + (h - rows[1]) * res
    y = out_dir / f"{name}.yaml"
    y.write_text(f"image: {pgm.name}\nresolution: {res}\norigin: [{ox}, {oy}, 0.0]\nnegate: 0\n"
                 f"occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return y


def cell_centre(meta, row, col):
    """World (x, y) of a cell centre, for an origin without rotation (written out, not the loader's)."""
    res, (ox, oy, _) = meta["resolution"], meta["origin"]
    h = meta["values"].shape[0]
    return ox + (col + 0.5) * res, oy + (h - row - 0.5) * res


def read_trace(path) -> np.ndarray:
    """The simulator's CSV trace as ``float[N, 7]`` (t, x, y, yaw, v, w, collision)."""
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def min_clearance(meta, xy) -> float:
    """The smallest distance (m) from any point of ``xy`` to a blocked cell's square (unknown
    and outside count as blocked): brute force over the cells near each point."""
    from scipy.spatial import cKDTree

    v = meta["values"]
    res = meta["resolution"]
    blocked = v != 0
    pad = np.pad(blocked, 1, constant_values=True)  # the outside ring
    rr, cc = np.nonzero(pad)
    ox, oy, _ = meta["origin"]
    h = v.shape[0]
    cx = ox + (cc - 1 + 0.5) * res
    cy = oy + (h - (rr - 1) - 0.5) * res
    tree = cKDTree(np.stack([cx, cy], axis=1))
    best = np.inf
    for x, y in np.asarray(xy)[:, :2]:
        i = np.asarray(tree.query_ball_point([x, y], r=1.0), np.int64)
        if i.size:
            dx = np.maximum(np.abs(x - cx[i]) - res / 2, 0.0)
            dy = np.maximum(np.abs(y - cy[i]) - res / 2, 0.0)
            best = min(best, float(np.hypot(dx, dy).min()))
    return best
