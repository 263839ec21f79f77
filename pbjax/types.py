"""Core pytree types shared by maps, planners, networks and evaluation.

Both types are frozen ``flax.struct`` dataclasses and every array carries a leading batch axis
``B``, except the map table ``Problems.maps`` (``M`` maps, indexed per problem by
``Problems.map_index``; ``M = B`` and no index for one map per problem). The spatial shape ``S`` is ``(H, W)`` in 2D and ``(D, H, W)`` in 3D; coordinates are
integer cell indices in the same axis order (``(row, col)`` / ``(z, row, col)``).

Kernels never take these objects as ``jit`` arguments directly: planners pass the arrays
(``occupancy``, ``start``, ``goal``) to their compiled kernels, so the static metadata below
(family and map names) never causes a retrace. One compile per (planner, shape).
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

__all__ = ["Problems", "PlanResult", "make_problems", "validate_problems", "validate_result"]


#: The fields with one entry per problem (leading axis ``B``); ``maps`` is the table they index.
PER_PROBLEM = ("start", "goal", "extent", "optimal", "resolution", "map_id", "family_id")


@struct.dataclass
class Problems:
    """A batch of planning problems on fixed-shape grids.

    The maps are a table: problems that share a map (the thousands of scenario problems of one
    MovingAI map) share its row, so a batch holds each map once. Generated batches have one map
    per problem and no index (``map_index`` None, no gather).

    Attributes:
      maps: ``bool[M, *S]`` the map table; True = blocked. Cells outside the array count as
        blocked. With ``map_index`` None it has one map per problem (``M = B``).
      start: ``int32[B, nd]`` start cell, same axis order as the maps.
      goal: ``int32[B, nd]`` goal cell.
      extent: ``int32[B, nd]`` original (unpadded) size of each map; equals ``S`` for generated
        maps. Padded cells beyond it are blocked.
      optimal: ``float32[B]`` reference optimal path length in cells from an external source
        (MovingAI scenario files); NaN when unknown.
      resolution: ``float32[B]`` metres per cell (1 for generated and MovingAI maps).
      map_id: ``int32[B]`` index of the map in ``map_names`` (several problems may share a map).
      family_id: ``int32[B]`` index of the map family in ``families``.
      map_index: ``int32[B]`` row of ``maps`` each problem is on, or None (problem ``i`` is on
        ``maps[i]``).
      families: static tuple of family names (``"uniform"``, ``"block"``, ``"street"``, ...).
      map_names: static tuple of map names; ``()`` for generated maps (then ``map_id`` numbers
        the maps of the batch).
    """

    maps: jax.Array
    start: jax.Array
    goal: jax.Array
    extent: jax.Array
    optimal: jax.Array
    resolution: jax.Array
    map_id: jax.Array
    family_id: jax.Array
    map_index: Optional[jax.Array] = None
    families: tuple = struct.field(pytree_node=False, default=())
    map_names: tuple = struct.field(pytree_node=False, default=())

    @property
    def occupancy(self) -> jax.Array:
        """``bool[B, *S]`` each problem's map: ``maps``, or ``maps[map_index]`` (a copy per
        problem) when the maps are shared. Inside ``jit`` the gather is part of the program."""
        if self.map_index is None:
            return self.maps
        return jnp.take(self.maps, self.map_index, axis=0)

    @property
    def batch_size(self) -> int:
        return int(self.start.shape[0])

    @property
    def num_maps(self) -> int:
        """Rows of the map table ``M``."""
        return int(self.maps.shape[0])

    @property
    def shape(self) -> tuple:
        """Spatial shape ``S``."""
        return tuple(self.maps.shape[1:])

    @property
    def ndim(self) -> int:
        """Number of spatial dimensions (2 or 3)."""
        return self.maps.ndim - 1

    def map_of(self, i: int) -> jax.Array:
        """``bool[*S]`` the map of problem ``i`` (no gather of the others)."""
        i = int(i) % self.batch_size
        return self.maps[i if self.map_index is None else int(self.map_index[i])]

    def family_of(self, i: int) -> str:
        return self.families[int(self.family_id[i])] if self.families else ""

    def map_name_of(self, i: int) -> str:
        mid = int(self.map_id[i])
        return self.map_names[mid] if self.map_names else f"map{mid}"

    def __getitem__(self, idx) -> "Problems":
        """Selects problems along the batch axis (an int keeps a batch of one).

        ``idx`` is an int, a slice or an index array. A shared table keeps only the rows the
        selected problems use (outside ``jit``), so a chunk of problems on one map holds one map.
        """
        if isinstance(idx, (int, np.integer)):
            idx = slice(int(idx), int(idx) + 1) if idx != -1 else slice(-1, None)
        per = {name: getattr(self, name)[idx] for name in PER_PROBLEM}
        if self.map_index is None:
            return self.replace(maps=self.maps[idx], **per)
        maps, index = self.maps, self.map_index[idx]
        if not isinstance(index, jax.core.Tracer):
            used, inverse = np.unique(np.asarray(index), return_inverse=True)
            if used.size < maps.shape[0]:
                maps = maps[jnp.asarray(used, jnp.int32)]
                index = jnp.asarray(inverse.reshape(-1), jnp.int32)
        return self.replace(maps=maps, map_index=index, **per)

    def replace_arrays(self, **kw) -> "Problems":
        """``replace`` followed by validation (for map-modification hooks).

        ``occupancy=bool[B, *S]`` is accepted for ``maps`` with one map per problem
        (``map_index`` None).
        """
        if "occupancy" in kw:
            kw["maps"] = kw.pop("occupancy")
            kw["map_index"] = None
        out = self.replace(**kw)
        validate_problems(out)
        return out


@struct.dataclass
class PlanResult:
    """What every planner returns for a batch (success is judged by ``pbjax.eval``).

    Attributes:
      path: ``float32[B, L, nd]`` waypoints in cell coordinates, padded past ``path_len`` by
        repeating the last waypoint.
      path_len: ``int32[B]`` number of valid waypoints; 0 = the planner returned nothing.
      visited: ``bool[B, *S]`` cells expanded or examined, or None when the planner has no
        such notion (the search-space metric is then NaN).
      expansions: ``int32[B]`` node expansions / samples / network steps.
      extras: dict of planner-specific ``[B, ...]`` arrays.
    """

    path: jax.Array
    path_len: jax.Array
    visited: Optional[jax.Array]
    expansions: jax.Array
    extras: dict = struct.field(default_factory=dict)

    @property
    def batch_size(self) -> int:
        return int(self.path.shape[0])


def _err(field: str, msg: str) -> ValueError:
    return ValueError(f"{field}: {msg}")


def _check_dtype(name: str, a: Any, kinds: str, expect: str) -> None:
    dt = np.dtype(a.dtype)
    if dt.kind not in kinds:
        raise TypeError(f"{name}: expected dtype {expect}, got {dt}")


def make_problems(
    occupancy,
    start,
    goal,
    *,
    map_index=None,
    extent=None,
    optimal=None,
    resolution=None,
    map_id=None,
    family_id=None,
    families: Sequence[str] = (),
    map_names: Sequence[str] = (),
    check_free: bool = True,
) -> Problems:
    """Builds and validates a :class:`Problems` batch, filling defaults.

    Args:
      occupancy: ``bool[B, *S]`` one map per problem (True = blocked) or a single ``bool[*S]``
        map; with ``map_index``, the map table ``bool[M, *S]`` (or one ``bool[*S]`` map, a
        table of one).
      start, goal: ``int[B, nd]`` cells, or ``int[nd]``: with a single map, a batch of one is
        made; with a batch of maps (or ``map_index``), the same cells are used on every problem.
        The number of coordinates ``nd`` tells which (a ``[1, 4, 4]`` array is one 2D map in a
        batch when the cells have 2 coordinates, one 3D map when they have 3).
      map_index: ``int[B]`` row of the table each problem is on; None = one map per problem.
      extent: ``int[B, nd]``; default the full shape.
      optimal: ``float[B]``; default NaN.
      resolution: scalar or ``float[B]`` metres per cell; default 1.
      map_id, family_id: ``int[B]``; default ``map_index`` (else ``arange(B)``) and zeros.
      families, map_names: static name tables for ``family_id`` / ``map_id``.
      check_free: also check (on the host) that start and goal lie on free, in-bounds cells of
        their own maps (on the table: no per-problem copies).

    Returns:
      A validated :class:`Problems`.

    Raises:
      ValueError / TypeError naming the offending argument: among others an empty batch, an
      ``extent`` outside ``1 .. S``, a ``resolution`` that is not finite and > 0, a negative
      ``optimal``, a ``family_id`` / ``map_id`` outside its non-empty name table (or
      negative). The value checks read the arrays back to the host; they are skipped under
      ``jit``.
    """
    occ = jnp.asarray(occupancy)
    start = jnp.asarray(start)
    goal = jnp.asarray(goal)
    if map_index is not None:
        map_index = jnp.asarray(map_index)
        if map_index.ndim != 1:
            raise _err("map_index", f"expected int[B], got shape {tuple(map_index.shape)}")
        _check_dtype("map_index", map_index, "iu", "int32")
        map_index = map_index.astype(jnp.int32)
    if start.ndim == 1 and goal.ndim == 1 and start.shape == goal.shape and start.shape[0] in (2, 3):
        nd = start.shape[0]
        if occ.ndim == nd:  # one map
            occ = occ[None]
            b = 1 if map_index is None else map_index.shape[0]
        elif occ.ndim == nd + 1:  # a batch of maps (or problems) sharing one start and goal
            b = occ.shape[0] if map_index is None else map_index.shape[0]
        else:
            axes = "H, W" if nd == 2 else "D, H, W"
            raise _err("occupancy", f"start and goal have {nd} coordinates, so expected one {nd}D map bool[{axes}] "
                       f"or a batch bool[B, {axes}], got shape {occ.shape}")
        start = jnp.broadcast_to(start, (b, nd))
        goal = jnp.broadcast_to(goal, (b, nd))
    elif map_index is not None and start.ndim == 2 and occ.ndim == start.shape[1]:  # one shared map
        occ = occ[None]
    if occ.ndim not in (3, 4):
        raise _err("occupancy", f"expected bool[B, H, W] or bool[B, D, H, W], got shape {occ.shape}")
    if occ.dtype != jnp.bool_:
        raise TypeError(f"occupancy: expected dtype bool (True = blocked), got {occ.dtype}")
    b = occ.shape[0] if map_index is None else map_index.shape[0]
    nd = occ.ndim - 1
    _check_dtype("start", start, "iu", "int32")
    _check_dtype("goal", goal, "iu", "int32")
    start = start.astype(jnp.int32)
    goal = goal.astype(jnp.int32)
    if extent is None:
        extent = jnp.broadcast_to(jnp.asarray(occ.shape[1:], jnp.int32), (b, nd))
    if optimal is None:
        optimal = jnp.full((b,), jnp.nan, jnp.float32)
    if resolution is None:
        resolution = 1.0
    resolution = jnp.broadcast_to(jnp.asarray(resolution, jnp.float32), (b,))
    if map_id is None:
        map_id = jnp.arange(b, dtype=jnp.int32) if map_index is None else map_index
    if family_id is None:
        family_id = jnp.zeros((b,), jnp.int32)
    p = Problems(
        maps=occ,
        start=start,
        goal=goal,
        extent=jnp.asarray(extent, jnp.int32),
        optimal=jnp.asarray(optimal, jnp.float32),
        resolution=resolution,
        map_id=jnp.asarray(map_id, jnp.int32),
        family_id=jnp.asarray(family_id, jnp.int32),
        map_index=map_index,
        families=tuple(families),
        map_names=tuple(map_names),
    )
    validate_problems(p, check_free=check_free)
    if b == 0:
        name = "map_index" if map_index is not None else "start" if start.shape[0] == 0 else "occupancy"
        raise _err(name, "the batch is empty (0 problems); a Problems batch needs at least one problem")
    if not any(isinstance(a, jax.core.Tracer) for a in (p.extent, p.optimal, p.resolution, p.map_id, p.family_id)):
        _check_values(p)
    return p


def _first_bad(name: str, bad: np.ndarray, values: np.ndarray, what: str) -> None:
    """Raises naming ``name``, the first problem where ``bad`` holds, its value and ``what`` was expected."""
    if bad.any():
        i = int(np.argmax(bad.reshape(bad.shape[0], -1).any(axis=1)))
        v = values[i].tolist()
        raise _err(name, f"problem {i}: {v!r} is not {what}")


def _check_values(p: Problems) -> None:
    """The value checks of :func:`make_problems` (on the host): extents within the grid, a
    positive finite resolution, optimal lengths NaN or >= 0, ids inside their name tables."""
    shape = np.asarray(p.shape)
    extent = np.asarray(p.extent)
    _first_bad("extent", (extent < 1) | (extent > shape), extent, f"within 1 .. the grid shape {tuple(int(n) for n in shape)}")
    res = np.asarray(p.resolution)
    _first_bad("resolution", ~(np.isfinite(res) & (res > 0)), res, "a finite number of metres per cell > 0")
    opt = np.asarray(p.optimal)
    _first_bad("optimal", opt < 0, opt, "a length >= 0 (or NaN: unknown)")
    for name, table, what in (("family_id", p.families, "families"), ("map_id", p.map_names, "map_names")):
        ids = np.asarray(getattr(p, name))
        if table:
            _first_bad(name, (ids < 0) | (ids >= len(table)), ids,
                       f"an index into the {len(table)} names of {what} ({', '.join(map(repr, table[:5]))}"
                       f"{', ...' if len(table) > 5 else ''})")
        else:
            _first_bad(name, ids < 0, ids, "an index >= 0")


def validate_problems(p: Problems, *, check_free: bool = False) -> None:
    """Checks shapes and dtypes of a :class:`Problems`; raises naming the wrong field.

    With ``check_free`` it also checks on the host that every ``map_index`` names a row of the
    table and every start and goal is inside the map and on a free cell of its own map (this
    reads the arrays back, so it is not done inside ``jit``; it reads the table, never a copy
    per problem).
    """
    maps = p.maps
    if maps.ndim not in (3, 4):
        raise _err("maps", f"expected bool[M, H, W] or bool[M, D, H, W], got shape {maps.shape}")
    if np.dtype(maps.dtype) != np.bool_:
        raise TypeError(f"maps: expected dtype bool (True = blocked), got {maps.dtype}")
    b, nd = int(p.start.shape[0]), maps.ndim - 1
    if p.map_index is None:
        if maps.shape[0] != b:
            raise _err(
                "occupancy (maps)",
                f"without map_index, expected one map per problem (B={b}, as start has), got {maps.shape[0]}",
            )
    else:
        if tuple(p.map_index.shape) != (b,):
            raise _err("map_index", f"expected shape [B={b}], got {tuple(p.map_index.shape)}")
        _check_dtype("map_index", p.map_index, "iu", "int32")
    for name in ("start", "goal", "extent"):
        a = getattr(p, name)
        if tuple(a.shape) != (b, nd):
            raise _err(name, f"expected shape [B={b}, nd={nd}], got {tuple(a.shape)}")
        _check_dtype(name, a, "iu", "int32")
    for name in ("optimal", "resolution"):
        a = getattr(p, name)
        if tuple(a.shape) != (b,):
            raise _err(name, f"expected shape [B={b}], got {tuple(a.shape)}")
        _check_dtype(name, a, "f", "float32")
    for name in ("map_id", "family_id"):
        a = getattr(p, name)
        if tuple(a.shape) != (b,):
            raise _err(name, f"expected shape [B={b}], got {tuple(a.shape)}")
        _check_dtype(name, a, "iu", "int32")
    if check_free and b > 0:
        maps_np = np.asarray(maps)
        rows = np.arange(b) if p.map_index is None else np.asarray(p.map_index)
        if rows.min() < 0 or rows.max() >= maps_np.shape[0]:
            i = int(np.argmax((rows < 0) | (rows >= maps_np.shape[0])))
            raise _err("map_index", f"problem {i}: row {int(rows[i])} is outside the table of {maps_np.shape[0]} maps")
        shape = np.asarray(maps.shape[1:])
        for name in ("start", "goal"):
            pts = np.asarray(getattr(p, name))
            inside = np.all((pts >= 0) & (pts < shape), axis=1)
            if not inside.all():
                i = int(np.argmin(inside))
                raise _err(name, f"problem {i}: cell {pts[i].tolist()} is outside the map of shape {tuple(int(n) for n in shape)}")
            blocked = maps_np[(rows,) + tuple(pts.T)]
            if blocked.any():
                i = int(np.argmax(blocked))
                raise _err(name, f"problem {i}: cell {pts[i].tolist()} is blocked")


def validate_result(r: PlanResult, problems: Problems) -> None:
    """Checks a planner's :class:`PlanResult` against its problems; raises naming the field."""
    b, nd, s = problems.batch_size, problems.ndim, problems.shape
    if r.path.ndim != 3 or r.path.shape[0] != b or r.path.shape[2] != nd:
        raise _err("path", f"expected float32[B={b}, L, nd={nd}], got shape {tuple(r.path.shape)}")
    _check_dtype("path", r.path, "f", "float32")
    if tuple(r.path_len.shape) != (b,):
        raise _err("path_len", f"expected int32[B={b}], got shape {tuple(r.path_len.shape)}")
    _check_dtype("path_len", r.path_len, "iu", "int32")
    if tuple(r.expansions.shape) != (b,):
        raise _err("expansions", f"expected int32[B={b}], got shape {tuple(r.expansions.shape)}")
    if r.visited is not None:
        if tuple(r.visited.shape) != (b,) + tuple(s):
            raise _err("visited", f"expected bool[B={b}, {', '.join(map(str, s))}], got {tuple(r.visited.shape)}")
        if np.dtype(r.visited.dtype) != np.bool_:
            raise TypeError(f"visited: expected dtype bool, got {r.visited.dtype}")
    for k, v in r.extras.items():
        if getattr(v, "shape", (None,))[0] != b:
            raise _err(f"extras[{k!r}]", f"expected a leading batch axis of {b}")
