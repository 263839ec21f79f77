"""Choosing benchmark problems from map files: which maps, and which start/goal pairs on each.

:func:`map_files` turns files and folders into a list of :class:`MapFile` (a folder gives its
map files of every supported format, searched recursively and sorted by path; the arguments keep
their order; nothing is parsed yet). :func:`load_selected` then reads only the maps it uses:

* ``n`` counts maps: the first ``n`` of that list (a ``.npz`` dataset contributes its maps in
  the order its problems first use them).
* ``pairs=K`` takes ``K`` start/goal pairs per map. A map with a scenario file beside it
  (MovingAI ``X.map.scen``, Warframe ``X.3dmap.3dscen``) gives ``K`` of its scenario problems,
  chosen without replacement by a generator seeded with ``(seed, crc32(file name))``, so the
  optimum of every problem is known and a map's choice does not depend on the other maps. A map
  without one (ROS ``.yaml``, HouseExpo ``.json``, a ``.map`` alone, a dataset's maps) gets
  ``K`` connected pairs drawn by :func:`~pbjax.maps.io.common.sample_problems_on_map` with the
  key ``fold_in(key(seed), crc32(file name))``.
* ``pairs=0`` takes every problem a map brings (all of its scenario lines, or the dataset's own
  problems); maps that bring none are an error.

Problems on one map share its row of the map table (``Problems.maps`` + ``map_index``), so
memory grows with maps, not with problems: 30 street maps (512 x 512) hold 7.5 MB of maps
whatever the number of pairs. Scenario files are parsed whole (a few milliseconds and kilobytes
per file; the format and blocked-start checks need every line), and only the chosen lines become
problems.

Formats: MovingAI ``.map`` (with ``.map.scen``), ``.3dmap`` (with ``.3dmap.3dscen``), ROS
``.yaml``/``.yml`` (+ image), HouseExpo ``.json`` and pbjax ``.npz`` datasets. A scenario file
named explicitly stands for its map.
"""

from __future__ import annotations

import dataclasses
import warnings
import zlib
from pathlib import Path
from typing import Mapping, Optional, Sequence

import numpy as np

__all__ = ["MapFile", "MAP_SUFFIXES", "map_files", "check_selection", "load_selected"]

#: Map file suffix -> kind.
MAP_SUFFIXES = {
    ".map": "movingai",
    ".3dmap": "voxel",
    ".yaml": "ros",
    ".yml": "ros",
    ".json": "houseexpo",
    ".npz": "dataset",
}
_SCENARIO_SUFFIX = {"movingai": ".scen", "voxel": ".3dscen"}
_DEFAULT_NAMES = {"paths": "paths", "n": "n", "pairs": "pairs"}


@dataclasses.dataclass(frozen=True)
class MapFile:
    """One map file to read (not read yet).

    Attributes:
      path: the map file.
      kind: ``movingai``, ``voxel``, ``ros``, ``houseexpo`` or ``dataset``.
      scenario: the scenario file beside it, when there is one.
    """

    path: Path
    kind: str
    scenario: Optional[Path] = None

    @property
    def ndim(self) -> Optional[int]:
        """2 or 3; None for a dataset (known only once it is read)."""
        return None if self.kind == "dataset" else (3 if self.kind == "voxel" else 2)

    @property
    def has_pairs(self) -> bool:
        """Whether the file brings start/goal pairs of its own."""
        return self.scenario is not None or self.kind == "dataset"


def _kind(path: Path) -> Optional[str]:
    return MAP_SUFFIXES.get(path.suffix.lower())


def _map_file(path: Path) -> MapFile:
    kind = _kind(path)
    scen = Path(str(path) + _SCENARIO_SUFFIX[kind]) if kind in _SCENARIO_SUFFIX else None
    return MapFile(path, kind, scen if scen is not None and scen.is_file() else None)


