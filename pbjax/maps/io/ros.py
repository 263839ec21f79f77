"""ROS ``map_server`` maps: a YAML file plus a PGM/PNG image.

Conversion (as ROS ``map_server`` / nav2 ``map_io``): per pixel the shade ``s = p / maxval`` (the
mean of the colour channels for RGB images; an alpha channel is not averaged), ``occ = 1 - s``
(``occ = s`` with ``negate: 1``), then by ``mode``:

* ``trinary`` (default): ``occ > occupied_thresh`` -> 100 (occupied), ``occ < free_thresh`` ->
  0 (free), else -1 (unknown).
* ``scale``: like trinary, but in-between cells get ``rint(99 * (occ - free) / (occupied -
  free))`` and fully transparent pixels (alpha 0) are unknown.
* ``raw``: the 8-bit pixel value itself, 255 -> -1 (unknown).

The resulting ``values`` (``int16[H, W]``, the ROS OccupancyGrid values) become ``occupancy``:
``v >= 100`` is blocked, ``v == 0`` is free, and everything else (unknown, and the in-between
values of ``scale``/``raw``) is blocked or free by the ``unknown=`` option.

Orientation: ``occupancy[row, col]`` keeps the image layout, row 0 = the image's top row =
the largest world y. :func:`ros_cell_to_world` / :func:`ros_world_to_cell` apply the YAML
``origin`` ``[x, y, yaw]`` (the pose of the lower-left pixel's corner).

YAML: a ROS map file is a flat list of ``key: value`` lines, parsed by the small strict parser
:func:`parse_map_yaml` here (comments, quoted strings, numbers, ``true/false`` and flat
``[a, b, c]`` lists); PyYAML is not used, so results do not depend on whether it is installed.
Images: PGM (P5 binary, P2 text, 8 or 16 bit) by the reader :func:`read_pgm` here; PNG and
other formats through Pillow (a matplotlib dependency).

ROS maps carry no start/goal: give them explicitly (:func:`load_ros_problems`) or draw them
with a key (:func:`~pbjax.maps.io.common.sample_problems_on_map`).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from pbjax.maps.io.common import MapFormatError, PadSpec, problems_on_map, read_bytes
from pbjax.types import Problems

__all__ = [
    "parse_map_yaml",
    "read_pgm",
    "read_map_image",
    "ros_values",
    "ros_occupancy",
    "load_ros",
    "load_ros_problems",
    "ros_cell_to_world",
    "ros_world_to_cell",
]

_NUM = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _scalar(path, line: int, text: str):
    t = text.strip()
    if not t:
        raise MapFormatError(path, line, "empty value")
    if t[0] in "\"'":
        if len(t) < 2 or t[-1] != t[0]:
            raise MapFormatError(path, line, f"unterminated quoted string {t!r}")
        return t[1:-1]
    if _NUM.match(t):
        return int(t) if re.match(r"^[+-]?\d+$", t) else float(t)
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    if any(c in t for c in "[]{}:,"):
        raise MapFormatError(path, line, f"unsupported value {t!r} (expected a number, string or flat list)")
    return t


def _strip_comment(s: str) -> str:
    """Drops a ``#`` comment that is not inside quotes."""
    quote = None
    for i, c in enumerate(s):
        if quote:
            if c == quote:
                quote = None
        elif c in "\"'":
            quote = c
        elif c == "#" and (i == 0 or s[i - 1] in " \t"):
            return s[:i]
    return s


def parse_map_yaml(path) -> dict:
    """Parses a ROS map YAML file (flat ``key: value`` lines) into a dict.

    Raises:
      MapFormatError: a line that is not ``key: value``, a duplicate key, an unterminated
        string or list, nested structures (naming the file and line).
    """
    try:
        text = read_bytes(path).decode("utf-8")
    except UnicodeDecodeError as e:
        raise MapFormatError(path, None, f"not UTF-8 text: {e}") from None
    out = {}
    for i, raw in enumerate(text.splitlines(), start=1):
        s = _strip_comment(raw).rstrip()
        if not s.strip() or s.strip() in ("---", "..."):
            continue
        if s[0] in " \t":
            raise MapFormatError(path, i, f"indented line (nested YAML is not a ROS map file): {raw!r}")
        key, sep, val = s.partition(":")
        key = key.strip()
        if not sep or not _KEY.match(key):
            raise MapFormatError(path, i, f"expected 'key: value', got {raw!r}")
        if key in out:
            raise MapFormatError(path, i, f"duplicate key {key!r}")
        v = val.strip()
        if v.startswith("["):
            if not v.endswith("]"):
                raise MapFormatError(path, i, f"unterminated list {v!r}")
            inner = v[1:-1].strip()
            out[key] = [_scalar(path, i, x) for x in inner.split(",")] if inner else []
        else:
            out[key] = _scalar(path, i, v)
    return out


