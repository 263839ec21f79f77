"""Shared pieces of the JAX grid planners: a planner object around a batched kernel.

A grid planner is a *kernel* - a pure function of arrays, compiled once per shape - plus the
movement model and static options it was made with. :class:`GridPlanner` turns such a kernel
into the planner interface of DESIGN.md §4 (``plan(key, problems) -> PlanResult``): it checks
the problems, resolves the movement model for their dimension, picks the path buffer length,
calls the kernel and wraps its outputs. A new grid planner therefore only writes its kernel::

    @functools.partial(jax.jit, static_argnames=("movement", "max_len"))
    def my_kernel(occupancy, start, goal, *, movement, max_len):
        ...  # shapes depend only on occupancy.shape and max_len
        return KernelOutput(path=..., path_len=..., visited=..., expansions=..., extras={})

    @register("mine")
    def make_my_planner(movement=None, max_path_len=None):
        return make_grid_planner("mine", my_kernel, movement, max_path_len)

(``movement`` reaches the kernel with a concrete connectivity, :meth:`MovementModel.resolve`;
further static options go in ``options`` and reach it as keywords.)

Helpers for kernels: :func:`reverse_paths` (a descent from the goal, reversed to run from the
start) and :func:`resolve_max_len`.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
from jax import lax

from pbjax.grid.field import default_max_len
from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.planners.budget import chunk_size, compiled_mb, output_mb, resolve_budget_mb
from pbjax.types import PlanResult, Problems, validate_problems

__all__ = ["KernelOutput", "GridPlanner", "make_grid_planner", "reverse_paths", "resolve_max_len"]


class KernelOutput(NamedTuple):
    """What a grid-planner kernel returns (all with leading batch axis ``B``).

    Attributes:
      path: ``[B, L, nd]`` cells from start to goal, padded by repeating the last cell.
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


def resolve_max_len(max_path_len: Optional[int], shape, default: Callable[[tuple], int] = default_max_len) -> int:
    """The path buffer length ``L``: ``max_path_len`` if given, else ``default(shape)``
    (:func:`pbjax.grid.field.default_max_len` unless told otherwise)."""
    if max_path_len is None:
        return int(default(tuple(shape)))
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


