"""MovingAI 3D voxel maps (Warframe ``.3dmap``) and their scenarios (``.3dmap.3dscen``).

Axis order: a voxel line ``x y z`` marks ``occupancy[z, y, x]`` blocked, and scenario cells are
stored as ``(z, y, x)`` -- the ``(D, H, W)`` / ``(z, row, col)`` order of :class:`Problems`. So
``occupancy.shape == (Z, Y, X)`` for the header ``voxel X Y Z``.

``.3dmap``: first line ``voxel X Y Z``, then one ``x y z`` line per **blocked** voxel.
``.3dmap.3dscen``: ``version 1``, the map file name, then ``sx sy sz gx gy gz cost ratio`` lines.
Movement model of the stated costs: 26-connected, no corner cutting.

The largest maps have ~225 M voxels (``bool``: 225 MB). ``Problems`` holds each map once (its
problems index it, ``map_index``), but a planner sees one copy per problem of the batch it is
given (``Problems.occupancy``), so plan few problems at a time on them. A header of more than
``max_cells`` cells (default :data:`~pbjax.maps.io.common.MAX_CELLS`, 2**30) is refused before
anything is allocated. Parsing is vectorised (``np.fromstring``
on the text, a token count per line for the checks); the per-line scan runs only to name the
line of an error.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from pbjax.maps.io.common import (
    MAX_CELLS,
    MapFormatError,
    PadSpec,
    check_map_size,
    parse_numeric_table,
    problems_on_map,
    read_bytes,
    stack_problems,
)
from pbjax.maps.io.movingai import Scenario, check_scenario, movingai_files, select_problems

__all__ = ["read_voxel_header", "read_voxel_map", "read_voxel_scen", "load_voxel"]


def _split_first_lines(data: bytes, n: int):
    """The first ``n`` lines (stripped of ``\\r``) and the rest of the bytes."""
    heads = []
    rest = data
    for _ in range(n):
        k = rest.find(b"\n")
        if k < 0:
            heads.append(rest.rstrip(b"\r"))
            rest = b""
        else:
            heads.append(rest[:k].rstrip(b"\r"))
            rest = rest[k + 1 :]
    return heads, rest


def _parse_header(path, line: bytes) -> tuple:
    parts = line.split()
    if len(parts) != 4 or parts[0] != b"voxel":
        raise MapFormatError(path, 1, f"expected 'voxel X Y Z', got {line[:60]!r}")
    try:
        dims = tuple(int(p) for p in parts[1:])
    except ValueError:
        raise MapFormatError(path, 1, f"voxel sizes are not integers: {line[:60]!r}") from None
    if min(dims) <= 0:
        raise MapFormatError(path, 1, f"voxel sizes must be positive, got {dims}")
    return dims


def read_voxel_header(path) -> tuple:
    """The ``(X, Y, Z)`` size in the first line of a ``.3dmap`` (reads only that line)."""
    with open(os.fspath(path), "rb") as f:
        return _parse_header(path, f.readline().rstrip(b"\r\n"))


def read_voxel_map(path, *, return_voxels: bool = False, max_cells: int = MAX_CELLS):
    """Reads a Warframe ``.3dmap`` voxel map.

    Args:
      path: the ``.3dmap`` file.
      return_voxels: also return the listed blocked voxels ``int64[K, 3]`` as ``(x, y, z)``.
      max_cells: refuse a header of more cells than this (checked before anything is
        allocated; default :data:`~pbjax.maps.io.common.MAX_CELLS`, 2**30).

    Returns:
      ``bool[Z, Y, X]`` occupancy (True = blocked), or ``(occupancy, voxels)``.

    Raises:
      MapFormatError: bad header, a grid of more than ``max_cells`` cells, a line without 3
        integers, a voxel outside the grid.
    """
    data = read_bytes(path)
    (head,), body = _split_first_lines(data, 1)
    sx, sy, sz = _parse_header(path, head)
    check_map_size(path, 1, (sx, sy, sz), max_cells, "voxel grid")
    vox, line = parse_numeric_table(path, body, 2, 3, np.int64)
    out = (vox < 0) | (vox >= np.asarray([sx, sy, sz]))
    if out.any():
        i = int(np.argwhere(out)[0, 0])
        raise MapFormatError(path, int(line[i]), f"voxel {vox[i].tolist()} is outside the grid {sx} x {sy} x {sz}")
    occ = np.zeros((sz, sy, sx), dtype=bool)
    occ[vox[:, 2], vox[:, 1], vox[:, 0]] = True
    return (occ, vox) if return_voxels else occ


def read_voxel_scen(path, *, map_size: Optional[Sequence[int]] = None) -> Scenario:
    """Reads a ``.3dmap.3dscen`` scenario file.

    Args:
      path: the scenario file.
      map_size: ``(X, Y, Z)`` of the map (e.g. :func:`read_voxel_header`), stored as
        ``size = (Z, Y, X)`` for the size check of
        :func:`~pbjax.maps.io.movingai.check_scenario`; default unknown (``size = -1``, not
        checked).

    Returns:
      A :class:`~pbjax.maps.io.movingai.Scenario` with ``(z, y, x)`` cells, ``bucket = -1``,
      ``optimal`` = the stated cost, ``ratio`` = the stated difficulty ratio and ``map_field`` =
      the map name of line 2.

    Raises:
      MapFormatError: bad version line, missing map name, a line without 8 numbers,
        non-integer coordinates, a negative cost.
    """
    data = read_bytes(path)
    (ver, name), body = _split_first_lines(data, 2)
    if ver.split() != [b"version", b"1"]:
        raise MapFormatError(path, 1, f"expected 'version 1', got {ver[:60]!r}")
    if len(name.split()) != 1:
        raise MapFormatError(path, 2, f"expected the map file name, got {name[:60]!r}")
    vals, line = parse_numeric_table(path, body, 3, 8, np.float64)
    coords = vals[:, :6]
    nonint = np.any((coords != np.round(coords)) | (coords < 0), axis=1)
    if nonint.any():
        i = int(np.argmax(nonint))
        raise MapFormatError(path, int(line[i]), f"coordinates must be non-negative integers, got {coords[i].tolist()}")
    bad_cost = ~np.isfinite(vals[:, 6]) | (vals[:, 6] < 0)
    if bad_cost.any():
        i = int(np.argmax(bad_cost))
        raise MapFormatError(path, int(line[i]), f"cost must be finite and >= 0, got {vals[i, 6]}")
    c = coords.astype(np.int32)
    n = c.shape[0]
    size = (-1, -1, -1) if map_size is None else tuple(int(s) for s in map_size)[::-1]
    return Scenario(
        bucket=np.full(n, -1, np.int32),
        map_field=np.repeat(np.asarray([name.decode("utf-8", "replace").strip()]), n),
        size=np.broadcast_to(np.asarray(size, np.int32), (n, 3)).copy(),
        start=c[:, [2, 1, 0]],
        goal=c[:, [5, 4, 3]],
        optimal=vals[:, 6].copy(),
        line=line,
        path=str(path),
        ratio=vals[:, 7].copy(),
    )


def load_voxel(
    map_paths_or_dir: Union[str, os.PathLike, Sequence],
    *,
    skip_blocked: bool = False,
    max_problems: Optional[int] = None,
    pad: PadSpec = None,
    family: str = "warframe",
    return_info: bool = False,
    max_cells: int = MAX_CELLS,
):
    """Loads Warframe voxel maps with their scenarios as one 3D :class:`Problems` batch.

    Each ``X.3dmap`` is paired with ``X.3dmap.3dscen`` in the same folder.

    Args:
      map_paths_or_dir: a ``.3dmap`` file, a folder (searched recursively) or a list of them.
      skip_blocked: drop problems with a blocked start or goal instead of raising (warned about,
        and counted in ``info``).
      max_problems: at most this many problems per map, evenly spaced in file order. The map is
        held once, but planning gathers a copy per problem of a batch (up to 225 MB each for
        ``Full1``): benchmark with a small ``chunk_size``.
      pad: bucketing of the shape (default none: a voxel map is its own compile anyway).
      family: family name (default ``"warframe"``).
      return_info: also return ``info = {"files", "problems", "skipped_blocked"}``.
      max_cells: the most cells of one map (see :func:`read_voxel_map`).

    Returns:
      ``Problems`` with the map table ``maps: bool[M, Z, Y, X]`` (one row per map file),
      ``map_index: int32[B]`` and ``(z, y, x)`` cells, or ``(Problems, info)``.
    """
    batches = []
    info = {"files": [], "problems": {}, "skipped_blocked": {}}
    for mp in movingai_files(map_paths_or_dir, ".3dmap"):
        occ = read_voxel_map(mp, max_cells=max_cells)
        sc_path = Path(str(mp) + ".3dscen")
        sc = read_voxel_scen(sc_path, map_size=occ.shape[::-1])
        sc, n_skip = check_scenario(sc, occ, skip_blocked=skip_blocked)
        if n_skip:
            warnings.warn(f"{sc_path}: skipped {n_skip} scenario problems with a blocked start or goal", stacklevel=2)
            info["skipped_blocked"][str(sc_path)] = n_skip
        sc = select_problems(sc, None, max_problems)
        info["files"].append(str(mp))
        info["problems"][mp.name] = len(sc)
        if len(sc):
            batches.append(problems_on_map(occ, sc.start, sc.goal, optimal=sc.optimal, family=family,
                                           map_name=mp.name, pad=pad))
    if not batches:
        raise ValueError(f"load_voxel: no problems selected from {info['files']}")
    out = stack_problems(batches, pad=pad)
    return (out, info) if return_info else out
