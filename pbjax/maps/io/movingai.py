"""MovingAI 2D grid maps (``.map``) and scenario files (``.map.scen``).

Conventions:
  * ``occupancy[row, col]`` with MovingAI ``(x, y)`` -> ``(row=y, col=x)``; the upper-left
    cell is ``(x=0, y=0)``. True = blocked.
  * Terrain: ``.``, ``G``, ``S`` passable; ``@``, ``O``, ``T``, ``W`` blocked (the standard
    benchmark rule; change it with ``passable=``). Any other character is an error.
  * Scenario files: header ``version 1`` (tab separated) or ``version 1.0`` (the older,
    space separated release); fields are split on any whitespace. Each line is
    ``bucket map width height start_x start_y goal_x goal_y optimal_length``. The ``map``
    column is not resolved (its folder names differ between releases): ``X.map`` is paired with
    ``X.map.scen`` next to it.
  * CRLF and LF line endings are both accepted.

Family names are the map's folder name (``street``, ``dao``, ``sc1``, ``bg512``,
``wc3maps512``, ``mazes``, ``rooms``, ``random``, ...), unless ``family=`` is given.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from dataclasses import dataclass, fields
from typing import Iterator, Optional, Sequence, Union

import jax.numpy as jnp
import numpy as np

from pbjax.maps.io.common import (
    MapFormatError,
    PadSpec,
    bucket_shape,
    pad_occupancy,
    problems_on_map,
    read_bytes,
    stack_problems,
)
from pbjax.types import Problems, validate_problems

__all__ = [
    "MOVINGAI_PASSABLE",
    "MOVINGAI_TERRAIN",
    "Scenario",
    "read_movingai_map",
    "read_movingai_scen",
    "check_scenario",
    "load_movingai",
    "iter_movingai",
    "MovingAIChunks",
    "movingai_files",
]

MOVINGAI_TERRAIN = ".GS@OTW"
"""Every terrain character of the format."""
MOVINGAI_PASSABLE = ".GS"
"""Characters passable in the standard benchmark (``W`` water and ``T`` trees are blocked)."""


def _lines(data: bytes) -> list:
    """Lines without their ``\\n`` / ``\\r\\n``; a final newline does not make an empty line."""
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    return [ln[:-1] if ln.endswith(b"\r") else ln for ln in lines]


def _header_int(path, lines, i: int, key: str) -> int:
    if i >= len(lines):
        raise MapFormatError(path, i + 1, f"file ends before the {key!r} header line")
    parts = lines[i].decode("ascii", "replace").split()
    if len(parts) != 2 or parts[0] != key:
        raise MapFormatError(path, i + 1, f"expected '{key} <int>', got {lines[i][:60]!r}")
    try:
        v = int(parts[1])
    except ValueError:
        raise MapFormatError(path, i + 1, f"{key} is not an integer: {parts[1]!r}") from None
    if v <= 0:
        raise MapFormatError(path, i + 1, f"{key} must be positive, got {v}")
    return v


def read_movingai_map(path, *, passable: str = MOVINGAI_PASSABLE) -> np.ndarray:
    """Reads a MovingAI ``.map`` file.

    Args:
      path: the ``.map`` file.
      passable: the characters that are free; every other terrain character
        (:data:`MOVINGAI_TERRAIN`) is blocked.

    Returns:
      ``bool[H, W]`` occupancy, True = blocked, ``[row=y, col=x]``.

    Raises:
      MapFormatError: bad header, wrong number of rows, a row of the wrong length, an unknown
        character (each naming the file and line).
    """
    bad = set(passable) - set(MOVINGAI_TERRAIN)
    if bad:
        raise ValueError(f"passable: unknown terrain characters {sorted(bad)}; the format has {MOVINGAI_TERRAIN!r}")
    lines = _lines(read_bytes(path))
    if not lines or lines[0].split() != [b"type", b"octile"]:
        got = lines[0][:60] if lines else b"<empty file>"
        raise MapFormatError(path, 1, f"expected 'type octile', got {got!r}")
    height = _header_int(path, lines, 1, "height")
    width = _header_int(path, lines, 2, "width")
    if len(lines) < 4 or lines[3].strip() != b"map":
        raise MapFormatError(path, 4, "expected the line 'map' after the header")
    rows = lines[4:]
    # trailing blank lines are tolerated, anything else beyond H rows is not
    while len(rows) > height and rows[-1].strip() == b"":
        rows.pop()
    if len(rows) != height:
        raise MapFormatError(path, 4 + min(len(rows), height) + 1,
                             f"expected {height} map rows, found {len(rows)} (truncated or extra lines)")
    lengths = np.fromiter((len(r) for r in rows), dtype=np.int64, count=height)
    wrong = np.flatnonzero(lengths != width)
    if wrong.size:
        r = int(wrong[0])
        raise MapFormatError(path, 5 + r, f"map row {r} has {lengths[r]} characters, expected width {width}")
    grid = np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(height, width)
    lut = np.full(256, 2, np.uint8)  # 0 free, 1 blocked, 2 invalid
    for ch in MOVINGAI_TERRAIN:
        lut[ord(ch)] = 0 if ch in passable else 1
    code = lut[grid]
    if (code == 2).any():
        r, c = np.argwhere(code == 2)[0]
        raise MapFormatError(path, 5 + int(r), f"unknown terrain character {chr(grid[r, c])!r} at column {int(c)}")
    return code == 1


@dataclass(frozen=True)
class Scenario:
    """The problems of one scenario file (``N`` lines), coordinates already as ``(row, col)``.

    Attributes:
      bucket: ``int32[N]``.
      map_field: ``str[N]`` (numpy unicode) the file's map column, as written.
      size: ``int32[N, 2]`` the map ``(height, width)`` stated on each line.
      start: ``int32[N, 2]`` ``(row=start_y, col=start_x)``.
      goal: ``int32[N, 2]`` ``(row=goal_y, col=goal_x)``.
      optimal: ``float64[N]`` the stated optimal length.
      line: ``int32[N]`` 1-based line number of each problem in the file.
      path: the scenario file.
      ratio: ``float64[N]`` (3D scenarios only) optimal / octile-heuristic difficulty ratio.

    3D scenarios (:func:`~pbjax.maps.io.voxel.read_voxel_scen`) use the same type with
    ``(z, y, x)`` coordinates, ``bucket = -1`` and ``size`` = the size named by the map file.
    """

    bucket: np.ndarray
    map_field: np.ndarray
    size: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    optimal: np.ndarray
    line: np.ndarray
    path: str
    ratio: Optional[np.ndarray] = None

    def __len__(self) -> int:
        return int(self.bucket.shape[0])

    def select(self, idx) -> "Scenario":
        """The problems at ``idx`` (an index array or boolean mask)."""
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        return Scenario(**{k: (v if k == "path" or v is None else v[idx]) for k, v in kw.items()})


def read_movingai_scen(path) -> Scenario:
    """Reads a MovingAI ``.map.scen`` file (both ``version 1`` and ``version 1.0``).

    Only the syntax is checked here; :func:`check_scenario` checks the problems against a map.

    Raises:
      MapFormatError: bad version line, a line without 9 fields, a field that is not a number,
        a negative optimal length (naming the file and line).
    """
    lines = _lines(read_bytes(path))
    if not lines:
        raise MapFormatError(path, 1, "empty scenario file (expected 'version 1')")
    head = lines[0].decode("ascii", "replace").split()
    if len(head) != 2 or head[0] != "version" or head[1] not in ("1", "1.0"):
        raise MapFormatError(path, 1, f"expected 'version 1' or 'version 1.0', got {lines[0][:60]!r}")
    ints = []
    names = []
    opt = []
    nums = []
    for i, raw in enumerate(lines[1:], start=2):
        f = raw.split()
        if not f:
            continue  # blank lines (e.g. a trailing one) carry no problem
        if len(f) != 9:
            raise MapFormatError(path, i, f"expected 9 whitespace-separated fields, got {len(f)}: {raw[:80]!r}")
        try:
            ints.append([int(x) for x in (f[0], f[2], f[3], f[4], f[5], f[6], f[7])])
            o = float(f[8])
        except ValueError:
            raise MapFormatError(path, i, f"non-numeric field in {raw[:80]!r}") from None
        if not np.isfinite(o) or o < 0:
            raise MapFormatError(path, i, f"optimal length must be finite and >= 0, got {f[8]!r}")
        names.append(f[1].decode("utf-8", "replace"))
        opt.append(o)
        nums.append(i)
    a = np.asarray(ints, dtype=np.int64).reshape(-1, 7)
    if a.size and (a.min() < 0 or a.max() > np.iinfo(np.int32).max):
        i = int(np.argwhere((a < 0) | (a > np.iinfo(np.int32).max))[0, 0])
        raise MapFormatError(path, nums[i], "negative or too large integer field")
    a = a.astype(np.int32)
    return Scenario(
        bucket=a[:, 0],
        map_field=np.asarray(names, dtype=str),
        size=a[:, [2, 1]],  # (height, width)
        start=a[:, [4, 3]],  # (y, x) -> (row, col)
        goal=a[:, [6, 5]],
        optimal=np.asarray(opt, dtype=np.float64),
        line=np.asarray(nums, dtype=np.int32),
        path=str(path),
    )


def check_scenario(scen: Scenario, occupancy: np.ndarray, *, skip_blocked: bool = False):
    """Checks a scenario's problems against its map.

    Args:
      scen: from :func:`read_movingai_scen` (or the 3D reader; the rule is the same).
      occupancy: ``bool[*S]`` the map; True = blocked.
      skip_blocked: drop problems whose start or goal is on a blocked cell instead of raising.

    Returns:
      ``(scenario, n_skipped)``: the kept problems and how many were dropped.

    Raises:
      MapFormatError: a stated map size (``size >= 0``) that differs from the map (MovingAI's scaling rule is
        not supported), a start/goal outside the map, or (without ``skip_blocked``) on a blocked
        cell; the message names the scenario file and line.
    """
    occ = np.asarray(occupancy)
    shape = np.asarray(occ.shape)
    if len(scen):
        wrong = np.flatnonzero(np.any((scen.size != shape) & (scen.size >= 0), axis=1))
        if wrong.size:
            i = int(wrong[0])
            raise MapFormatError(scen.path, int(scen.line[i]),
                                 f"scenario map size {scen.size[i].tolist()} differs from the map's {shape.tolist()}")
    blocked = np.zeros(len(scen), bool)
    for name in ("start", "goal"):
        pts = getattr(scen, name)
        inside = np.all((pts >= 0) & (pts < shape), axis=1)
        if not inside.all():
            i = int(np.argmin(inside))
            raise MapFormatError(scen.path, int(scen.line[i]),
                                 f"{name} cell {pts[i].tolist()} is outside the map of shape {shape.tolist()}")
        blocked |= occ[tuple(pts.T)]
    if blocked.any() and not skip_blocked:
        i = int(np.argmax(blocked))
        raise MapFormatError(scen.path, int(scen.line[i]),
                             f"start {scen.start[i].tolist()} or goal {scen.goal[i].tolist()} is on a blocked cell "
                             "(pass skip_blocked=True to drop such problems)")
    n_skip = int(blocked.sum())
    return (scen.select(~blocked) if n_skip else scen), n_skip


def movingai_files(paths_or_dir, ext: str = ".map") -> list:
    """The map files named by a file, a folder or a list of both.

    Folders are searched recursively and their files sorted by path; explicit files keep their
    order.
    """
    if isinstance(paths_or_dir, (str, os.PathLike)):
        paths_or_dir = [paths_or_dir]
    out = []
    for p in paths_or_dir:
        p = Path(p)
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob("*" + ext) if q.is_file()))
        elif p.is_file():
            out.append(p)
        else:
            raise FileNotFoundError(f"{str(p)!r}: no such file or folder")
    if not out:
        raise FileNotFoundError(f"no {ext} files in {[str(p) for p in paths_or_dir]}")
    return out


def select_problems(scen: Scenario, bucket, max_problems: Optional[int]) -> Scenario:
    """Filters by bucket (int or iterable of ints) and keeps at most ``max_problems``, evenly
    spaced in file order (the files are sorted by bucket, so this spans the lengths)."""
    if bucket is not None:
        keep = np.isin(scen.bucket, np.atleast_1d(np.asarray(bucket, dtype=np.int64)))
        scen = scen.select(keep)
    if max_problems is not None:
        if max_problems < 0:
            raise ValueError(f"max_problems must be >= 0, got {max_problems}")
        n = len(scen)
        if n > max_problems:
            scen = scen.select(np.unique(np.linspace(0, n - 1, max_problems).round().astype(np.int64)))
    return scen


def load_movingai(
    map_paths_or_dir: Union[str, os.PathLike, Sequence],
    *,
    scen: bool = True,
    skip_blocked: bool = False,
    bucket=None,
    max_problems: Optional[int] = None,
    passable: str = MOVINGAI_PASSABLE,
    pad: PadSpec = 64,
    family: Optional[str] = None,
    return_info: bool = False,
):
    """Loads MovingAI maps and their scenarios as one :class:`Problems` batch.

    Args:
      map_paths_or_dir: a ``.map`` file, a folder (searched recursively) or a list of them.
        Each ``X.map`` is paired with ``X.map.scen`` in the same folder.
      scen: read the scenario files (required: a ``.map`` alone has no start/goal; use
        :func:`read_movingai_map` and :func:`~pbjax.maps.io.common.problems_on_map` for that).
      skip_blocked: drop scenario problems whose start or goal is blocked (the wc3maps512 files
        have such problems) instead of raising. The number dropped per file is warned about
        (``UserWarning``) and returned in ``info`` with ``return_info=True``.
      bucket: keep only these scenario buckets (int or iterable of ints).
      max_problems: at most this many problems **per map**, evenly spaced in file order.
      passable: free terrain characters (see :func:`read_movingai_map`).
      pad: bucketing of the common shape (see :func:`~pbjax.maps.io.common.bucket_shape`); the
        batch shape is the largest bucketed map shape; ``extent`` keeps each map's size.
      family: family name for all maps; default each map's folder name.
      return_info: also return ``info = {"files": [...], "problems": {map: n},
        "skipped_blocked": {scen_file: n}}``.

    Returns:
      ``Problems`` (``optimal`` = the scenario's optimal length, ``resolution`` = 1), or
      ``(Problems, info)``. Nothing is returned if any file fails (no half-loaded batch).

    Raises:
      MapFormatError: any malformed map or scenario (naming file and line).
      FileNotFoundError: a missing map or scenario file.
    """
    if not scen:
        raise ValueError("load_movingai: scen=False gives no start/goal; read the map with read_movingai_map "
                         "and build problems with problems_on_map")
    entries, info = _collect(map_paths_or_dir, skip_blocked, bucket, max_problems, passable, family, "load_movingai")
    batches = [problems_on_map(occ, sc.start, sc.goal, optimal=sc.optimal, resolution=1.0, family=fam,
                               map_name=name, pad=pad) for occ, sc, fam, name in entries]
    out = stack_problems(batches, pad=pad)
    return (out, info) if return_info else out


def _collect(map_paths_or_dir, skip_blocked, bucket, max_problems, passable, family, caller):
    """Reads and checks every map and scenario: ``([(occ, scen, family, name)], info)``."""
    entries = []
    info = {"files": [], "problems": {}, "skipped_blocked": {}}
    for mp in movingai_files(map_paths_or_dir, ".map"):
        occ = read_movingai_map(mp, passable=passable)
        sc_path = Path(str(mp) + ".scen")
        sc, n_skip = check_scenario(read_movingai_scen(sc_path), occ, skip_blocked=skip_blocked)
        if n_skip:
            warnings.warn(f"{sc_path}: skipped {n_skip} scenario problems with a blocked start or goal", stacklevel=3)
            info["skipped_blocked"][str(sc_path)] = n_skip
        sc = select_problems(sc, bucket, max_problems)
        info["files"].append(str(mp))
        info["problems"][mp.name] = len(sc)
        if len(sc):
            entries.append((occ, sc, family if family is not None else mp.parent.name, mp.name))
    if not entries:
        raise ValueError(f"{caller}: no problems selected from {info['files']}")
    return entries, info


class MovingAIChunks:
    """Fixed-size chunks of many MovingAI problems, for benchmarks too large for one batch.

    All files are read and checked when this is made (errors surface then, nothing is half
    loaded); the maps are kept once on the host, and each chunk's ``Problems`` (a table of the
    maps its problems use, indexed by ``map_index``) is built only when iterated. Every chunk has the same spatial ``shape`` and the same
    ``families``/``map_names`` tables, so ``map_id``/``family_id`` agree across chunks and one
    compiled kernel serves them all. Chunks hold ``batch_size`` problems except possibly the last.

    Attributes:
      shape: the common (bucketed) spatial shape.
      num_problems: total number of selected problems.
      info: as ``load_movingai(..., return_info=True)``.
    """

    def __init__(self, entries, info, batch_size: int, pad: PadSpec):
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = int(batch_size)
        self.info = info
        self._maps = [occ for occ, _, _, _ in entries]
        shapes = np.asarray([occ.shape for occ in self._maps])
        self.shape = bucket_shape(tuple(shapes.max(axis=0).tolist()), pad)
        self.families = tuple(dict.fromkeys(fam for _, _, fam, _ in entries))
        self.map_names = tuple(name for _, _, _, name in entries)
        fam_of_map = np.asarray([self.families.index(fam) for _, _, fam, _ in entries], np.int32)
        self._map_id = np.concatenate([np.full(len(sc), i, np.int32) for i, (_, sc, _, _) in enumerate(entries)])
        self._family_id = fam_of_map[self._map_id]
        self._start = np.concatenate([sc.start for _, sc, _, _ in entries]).astype(np.int32)
        self._goal = np.concatenate([sc.goal for _, sc, _, _ in entries]).astype(np.int32)
        self._optimal = np.concatenate([sc.optimal for _, sc, _, _ in entries]).astype(np.float32)
        self._extent = shapes[self._map_id].astype(np.int32)
        self.num_problems = int(self._map_id.shape[0])

    def __len__(self) -> int:
        return -(-self.num_problems // self.batch_size)

    def __getitem__(self, k: int) -> Problems:
        """Chunk ``k`` as a :class:`Problems` batch."""
        if not -len(self) <= k < len(self):
            raise IndexError(f"chunk {k} out of range for {len(self)} chunks")
        k %= len(self)
        sl = slice(k * self.batch_size, min((k + 1) * self.batch_size, self.num_problems))
        mids = self._map_id[sl]
        uniq, inverse = np.unique(mids, return_inverse=True)
        maps = jnp.asarray(np.stack([pad_occupancy(self._maps[u], self.shape) for u in uniq]))
        out = Problems(
            maps=maps,
            map_index=jnp.asarray(inverse.reshape(-1), jnp.int32),
            start=jnp.asarray(self._start[sl]),
            goal=jnp.asarray(self._goal[sl]),
            extent=jnp.asarray(self._extent[sl]),
            optimal=jnp.asarray(self._optimal[sl]),
            resolution=jnp.ones(mids.shape, jnp.float32),
            map_id=jnp.asarray(mids),
            family_id=jnp.asarray(self._family_id[sl]),
            families=self.families,
            map_names=self.map_names,
        )
        validate_problems(out)
        return out

    def __iter__(self) -> Iterator[Problems]:
        for k in range(len(self)):
            yield self[k]


def iter_movingai(
    map_paths_or_dir: Union[str, os.PathLike, Sequence],
    batch_size: int,
    *,
    skip_blocked: bool = False,
    bucket=None,
    max_problems: Optional[int] = None,
    passable: str = MOVINGAI_PASSABLE,
    pad: PadSpec = 64,
    family: Optional[str] = None,
) -> MovingAIChunks:
    """All selected MovingAI problems in chunks of ``batch_size`` (see :class:`MovingAIChunks`).

    The arguments are those of :func:`load_movingai`. Problems come in file order (maps sorted
    by path, each scenario file in its own order).

    Example::

        chunks = iter_movingai(data_dir() / "movingai" / "street", 512)   # 56,270 problems
        for problems in chunks:                                             # 110 chunks
            result = planner.plan(key, problems)
    """
    entries, info = _collect(map_paths_or_dir, skip_blocked, bucket, max_problems, passable, family, "iter_movingai")
    return MovingAIChunks(entries, info, batch_size, pad)