def read_pgm(path) -> tuple:
    """Reads a PGM image (``P5`` binary or ``P2`` text; 8 or 16 bit).

    Returns:
      ``(pixels, maxval)``: ``uint8[H, W]`` or ``uint16[H, W]`` (row 0 = top) and the maximum
      grey value of the header.

    Raises:
      MapFormatError: a bad magic number or header, or fewer pixels than the header says.
    """
    data = read_bytes(path)
    if data[:2] not in (b"P5", b"P2"):
        raise MapFormatError(path, 1, f"not a PGM file (magic {data[:2]!r}, expected P5 or P2)")
    pos = 2
    header = []
    while len(header) < 3:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if pos < len(data) and data[pos : pos + 1] == b"#":
            end = data.find(b"\n", pos)
            pos = len(data) if end < 0 else end + 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace() and data[pos : pos + 1] != b"#":
            pos += 1
        tok = data[start:pos]
        if not tok:
            raise MapFormatError(path, data[:pos].count(b"\n") + 1, "truncated PGM header")
        if not tok.isdigit():
            raise MapFormatError(path, data[:pos].count(b"\n") + 1, f"bad PGM header field {tok[:20]!r}")
        header.append(int(tok))
    w, h, maxval = header
    if w <= 0 or h <= 0 or not 0 < maxval < 65536:
        raise MapFormatError(path, data[:pos].count(b"\n") + 1, f"bad PGM size/maxval {w} x {h}, {maxval}")
    n = w * h
    if data[:2] == b"P5":
        pos += 1  # exactly one whitespace byte after maxval
        dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
        need = n * dtype.itemsize
        if len(data) - pos < need:
            raise MapFormatError(path, None, f"truncated PGM: {len(data) - pos} data bytes, expected {need} for {w} x {h}")
        px = np.frombuffer(data, dtype=dtype, count=n, offset=pos)
    else:
        toks = data[pos:].split()
        if len(toks) < n:
            raise MapFormatError(path, None, f"truncated PGM: {len(toks)} pixel values, expected {n} for {w} x {h}")
        try:
            px = np.asarray([int(t) for t in toks[:n]], dtype=np.int64)
        except ValueError:
            raise MapFormatError(path, None, "non-integer pixel value in a P2 PGM") from None
    if px.max(initial=0) > maxval:
        raise MapFormatError(path, None, f"pixel value {int(px.max())} exceeds maxval {maxval}")
    px = px.astype(np.uint8 if maxval < 256 else np.uint16).reshape(h, w)
    return px, maxval


def read_map_image(path) -> tuple:
    """Reads a map image as channels: PGM with :func:`read_pgm`, anything else with Pillow.

    Returns:
      ``(pixels, maxval, alpha)``: ``pixels: float64[H, W, C]`` raw channel values (grey: C=1,
      colour: C=3), ``maxval`` their full-scale value, ``alpha: float64[H, W]`` in 0..1 or None.
    """
    path = os.fspath(path)
    if path.lower().endswith((".pgm", ".pnm")):
        px, maxval = read_pgm(path)
        return px[..., None].astype(np.float64), float(maxval), None
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path!r}: no such file (the map image)")
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
                mode = im.mode
            if mode in ("1", "L", "LA", "RGB", "RGBA", "I;16", "I;16B", "I"):
                arr = np.asarray(im)
            else:
                arr = np.asarray(im.convert("RGB"))
                mode = "RGB"
    except (UnidentifiedImageError, OSError, SyntaxError) as e:
        raise MapFormatError(path, None, f"cannot read the image: {e}") from None
    arr = np.asarray(arr)
    maxval = 1.0 if arr.dtype == np.bool_ else (65535.0 if arr.dtype.itemsize == 2 or mode.startswith("I") else 255.0)
    if mode == "I" and arr.max(initial=0) > 65535:
        raise MapFormatError(path, None, "32-bit images are not supported")
    arr = arr.astype(np.float64)
    if arr.ndim == 2:
        return arr[..., None], maxval, None
    if mode in ("LA", "RGBA"):
        return arr[..., :-1], maxval, arr[..., -1] / maxval
    return arr, maxval, None


