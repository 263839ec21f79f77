"""HouseExpo JSON floor plans rasterised to occupancy grids.

A plan's ``verts`` is the outer boundary polygon (metres) of the free interior. At a chosen
``resolution`` (metres per cell) a cell is free when its centre lies strictly inside the
polygon and the boundary does not pass through it; the cells the boundary passes through are
walls (one cell thick), everything outside is blocked, and a ``margin`` of blocked cells
surrounds the plan.

Grid placement: the grid is shifted by half a cell so that the bounding box's edges run
through cell centres; cell ``(row, col)`` has its centre at world
``x = x0 + (col + 0.5) * r``, ``y = y0 + (H - row - 0.5) * r`` with ``(x0, y0)`` =
``meta["origin"]`` (the lower-left corner of the grid). Row 0 is the top (largest y), as in
the ROS maps.

Plans carry no start/goal: give them explicitly (:func:`load_houseexpo_problems`) or draw them
with a key (:func:`~pbjax.maps.io.common.sample_problems_on_map`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from pbjax.maps.io.common import MAX_CELLS, MapFormatError, PadSpec, check_map_size, problems_on_map, read_bytes
from pbjax.types import Problems

__all__ = ["read_houseexpo", "rasterize_polygon", "load_houseexpo_problems"]


def _edge_cells(u0, v0, u1, v1) -> np.ndarray:
    """Cells ``(row=floor(v), col=floor(u))`` whose interior the segment passes through, plus
    its end cells (grid coordinates, one unit per cell)."""
    ts = [0.0, 1.0]
    for a, b in ((u0, u1), (v0, v1)):
        if b != a:
            lo, hi = min(a, b), max(a, b)
            ks = np.arange(math.floor(lo) + 1, math.ceil(hi), dtype=np.float64)
            ts.extend(((ks - a) / (b - a)).tolist())
    ts = np.unique(np.clip(np.asarray(ts), 0.0, 1.0))
    t = np.concatenate([(ts[:-1] + ts[1:]) / 2, [0.0, 1.0]])
    u = u0 + t * (u1 - u0)
    v = v0 + t * (v1 - v0)
    return np.stack([np.floor(v), np.floor(u)], axis=1).astype(np.int64)


def rasterize_polygon(verts, shape, origin, resolution: float) -> tuple:
    """Rasterises a closed polygon onto a grid.

    Args:
      verts: ``float[N, 2]`` polygon vertices ``(x, y)`` in metres (closed implicitly).
      shape: ``(H, W)`` of the grid.
      origin: ``(x0, y0)`` world position of the grid's lower-left corner.
      resolution: metres per cell.

    Returns:
      ``(inside, boundary)``: ``bool[H, W]`` cells whose centre is inside (even-odd rule) and
      cells the polygon's edges pass through; row 0 = top.
    """
    h, w = shape
    v = np.asarray(verts, np.float64)
    x0, y0 = origin
    # grid coordinates: u along columns, v down the rows
    gu = (v[:, 0] - x0) / resolution
    gv = h - (v[:, 1] - y0) / resolution
    e0 = np.stack([gu, gv], axis=1)
    e1 = np.roll(e0, -1, axis=0)
    # even-odd scanline fill at the row centres
    inside = np.zeros((h, w), bool)
    rows = np.arange(h) + 0.5
    cols = np.arange(w) + 0.5
    a_v, b_v = e0[:, 1][None, :], e1[:, 1][None, :]
    crosses = (a_v > rows[:, None]) != (b_v > rows[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = e0[:, 0][None, :] + (rows[:, None] - a_v) * (e1[:, 0] - e0[:, 0])[None, :] / (b_v - a_v)
    xs = np.where(crosses, xs, np.inf)
    xs.sort(axis=1)
    n_cross = crosses.sum(axis=1)
    for r in range(h):
        k = int(n_cross[r])
        if k:
            right = k - np.searchsorted(xs[r, :k], cols, side="right")  # crossings right of the centre
            inside[r] = (right % 2) == 1
    boundary = np.zeros((h, w), bool)
    for (u0, v0), (u1, v1) in zip(e0, e1):
        c = _edge_cells(u0, v0, u1, v1)
        ok = (c[:, 0] >= 0) & (c[:, 0] < h) & (c[:, 1] >= 0) & (c[:, 1] < w)
        boundary[c[ok, 0], c[ok, 1]] = True
    return inside, boundary


def read_houseexpo(path, resolution: float = 0.1, *, margin: int = 1, max_cells: int = MAX_CELLS) -> tuple:
    """Reads a HouseExpo JSON plan and rasterises it.

    Args:
      path: the ``.json`` file.
      resolution: metres per cell.
      margin: blocked cells added around the plan's bounding box.
      max_cells: refuse a plan whose grid at ``resolution`` has more cells than this
        (checked before rasterising; default :data:`~pbjax.maps.io.common.MAX_CELLS`, 2**30).

    Returns:
      ``(occupancy, meta)``: ``bool[H, W]`` (True = blocked, row 0 = top) and ``meta`` with
      ``id``, ``name`` (file stem), ``family`` (``"houseexpo"``), ``resolution``, ``origin``
      ``(x0, y0)`` (lower-left corner of the grid), ``room_num``, ``bbox``.

    Raises:
      MapFormatError: invalid JSON, missing ``verts``, fewer than 3 vertices, non-numeric or
        non-finite coordinates, a grid of more than ``max_cells`` cells.
    """
    if not resolution > 0:
        raise ValueError(f"resolution: expected metres per cell > 0, got {resolution}")
    if margin < 0:
        raise ValueError(f"margin: expected >= 0, got {margin}")
    try:
        d = json.loads(read_bytes(path).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        line = getattr(e, "lineno", None)
        raise MapFormatError(path, line, f"invalid JSON: {e}") from None
    if not isinstance(d, dict) or "verts" not in d:
        raise MapFormatError(path, None, "not a HouseExpo plan: no 'verts' key")
    try:
        verts = np.asarray(d["verts"], dtype=np.float64)
    except (TypeError, ValueError):
        raise MapFormatError(path, None, "verts: expected a list of [x, y] numbers") from None
    if verts.ndim != 2 or verts.shape[1] != 2 or verts.shape[0] < 3:
        raise MapFormatError(path, None, f"verts: expected at least 3 [x, y] vertices, got shape {list(verts.shape)}")
    if not np.isfinite(verts).all():
        raise MapFormatError(path, None, "verts: non-finite coordinate")
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    n = np.ceil((hi - lo) / resolution - 1e-9).astype(np.int64) + 1 + 2 * margin
    w, h = int(n[0]), int(n[1])
    check_map_size(path, None, (h, w), max_cells, f"plan ({hi[0] - lo[0]:g} m x {hi[1] - lo[1]:g} m at {resolution:g} m per cell)")
    origin = (float(lo[0] - (margin + 0.5) * resolution), float(lo[1] - (margin + 0.5) * resolution))
    inside, boundary = rasterize_polygon(verts, (h, w), origin, resolution)
    occ = ~(inside & ~boundary)
    meta = {
        "id": str(d.get("id", Path(path).stem)),
        "name": Path(path).stem,
        "family": "houseexpo",
        "resolution": float(resolution),
        "origin": origin,
        "room_num": d.get("room_num"),
        "bbox": d.get("bbox"),
    }
    return occ, meta


def load_houseexpo_problems(path, start, goal, *, resolution: float = 0.1, margin: int = 1,
                            pad: PadSpec = 64, max_cells: int = MAX_CELLS) -> Problems:
    """A HouseExpo plan with explicit ``(row, col)`` start/goal pairs (``[B, 2]``) as ``Problems``
    (``max_cells``: see :func:`read_houseexpo`)."""
    occ, meta = read_houseexpo(path, resolution, margin=margin, max_cells=max_cells)
    return problems_on_map(occ, start, goal, resolution=resolution, family="houseexpo",
                           map_name=meta["name"], pad=pad)
