"""Shared pieces of the JAX grid planners: a planner object around a batched kernel.

A grid planner is a *kernel* - a pure function of arrays, compiled once per shape - plus the
static options it was made with. :class:`GridPlanner` turns such a kernel into the planner
interface of DESIGN.md §4 (``plan(key, problems) -> PlanResult``): it checks the problems, picks
the path buffer length, calls the kernel and wraps its outputs. A new grid planner therefore
only writes its kernel::

    def my_kernel(occupancy, start, goal, *, max_len):
        ...  # jit-compiled; shapes depend only on occupancy.shape and max_len
        return KernelOutput(path=..., path_len=..., visited=..., expansions=..., extras={})

    @register("mine")
    def make_my_planner(connectivity=None, corner_cutting=False, max_path_len=None):
        return make_grid_planner("mine", my_kernel, connectivity, corner_cutting, max_path_len)

(``my_kernel`` then also takes the static ``connectivity`` and ``corner_cutting``.)

Helpers for kernels: :func:`reverse_paths` (a descent from the goal, reversed to run from the
start) and :func:`gather_cells` (field values at one cell per map).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp

from pbjax.moves import check_connectivity
from pbjax.planners.field import default_max_len
from pbjax.types import PlanResult, Problems, validate_problems

__all__ = ["KernelOutput", "GridPlanner", "make_grid_planner", "reverse_paths", "gather_cells", "resolve_max_len"]


class KernelOutput(NamedTuple):
    """What a grid-planner kernel returns (all with leading batch axis ``B``).

    Attributes:
      path: ``int32[B, L, nd]`` cells from start to goal, padded by repeating the last cell.
      path_len: ``int32[B]`` valid cells; 0 when no path was found or it did not fit.
      visited: ``bool[B, *S]`` cells the planner expanded, or None.
      expansions: ``int32[B]`` expansion count.
      extras: dict of ``[B, ...]`` arrays (e.g. ``truncated: bool[B]``).
    """

    path: jax.Array
    path_len: jax.Array
    visited: Optional[jax.Array]
    expansions: jax.Array
    extras: dict


def resolve_max_len(max_path_len: Optional[int], shape) -> int:
    """The path buffer length ``L``: ``max_path_len`` if given, else :func:`default_max_len`."""
    if max_path_len is None:
        return default_max_len(shape)
    if int(max_path_len) < 1:
        raise ValueError(f"max_path_len: must be a positive number of waypoints, got {max_path_len!r}")
    return int(max_path_len)


def reverse_paths(path: jax.Array, path_len: jax.Array) -> jax.Array:
    """Reverses the first ``path_len`` waypoints of each path, keeping the padding rule.

    Args:
      path: ``[B, L, nd]`` paths padded past ``path_len`` by repeating the last waypoint.
      path_len: ``int32[B]``.

    Returns:
      ``[B, L, nd]``: waypoint ``i < path_len`` is the old ``path_len - 1 - i``; later ones
      repeat the new last waypoint (the old first). Empty paths stay as they are.
    """
    L = path.shape[1]
    i = jnp.arange(L)[None, :]
    n = path_len[:, None]
    src = jnp.where(n > 0, jnp.maximum(n - 1 - i, 0), i)
    return jnp.take_along_axis(path, src[..., None], axis=1)


def gather_cells(values: jax.Array, cells: jax.Array) -> jax.Array:
    """``values[b, cells[b]]`` for each map: ``values: [B, *S]``, ``cells: int32[B, nd]`` -> ``[B]``."""
    b = values.shape[0]
    return values[(jnp.arange(b),) + tuple(cells.T)]


@dataclasses.dataclass(frozen=True)
class GridPlanner:
    """A planner made of a batched, jit-compiled kernel and its static options.

    Attributes:
      name: registry name.
      kernel: ``kernel(occupancy, start, goal, *, max_len) -> KernelOutput``, jit-compiled with
        ``max_len`` static (so it compiles once per (shape, L)).
      max_path_len: path buffer length ``L``; None = :func:`pbjax.planners.field.default_max_len`.
      options: the static options, for display and provenance.
    """

    name: str
    kernel: Callable[..., KernelOutput]
    max_path_len: Optional[int] = None
    options: dict = dataclasses.field(default_factory=dict)

    def plan(self, key: jax.Array, problems: Problems) -> PlanResult:
        """Plans every problem of the batch (deterministic: ``key`` is ignored).

        Args:
          key: PRNG key (unused; kept for the common interface).
          problems: a batch of ``B`` problems on ``bool[B, *S]`` maps.

        Returns:
          ``PlanResult`` with ``path: float32[B, L, nd]`` (integer cells), ``path_len``,
          ``visited``, ``expansions`` and the kernel's extras. Unreachable goals give
          ``path_len`` 0; a path longer than ``L`` gives ``path_len`` 0 and
          ``extras["truncated"]`` True.
        """
        del key
        validate_problems(problems)
        L = resolve_max_len(self.max_path_len, problems.shape)
        out = self.kernel(problems.occupancy, problems.start, problems.goal, max_len=L)
        return PlanResult(
            path=out.path.astype(jnp.float32),
            path_len=out.path_len.astype(jnp.int32),
            visited=out.visited,
            expansions=out.expansions.astype(jnp.int32),
            extras=dict(out.extras),
        )

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.options.items())
        return f"{type(self).__name__}({self.name!r}, {opts}, max_path_len={self.max_path_len!r})"


def make_grid_planner(
    name: str,
    kernel: Callable[..., KernelOutput],
    connectivity: Optional[int] = None,
    corner_cutting: bool = False,
    max_path_len: Optional[int] = None,
) -> GridPlanner:
    """A :class:`GridPlanner` for a kernel that takes the movement model as static options.

    Args:
      name: registry name.
      kernel: ``kernel(occupancy, start, goal, *, connectivity, corner_cutting, max_len)``.
      connectivity: 4/8 (2D) or 6/18/26 (3D); None = the dimension's default (8 / 26),
        resolved per batch, so one planner object serves 2D and 3D problems.
      corner_cutting: allow diagonal moves past blocked cells.
      max_path_len: path buffer length ``L`` (None = :func:`resolve_max_len`'s default).

    Raises:
      ValueError: an impossible connectivity (at once), or one that does not fit the
        problems' dimension (at plan time), naming ``connectivity``.
    """
    if connectivity is not None and connectivity not in (4, 8, 6, 18, 26):
        raise ValueError(f"connectivity: must be 4 or 8 (2D) or 6, 18 or 26 (3D), got {connectivity!r}")
    if max_path_len is not None:
        resolve_max_len(max_path_len, (1,))  # validates

    def run(occupancy, start, goal, *, max_len):
        conn = check_connectivity(occupancy.ndim - 1, connectivity)
        return kernel(occupancy, start, goal, connectivity=conn, corner_cutting=bool(corner_cutting), max_len=max_len)

    opts = dict(connectivity=connectivity, corner_cutting=bool(corner_cutting))
    return GridPlanner(name, run, max_path_len=max_path_len, options=opts)