def ros_values(pixels, maxval: float, alpha, *, mode: str, negate: bool, occupied_thresh: float, free_thresh: float):
    """The ROS OccupancyGrid values of an image (see the module docstring).

    Args:
      pixels: ``float[H, W, C]`` channel values, ``maxval`` full scale; ``alpha``: ``float[H, W]``
        in 0..1 or None.

    Returns:
      ``int16[H, W]``: 0 free, 100 occupied, -1 unknown, 1..99 (``scale``) or the raw value
      (``raw``).
    """
    shade = np.asarray(pixels, np.float64).mean(axis=-1) / maxval
    if mode == "raw":
        v = np.rint(shade * 255.0).astype(np.int16)
        v[v == 255] = -1
        return v
    occ = shade if negate else 1.0 - shade
    v = np.full(occ.shape, -1, np.int16)
    if mode == "scale":
        mid = np.rint(99.0 * (occ - free_thresh) / (occupied_thresh - free_thresh))
        v = np.clip(mid, 0, 99).astype(np.int16)
    v[occ > occupied_thresh] = 100
    v[occ < free_thresh] = 0
    if mode == "scale" and alpha is not None:
        v[np.asarray(alpha) <= 0.0] = -1
    return v


def ros_occupancy(values, *, unknown: str = "blocked") -> np.ndarray:
    """Blocked cells of ROS OccupancyGrid values (``int[H, W]``): ``v >= 100`` is blocked,
    ``v == 0`` free, and every other value (``-1`` unknown, ``1..99``) blocked or free by
    ``unknown`` (``"blocked"`` or ``"free"``). Returns ``bool[H, W]``, True = blocked."""
    if unknown not in ("blocked", "free"):
        raise ValueError(f"unknown: expected 'blocked' or 'free', got {unknown!r}")
    values = np.asarray(values)
    blocked = values >= 100
    if unknown == "blocked":
        blocked |= values != 0
    return blocked


_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


