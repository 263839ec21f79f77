"""Core pytree types shared by maps, planners, networks and evaluation.

Both types are frozen ``flax.struct`` dataclasses and every array carries a leading batch axis
``B``. The spatial shape ``S`` is ``(H, W)`` in 2D and ``(D, H, W)`` in 3D; coordinates are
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


@struct.dataclass
class Problems:
    """A batch of planning problems on fixed-shape grids.

    Attributes:
      occupancy: ``bool[B, *S]``; True = blocked. Cells outside the array count as blocked.
      start: ``int32[B, nd]`` start cell, same axis order as ``occupancy``.
      goal: ``int32[B, nd]`` goal cell.
      extent: ``int32[B, nd]`` original (unpadded) size of each map; equals ``S`` for generated
        maps. Padded cells beyond it are blocked.
      optimal: ``float32[B]`` reference optimal path length in cells from an external source
        (MovingAI scenario files); NaN when unknown.
      resolution: ``float32[B]`` metres per cell (1 for generated and MovingAI maps).
      map_id: ``int32[B]`` index of the map in ``map_names`` (several problems may share a map).
      family_id: ``int32[B]`` index of the map family in ``families``.
      families: static tuple of family names (``"uniform"``, ``"block"``, ``"street"``, ...).
      map_names: static tuple of map names; ``()`` for generated maps (then ``map_id`` numbers
        the maps of the batch).
    """

    occupancy: jax.Array
    start: jax.Array
    goal: jax.Array
    extent: jax.Array
    optimal: jax.Array
    resolution: jax.Array
    map_id: jax.Array
    family_id: jax.Array
    families: tuple = struct.field(pytree_node=False, default=())
    map_names: tuple = struct.field(pytree_node=False, default=())

    @property
    def batch_size(self) -> int:
        return int(self.occupancy.shape[0])

    @property
    def shape(self) -> tuple:
        """Spatial shape ``S``."""
        return tuple(self.occupancy.shape[1:])

    @property
    def ndim(self) -> int:
        """Number of spatial dimensions (2 or 3)."""
        return self.occupancy.ndim - 1

    def family_of(self, i: int) -> str:
        return self.families[int(self.family_id[i])] if self.families else ""

    def map_name_of(self, i: int) -> str:
        mid = int(self.map_id[i])
        return self.map_names[mid] if self.map_names else f"map{mid}"

    def __getitem__(self, idx) -> "Problems":
        """Select problems along the batch axis (an int keeps a batch of one)."""
        if isinstance(idx, (int, np.integer)):
            idx = slice(int(idx), int(idx) + 1) if idx != -1 else slice(-1, None)
        return jax.tree_util.tree_map(lambda a: a[idx], self)

    def replace_arrays(self, **kw) -> "Problems":
        """``replace`` followed by validation (for map-modification hooks)."""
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
      occupancy: ``bool[B, *S]`` (True = blocked) or a single ``bool[*S]`` map.
      start, goal: ``int[B, nd]`` cells, or ``int[nd]``: with a single map, a batch of one is
        made; with a batch of maps, the same cells are used on every map. The number of
        coordinates ``nd`` tells which (a ``[1, 4, 4]`` array is one 2D map in a batch when
        the cells have 2 coordinates, one 3D map when they have 3).
      extent: ``int[B, nd]``; default the full shape.
      optimal: ``float[B]``; default NaN.
      resolution: scalar or ``float[B]`` metres per cell; default 1.
      map_id, family_id: ``int[B]``; default ``arange(B)`` and zeros.
      families, map_names: static name tables for ``family_id`` / ``map_id``.
      check_free: also check (on the host) that start and goal lie on free, in-bounds cells.

    Returns:
      A validated :class:`Problems`.

    Raises:
      ValueError / TypeError naming the offending argument.
    """
    occ = jnp.asarray(occupancy)
    start = jnp.asarray(start)
    goal = jnp.asarray(goal)
    if start.ndim == 1 and goal.ndim == 1 and start.shape == goal.shape and start.shape[0] in (2, 3):
        nd = start.shape[0]
        if occ.ndim == nd:  # one map
            occ, start, goal = occ[None], start[None], goal[None]
        elif occ.ndim == nd + 1:  # a batch of maps sharing one start and goal
            start = jnp.broadcast_to(start, (occ.shape[0], nd))
            goal = jnp.broadcast_to(goal, (occ.shape[0], nd))
        else:
            axes = "H, W" if nd == 2 else "D, H, W"
            raise _err("occupancy", f"start and goal have {nd} coordinates, so expected one {nd}D map bool[{axes}] "
                       f"or a batch bool[B, {axes}], got shape {occ.shape}")
    if occ.ndim not in (3, 4):
        raise _err("occupancy", f"expected bool[B, H, W] or bool[B, D, H, W], got shape {occ.shape}")
    if occ.dtype != jnp.bool_:
        raise TypeError(f"occupancy: expected dtype bool (True = blocked), got {occ.dtype}")
    b, nd = occ.shape[0], occ.ndim - 1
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
        map_id = jnp.arange(b, dtype=jnp.int32)
    if family_id is None:
        family_id = jnp.zeros((b,), jnp.int32)
    p = Problems(
        occupancy=occ,
        start=start,
        goal=goal,
        extent=jnp.asarray(extent, jnp.int32),
        optimal=jnp.asarray(optimal, jnp.float32),
        resolution=resolution,
        map_id=jnp.asarray(map_id, jnp.int32),
        family_id=jnp.asarray(family_id, jnp.int32),
        families=tuple(families),
        map_names=tuple(map_names),
    )
    validate_problems(p, check_free=check_free)
    return p


def validate_problems(p: Problems, *, check_free: bool = False) -> None:
    """Checks shapes and dtypes of a :class:`Problems`; raises naming the wrong field.

    With ``check_free`` it also checks on the host that every start and goal is inside the map
    and on a free cell (this reads the arrays back, so it is not done inside ``jit``).
    """
    occ = p.occupancy
    if occ.ndim not in (3, 4):
        raise _err("occupancy", f"expected bool[B, H, W] or bool[B, D, H, W], got shape {occ.shape}")
    if np.dtype(occ.dtype) != np.bool_:
        raise TypeError(f"occupancy: expected dtype bool (True = blocked), got {occ.dtype}")
    b, nd = occ.shape[0], occ.ndim - 1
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
        occ_np = np.asarray(occ)
        shape = np.asarray(occ.shape[1:])
        for name in ("start", "goal"):
            pts = np.asarray(getattr(p, name))
            inside = np.all((pts >= 0) & (pts < shape), axis=1)
            if not inside.all():
                i = int(np.argmin(inside))
                raise _err(name, f"problem {i}: cell {pts[i].tolist()} is outside the map of shape {tuple(int(n) for n in shape)}")
            blocked = occ_np[(np.arange(b),) + tuple(pts.T)]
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