@dataclasses.dataclass(frozen=True)
class GridPlanner:
    """A planner made of a batched, jit-compiled kernel, its movement model and static options.

    Attributes:
      name: registry name.
      kernel: ``kernel(occupancy, start, goal, *, movement, max_len, **options) -> KernelOutput``,
        jit-compiled with every keyword static (so it compiles once per shape and options).
      movement: the movement model its paths follow; ``connectivity=None`` is resolved per
        batch (8 in 2D, 26 in 3D), so one planner object serves 2D and 3D problems.
      max_path_len: path buffer length ``L``; None = ``default_len(S)``.
      options: further static keyword options of the kernel (e.g. ``lanes``), shown in the repr.
      default_len: ``L`` when ``max_path_len`` is None, from the spatial shape ``S``.
      dims: the spatial dimensions the planner supports.
      memory_budget_mb: the most memory one call may use, in MB (None = the default of
        :mod:`pbjax.planners.budget`); a batch that would need more is planned in chunks.
    """

    name: str
    kernel: Callable[..., KernelOutput]
    movement: MovementModel = MOVINGAI
    max_path_len: Optional[int] = None
    options: dict = dataclasses.field(default_factory=dict)
    default_len: Callable[[tuple], int] = default_max_len
    dims: tuple = (2, 3)
    memory_budget_mb: Optional[float] = None

    def plan(self, key: jax.Array, problems: Problems) -> PlanResult:
        """Plans every problem of the batch (deterministic: ``key`` is ignored).

        Args:
          key: PRNG key (unused; kept for the common interface).
          problems: a batch of ``B`` problems on ``bool[B, *S]`` maps.

        Returns:
          ``PlanResult`` with ``path: float32[B, L, nd]`` (integer cells), ``path_len``,
          ``visited``, ``expansions`` and the kernel's extras.

        A batch whose search state would exceed the memory budget is planned chunk after
        chunk inside the same computation (same results, one chunk's state alive at a time).

        Raises:
          ValueError: a map dimension the planner does not support (naming the planner), or
            a connectivity that does not fit it (naming ``connectivity``).
          pbjax.planners.budget.MemoryBudgetError: one problem alone exceeds the budget
            (raised before anything is allocated).
        """
        del key
        if problems.ndim not in self.dims:
            dims = " and ".join(f"{d}D" for d in self.dims)
            raise ValueError(f"{self.name}: only {dims} maps are supported, got a {problems.ndim}D map")
        validate_problems(problems)
        kw = self.kernel_options(problems)
        c = self.chunk_size(problems)
        if c >= problems.batch_size:
            out = self.kernel(problems.occupancy, problems.start, problems.goal, **kw)
        else:
            out = self._plan_chunks(problems, c, kw)
        return PlanResult(
            path=out.path.astype(jnp.float32),
            path_len=out.path_len.astype(jnp.int32),
            visited=out.visited,
            expansions=out.expansions.astype(jnp.int32),
            extras=dict(out.extras),
        )

    def kernel_options(self, problems: Problems) -> dict:
        """The static keywords the kernel gets for ``problems``: the movement model resolved
        for their dimension, the path buffer length ``max_len`` and the options."""
        movement = self.movement.resolve(problems.ndim)
        L = resolve_max_len(self.max_path_len, problems.shape, self.default_len)
        return dict(movement=movement, max_len=L, **self.options)

    def problem_memory_mb(self, problems: Problems) -> tuple:
        """``(compiled, outputs)``: the kernel's compiled memory (arguments, outputs and
        temporaries; XLA's memory analysis, nothing allocated) and its output size, in MB, for
        one problem of the shape of ``problems``."""
        shape = tuple(problems.shape)
        one = (
            jax.ShapeDtypeStruct((1,) + shape, jnp.bool_),
            jax.ShapeDtypeStruct((1, problems.ndim), problems.start.dtype),
            jax.ShapeDtypeStruct((1, problems.ndim), problems.goal.dtype),
        )
        key = tuple(sorted(self.kernel_options(problems).items()))
        return _one_problem_mb(self.kernel, one, key), _one_problem_out_mb(self.kernel, one, key)

    def chunk_size(self, problems: Problems) -> int:
        """How many of ``problems`` one kernel call plans under the memory budget (static: it
        depends on the shapes only; :func:`pbjax.planners.budget.chunk_size`)."""
        budget = resolve_budget_mb(self.memory_budget_mb, where=f"planner {self.name!r}: memory_budget_mb")
        return chunk_size(self.name, problems.batch_size, tuple(problems.shape), budget,
                          lambda: self.problem_memory_mb(problems)[0],
                          lambda: self.problem_memory_mb(problems)[1])

    def _plan_chunks(self, problems: Problems, c: int, kw: dict) -> KernelOutput:
        """The kernel over chunks of ``c`` problems in sequence (``lax.map``); the last chunk is
        padded with copies of the last problem. Each chunk gathers its own maps from the table."""
        b, nd = problems.batch_size, problems.ndim
        n = -(-b // c)
        idx = jnp.minimum(jnp.arange(n * c), b - 1)
        rows = idx if problems.map_index is None else problems.map_index[idx]
        maps = problems.maps

        def one_chunk(x):
            r, s, g = x
            return self.kernel(maps[r], s, g, **kw)

        xs = (rows.reshape(n, c), problems.start[idx].reshape(n, c, nd), problems.goal[idx].reshape(n, c, nd))
        out = lax.map(one_chunk, xs)
        return jax.tree.map(lambda a: a.reshape((n * c,) + a.shape[2:])[:b], out)

    def __hash__(self) -> int:  # options is a dict; its values are hashable static options
        opts = tuple(sorted(self.options.items()))
        return hash((self.name, self.kernel, self.movement, self.max_path_len, opts, self.default_len, self.dims,
                     self.memory_budget_mb))

    def __repr__(self) -> str:
        opts = "".join(f", {k}={v!r}" for k, v in self.options.items())
        return f"{type(self).__name__}({self.name!r}, movement={self.movement!r}, max_path_len={self.max_path_len!r}{opts})"


@functools.lru_cache(maxsize=64)
def _one_problem_mb(kernel, one, key) -> float:
    """Compiled memory (MB) of ``kernel`` for a batch of one (AOT: nothing is allocated)."""
    fn = jax.jit(functools.partial(kernel, **dict(key)))
    return compiled_mb(fn.lower(*one).compile())


@functools.lru_cache(maxsize=64)
def _one_problem_out_mb(kernel, one, key) -> float:
    """Output size (MB) of ``kernel`` for one problem."""
    return output_mb(jax.eval_shape(functools.partial(kernel, **dict(key)), *one))


def make_grid_planner(
    name: str,
    kernel: Callable[..., KernelOutput],
    movement: MovementModel | None = None,
    max_path_len: Optional[int] = None,
    *,
    options: dict | None = None,
    default_len: Callable[[tuple], int] = default_max_len,
    dims: tuple = (2, 3),
) -> GridPlanner:
    """A :class:`GridPlanner`, with its arguments checked now rather than at plan time.

    Args:
      name: registry name.
      kernel: ``kernel(occupancy, start, goal, *, movement, max_len, **options)``.
      movement: a :class:`pbjax.moves.MovementModel` (or a dict of its fields); None = MovingAI.
      max_path_len: path buffer length ``L`` (None = ``default_len(S)``).
      options: further static keyword options for the kernel (hashable values).
      default_len: ``L`` when ``max_path_len`` is None.
      dims: supported spatial dimensions.

    Raises:
      ValueError / TypeError: a bad movement-model field or ``max_path_len``, naming it.
    """
    movement = as_movement(movement, where=f"planner {name!r}: movement")
    if max_path_len is not None:
        max_path_len = resolve_max_len(max_path_len, (1,))  # validates
    return GridPlanner(name, kernel, movement, max_path_len, dict(options or {}), default_len, tuple(dims))