def _meta_from_yaml(path, y: dict) -> dict:
    missing = [k for k in _REQUIRED if k not in y]
    if missing:
        raise MapFormatError(path, None, f"missing key(s) {missing}; a ROS map YAML needs {list(_REQUIRED)}")

    def num(key, lo=None, hi=None, strict_lo=False):
        v = y[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise MapFormatError(path, None, f"{key}: expected a number, got {v!r}")
        v = float(v)
        if (lo is not None and (v < lo or (strict_lo and v == lo))) or (hi is not None and v > hi):
            raise MapFormatError(path, None, f"{key}: {v} is out of range")
        return v

    res = num("resolution", 0.0, strict_lo=True)
    occ_t = num("occupied_thresh", 0.0, 1.0)
    free_t = num("free_thresh", 0.0, 1.0)
    if not free_t < occ_t:
        raise MapFormatError(path, None, f"free_thresh {free_t} must be below occupied_thresh {occ_t}")
    origin = y["origin"]
    if (not isinstance(origin, list) or len(origin) != 3
            or not all(isinstance(o, (int, float)) and not isinstance(o, bool) for o in origin)):
        raise MapFormatError(path, None, f"origin: expected [x, y, yaw], got {origin!r}")
    negate = y["negate"]
    if negate not in (0, 1, True, False):
        raise MapFormatError(path, None, f"negate: expected 0 or 1, got {negate!r}")
    mode = y.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise MapFormatError(path, None, f"mode: expected trinary, scale or raw, got {mode!r}")
    if not isinstance(y["image"], str) or not y["image"]:
        raise MapFormatError(path, None, f"image: expected a file name, got {y['image']!r}")
    image = Path(y["image"])
    if not image.is_absolute():
        image = Path(path).parent / image
    return {
        "image": str(image),
        "resolution": res,
        "origin": tuple(float(o) for o in origin),
        "negate": bool(negate),
        "occupied_thresh": occ_t,
        "free_thresh": free_t,
        "mode": mode,
    }


def load_ros(path, *, unknown: str = "blocked") -> tuple:
    """Loads a ROS ``map_server`` map.

    Args:
      path: the ``.yaml`` file (its ``image`` is relative to it).
      unknown: ``"blocked"`` or ``"free"``: how cells that are neither free (0) nor occupied
        (>= 100) count.

    Returns:
      ``(occupancy, meta)``: ``occupancy: bool[H, W]`` (True = blocked, row 0 = image top) and
      ``meta`` with keys ``image``, ``resolution`` (m/cell), ``origin`` ``(x, y, yaw)``,
      ``negate``, ``occupied_thresh``, ``free_thresh``, ``mode``, ``values`` (``int16[H, W]``
      ROS grid values), ``name`` (the YAML file's stem), ``family`` (``"ros"``), ``yaml``.

    Raises:
      MapFormatError: bad YAML, missing keys, out-of-range values, unreadable image.
    """
    if unknown not in ("blocked", "free"):
        raise ValueError(f"unknown: expected 'blocked' or 'free', got {unknown!r}")
    meta = _meta_from_yaml(path, parse_map_yaml(path))
    pixels, maxval, alpha = read_map_image(meta["image"])
    values = ros_values(pixels, maxval, alpha, mode=meta["mode"], negate=meta["negate"],
                        occupied_thresh=meta["occupied_thresh"], free_thresh=meta["free_thresh"])
    blocked = ros_occupancy(values, unknown=unknown)
    meta.update(values=values, name=Path(path).stem, family="ros", yaml=str(path))
    return blocked, meta


def load_ros_problems(path, start, goal, *, unknown: str = "blocked", pad: PadSpec = 64,
                      world: bool = False) -> Problems:
    """A ROS map with explicit start/goal pairs as a :class:`Problems` batch.

    Args:
      path: the ``.yaml`` file.
      start, goal: ``[B, 2]`` cells ``(row, col)``, or world ``(x, y)`` metres with ``world=True``.
      unknown: see :func:`load_ros`.
      pad: see :func:`~pbjax.maps.io.common.bucket_shape`.
      world: interpret ``start``/``goal`` as world coordinates.

    Returns:
      ``Problems`` with ``resolution`` from the YAML and family ``"ros"``.
    """
    occ, meta = load_ros(path, unknown=unknown)
    if world:
        start = ros_world_to_cell(meta, start)
        goal = ros_world_to_cell(meta, goal)
    return problems_on_map(occ, start, goal, resolution=meta["resolution"], family="ros",
                           map_name=meta["name"], pad=pad)


def ros_cell_to_world(meta: dict, cells) -> np.ndarray:
    """Cell centres ``(row, col)`` ``[..., 2]`` -> world ``(x, y)`` metres (``float64[..., 2]``)."""
    cells = np.asarray(cells, np.float64)
    h = meta["values"].shape[0]
    res = meta["resolution"]
    ox, oy, yaw = meta["origin"]
    mx = (cells[..., 1] + 0.5) * res
    my = (h - cells[..., 0] - 0.5) * res
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([ox + c * mx - s * my, oy + s * mx + c * my], axis=-1)


def ros_world_to_cell(meta: dict, xy) -> np.ndarray:
    """World ``(x, y)`` metres ``[..., 2]`` -> the containing cell ``(row, col)`` (``int32``)."""
    xy = np.asarray(xy, np.float64)
    h = meta["values"].shape[0]
    res = meta["resolution"]
    ox, oy, yaw = meta["origin"]
    dx, dy = xy[..., 0] - ox, xy[..., 1] - oy
    c, s = np.cos(yaw), np.sin(yaw)
    mx, my = c * dx + s * dy, -s * dx + c * dy
    col = np.floor(mx / res)
    row = h - 1 - np.floor(my / res)
    return np.stack([row, col], axis=-1).astype(np.int32)