def map_files(paths, *, argname: str = "paths") -> list:
    """The map files named by files and folders, as :class:`MapFile` (nothing is parsed).

    Args:
      paths: a file or folder, or a sequence of them. A folder gives its map files of every
        kind in :data:`MAP_SUFFIXES`, searched recursively and sorted by path; ``X.map.scen`` /
        ``X.3dmap.3dscen`` named explicitly stand for ``X.map`` / ``X.3dmap``. The arguments
        keep their order; a file named twice is kept once.
      argname: the argument named in error messages (``--maps`` on the command line).

    Raises:
      ValueError: a missing path, a file of an unknown type, a folder without map files.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out, seen = [], set()
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.is_file() and _kind(q) is not None)
            if not found:
                raise ValueError(f"{argname}: folder {str(p)!r} holds no map files (expected {', '.join(MAP_SUFFIXES)})")
        elif p.is_file():
            if p.name.endswith((".map.scen", ".3dmap.3dscen")):
                p = p.with_suffix("")
                if not p.is_file():
                    raise ValueError(f"{argname}: {str(p)!r}: no such map file beside its scenario file")
            if _kind(p) is None:
                raise ValueError(f"{argname}: {str(p)!r}: unknown map file type (expected a folder or a file ending in "
                                 f"{', '.join(MAP_SUFFIXES)}, .map.scen or .3dmap.3dscen)")
            found = [p]
        else:
            raise ValueError(f"{argname}: {str(p)!r}: no such file or folder")
        for q in found:
            key = q.resolve()
            if key not in seen:
                seen.add(key)
                out.append(_map_file(q))
    return out


def check_selection(files: Sequence[MapFile], *, n: Optional[int] = None, pairs: int = 0,
                    argnames: Optional[Mapping[str, str]] = None) -> None:
    """Checks, without reading any map, that ``load_selected(files, n=n, pairs=pairs)`` can work.

    Raises:
      ValueError naming the argument: ``n < 1``, ``pairs < 0``, 2D and 3D maps mixed among the
      maps used, or (``pairs == 0``) a used map that brings no start/goal pairs.
    """
    names = {**_DEFAULT_NAMES, **(argnames or {})}
    if n is not None and (isinstance(n, bool) or int(n) != n or n < 1):
        raise ValueError(f"{names['n']}: must be at least 1, got {n}")
    if isinstance(pairs, bool) or int(pairs) != pairs or pairs < 0:
        raise ValueError(f"{names['pairs']}: must be 0 (the maps' own pairs) or more, got {pairs}")
    if not files:
        raise ValueError(f"{names['paths']}: no map files given")
    used = list(files) if n is None else list(files)[:n]  # a dataset counts once here: at least one map
    dims = {f.ndim for f in used} - {None}
    if len(dims) > 1:
        f2 = next(f for f in used if f.ndim == 2)
        f3 = next(f for f in used if f.ndim == 3)
        raise ValueError(f"{names['paths']}: 2D and 3D maps cannot be benchmarked together ({f2.path} is 2D, {f3.path} is 3D)")
    if pairs == 0:
        bare = [f for f in used if not f.has_pairs]
        if bare:
            raise ValueError(f"{names['pairs']}: {str(bare[0].path)!r} has no start/goal pairs of its own (no scenario "
                             f"file beside it); give {names['pairs']} K to draw K pairs on each map")


def _crc(name: str) -> int:
    return zlib.crc32(name.encode("utf-8")) & 0x7FFFFFFF


def _choose(count: int, k: int, seed: int, name: str) -> np.ndarray:
    """``k`` of ``range(count)`` without replacement, sorted; all of them when ``k`` is 0 or too big."""
    if k == 0 or k >= count:
        return np.arange(count)
    rng = np.random.default_rng([int(seed), _crc(name)])
    return np.sort(rng.choice(count, size=k, replace=False))


def _sample(occ, k, seed, name, movement, *, pad=None, **kw):
    """``k`` connected pairs drawn on ``occ`` padded to its bucketed shape (so maps of one bucket
    share a compiled sampler), as problems on ``occ`` itself."""
    import jax

    from pbjax.maps.io.common import bucket_shape, pad_occupancy, problems_on_map, sample_problems_on_map

    occ = np.asarray(occ, dtype=bool)
    key = jax.random.fold_in(jax.random.key(int(seed)), _crc(name))
    drawn = sample_problems_on_map(key, pad_occupancy(occ, bucket_shape(occ.shape, pad)), k, movement=movement, map_name=name)
    return problems_on_map(occ, np.asarray(drawn.start), np.asarray(drawn.goal), map_name=name, pad=pad, **kw)


def _unique_name(name: str, path: Path, used: set) -> str:
    """``name``, or ``parent/name`` (then the full path) when another map already has it."""
    for cand in (name, f"{path.parent.name}/{name}", str(path)):
        if cand not in used:
            used.add(cand)
            return cand
    return str(path)  # pragma: no cover - the full path is unique


def load_selected(
    files: Sequence[MapFile],
    *,
    n: Optional[int] = None,
    pairs: int = 0,
    seed: int = 0,
    movement=None,
    argnames: Optional[Mapping[str, str]] = None,
):
    """Reads the first ``n`` maps of ``files`` and ``pairs`` start/goal pairs on each (module doc).

    Args:
      files: from :func:`map_files`.
      n: how many maps (None = all).
      pairs: pairs per map; 0 = every problem the map brings.
      seed: seeds the choice of scenario lines and the sampled pairs (an int >= 0).
      movement: the :class:`pbjax.moves.MovementModel` sampled pairs are connected under
        (None = MovingAI).
      argnames: the names errors use for ``paths``, ``n`` and ``pairs``.

    Returns:
      ``(problems, info)``: one :class:`~pbjax.types.Problems` batch (2D maps padded to
      multiples of 64, blocked, to a common shape; ``extent`` keeps each map's size) and
      ``info = {"files", "maps", "pairs_from": {map: "scenario" | "sampled" | "dataset"},
      "problems": {map: count}, "scenario_lines": {map: [1-based lines]} (with ``pairs``),
      "skipped_blocked": {scenario file: count}}``.

    Raises:
      ValueError: see :func:`check_selection`; a malformed file (``MapFormatError``, naming the
        file and line).
    """
    from pbjax.maps.io import (
        check_scenario,
        load_problems,
        load_ros,
        problems_on_map,
        read_houseexpo,
        read_movingai_map,
        read_movingai_scen,
        read_voxel_map,
        read_voxel_scen,
        stack_problems,
    )

    check_selection(files, n=n, pairs=pairs, argnames=argnames)
    if int(seed) < 0:
        raise ValueError(f"seed: must be >= 0, got {seed}")
    pairs = int(pairs)
    budget = float("inf") if n is None else int(n)
    batches, used_names = [], set()
    info = {"files": [], "maps": [], "pairs_from": {}, "problems": {}, "skipped_blocked": {}}
    if pairs:
        info["scenario_lines"] = {}
    for f in files:
        if budget <= 0:
            break
        if f.kind == "dataset":
            got = _from_dataset(load_problems(f.path)[0], f.path, int(min(budget, 2**31)), pairs, seed, movement, used_names)
            for name, batch in got:
                batches.append(batch)
                info["maps"].append(name)
                info["pairs_from"][name] = "sampled" if pairs else "dataset"
                info["problems"][name] = batch.batch_size
            budget -= len(got)
            info["files"].append(str(f.path))
            continue
        budget -= 1
        info["files"].append(str(f.path))
        if f.kind in ("movingai", "voxel"):
            occ = read_movingai_map(f.path) if f.kind == "movingai" else read_voxel_map(f.path)
            family = f.path.parent.name if f.kind == "movingai" else "warframe"
            pad = 64 if f.kind == "movingai" else None
            name = _unique_name(f.path.name, f.path, used_names)
            if f.scenario is not None:
                sc = read_movingai_scen(f.scenario) if f.kind == "movingai" else read_voxel_scen(f.scenario, map_size=occ.shape[::-1])
                sc, n_skip = check_scenario(sc, occ, skip_blocked=True)
                if n_skip:
                    warnings.warn(f"{f.scenario}: skipped {n_skip} scenario problems with a blocked start or goal", stacklevel=2)
                    info["skipped_blocked"][str(f.scenario)] = n_skip
                if len(sc) == 0:
                    raise ValueError(f"{f.scenario}: no usable scenario problems")
                if pairs > len(sc):
                    warnings.warn(f"{f.scenario}: {pairs} pairs asked, the file has {len(sc)}; taking all", stacklevel=2)
                sc = sc.select(_choose(len(sc), pairs, seed, f.path.name))
                batch = problems_on_map(occ, sc.start, sc.goal, optimal=sc.optimal, family=family, map_name=name, pad=pad)
                info["pairs_from"][name] = "scenario"
                if pairs:
                    info["scenario_lines"][name] = [int(x) for x in sc.line]
            else:
                batch = _sample(occ, pairs, seed, f.path.name, movement, family=family, pad=pad)
                batch = batch.replace(map_names=(name,))
                info["pairs_from"][name] = "sampled"
        elif f.kind == "ros":
            occ, meta = load_ros(f.path)
            name = _unique_name(meta["name"], f.path, used_names)
            batch = _sample(occ, pairs, seed, f.path.name, movement, resolution=meta["resolution"], family="ros", pad=64)
            batch = batch.replace(map_names=(name,))
            info["pairs_from"][name] = "sampled"
        else:  # houseexpo
            occ, meta = read_houseexpo(f.path)
            name = _unique_name(meta["name"], f.path, used_names)
            batch = _sample(occ, pairs, seed, f.path.name, movement, resolution=meta["resolution"], family="houseexpo", pad=64)
            batch = batch.replace(map_names=(name,))
            info["pairs_from"][name] = "sampled"
        batches.append(batch)
        info["maps"].append(name)
        info["problems"][name] = batch.batch_size
    nds = {b.ndim for b in batches}
    if len(nds) > 1:
        names = {**_DEFAULT_NAMES, **(argnames or {})}
        raise ValueError(f"{names['paths']}: 2D and 3D maps cannot be benchmarked together (a dataset's maps differ from the others)")
    pad = 64 if nds == {2} else None
    return stack_problems(batches, pad=pad), info


def _from_dataset(problems, path: Path, budget: int, pairs: int, seed: int, movement, used_names: set) -> list:
    """``[(map name, Problems)]`` for the first ``budget`` maps a dataset's problems use."""
    import jax.numpy as jnp

    index = np.arange(problems.batch_size) if problems.map_index is None else np.asarray(problems.map_index)
    rows = list(dict.fromkeys(index.tolist()))[:budget]  # map rows in the order of first use
    out = []
    for r in rows:
        members = np.flatnonzero(index == r)
        first = int(members[0])
        raw = problems.map_name_of(first) or f"{path.name}:{r}"
        name = _unique_name(raw, path, used_names)
        if pairs:
            ext = tuple(int(e) for e in np.asarray(problems.extent[first]))
            occ = np.asarray(problems.maps[r])[tuple(slice(0, e) for e in ext)]
            batch = _sample(occ, pairs, seed, f"{path.name}:{r}", movement, resolution=float(problems.resolution[first]),
                            family=problems.family_of(first))
        else:
            batch = problems[members]
        out.append((name, batch.replace(map_names=(name,), map_id=jnp.zeros(batch.batch_size, jnp.int32))))
    return out
