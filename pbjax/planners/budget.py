"""Memory budget of a planner call: how many problems of a batch to plan at once.

A grid planner's kernel holds its search state for every problem of the batch at once, about
``B x cells x`` a few tens of bytes: 12 problems on a 255 x 390 x 896 voxel map would need tens
of GB. :func:`chunk_size` finds the largest chunk of a batch whose compiled kernel fits a
budget, from XLA's memory analysis of the kernel compiled for one problem (arguments, outputs
and temporaries), and :class:`pbjax.planners.common.GridPlanner` then plans the batch chunk
after chunk inside one computation (``lax.map``), so only one chunk's search state is alive.

The budget, in MB: the planner's ``memory_budget_mb`` when set (``make(name,
memory_budget_mb=...)``), else ``$PBJAX_MEMORY_BUDGET_MB``, else half of the memory the system
has available now (``MemAvailable`` of ``/proc/meminfo``). When one problem alone does not fit,
:class:`MemoryBudgetError` says so before anything is allocated.
"""

from __future__ import annotations

import math
import os
from typing import Callable, Optional

import jax
import numpy as np

__all__ = ["MemoryBudgetError", "default_budget_mb", "resolve_budget_mb", "compiled_mb", "chunk_size"]

_MB = float(1 << 20)
#: XLA's memory analysis of the one-problem kernel, times this, is the memory one more problem
#: of a chunk costs: on the Warframe map A1 (89 M cells) the JAX A* in chunks of 2 peaked at
#: 9.3 GB resident against an analysed 4.4 GB (while-loop buffers, the runtime's own copies).
SAFETY = 2.0
#: A batch whose bound ``B x cells x`` this many bytes fits the budget is planned whole with
#: no memory analysis (the grid kernels use well under it per cell).
CHEAP_BYTES_PER_CELL = 64


class MemoryBudgetError(MemoryError):
    """One problem of a batch needs more memory than the planner's budget."""


def default_budget_mb() -> float:
    """``$PBJAX_MEMORY_BUDGET_MB``, else half of ``MemAvailable`` (else of physical memory)."""
    env = os.environ.get("PBJAX_MEMORY_BUDGET_MB")
    if env:
        try:
            value = float(env)
        except ValueError:
            raise ValueError(f"PBJAX_MEMORY_BUDGET_MB: expected a number of MB, got {env!r}") from None
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"PBJAX_MEMORY_BUDGET_MB: must be a positive number of MB, got {env!r}")
        return value
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024 / 2
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / _MB / 2
    except (ValueError, OSError, AttributeError):
        return 4096.0


def resolve_budget_mb(budget_mb: Optional[float], *, where: str = "memory_budget_mb") -> float:
    """``budget_mb`` checked (a positive number), or :func:`default_budget_mb` when None."""
    if budget_mb is None:
        return default_budget_mb()
    if isinstance(budget_mb, bool) or not isinstance(budget_mb, (int, float)) or not (budget_mb > 0 and math.isfinite(budget_mb)):
        raise ValueError(f"{where}: must be a positive number of MB or None, got {budget_mb!r}")
    return float(budget_mb)


def compiled_mb(executable) -> float:
    """Arguments + outputs + temporaries (less aliased buffers) of a compiled executable, in
    MB; NaN where the backend has no memory analysis."""
    try:
        m = executable.memory_analysis()
    except Exception:  # noqa: BLE001 - not every backend implements it
        return float("nan")
    if m is None:
        return float("nan")
    total = m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes - m.alias_size_in_bytes
    return total / _MB


def chunk_size(
    name: str,
    batch: int,
    shape: tuple,
    budget_mb: float,
    per_problem_mb: Callable[[], float],
    per_problem_out_mb: Callable[[], float],
) -> int:
    """The most problems of a batch of ``batch`` on maps of ``shape`` to plan at once.

    Args:
      name: the planner, for the error message.
      batch: ``B``.
      shape: spatial map shape ``S``.
      budget_mb: the budget.
      per_problem_mb: the kernel's compiled memory for a batch of one (called only when the
        cheap bound ``B x cells x`` :data:`CHEAP_BYTES_PER_CELL` bytes exceeds the budget);
        each problem of a chunk is counted at :data:`SAFETY` times it.
      per_problem_out_mb: the kernel's output size for one problem (kept for the whole batch).

    Raises:
      MemoryBudgetError: one problem alone does not fit, with the sizes.
    """
    cells = int(np.prod(shape))
    if batch * cells * CHEAP_BYTES_PER_CELL / _MB <= budget_mb:
        return batch
    one = per_problem_mb() * SAFETY
    if not math.isfinite(one):  # no memory analysis: the cheap bound
        one = cells * CHEAP_BYTES_PER_CELL / _MB
    outputs = batch * per_problem_out_mb()
    room = budget_mb - outputs
    if one > room:
        size = "x".join(map(str, shape))
        raise MemoryBudgetError(
            f"{name}: one problem on a {size} map needs about {one:.0f} MB (and the batch's {batch} results "
            f"{outputs:.0f} MB), more than the memory budget of {budget_mb:.0f} MB; raise it with "
            f"make({name!r}, memory_budget_mb=...) or $PBJAX_MEMORY_BUDGET_MB, or plan fewer problems at once"
        )
    return int(max(1, min(batch, room // one)))


def output_mb(shapes) -> float:
    """Total size in MB of a pytree of ``jax.ShapeDtypeStruct``."""
    return sum(int(np.prod(s.shape)) * np.dtype(s.dtype).itemsize for s in jax.tree.leaves(shapes)) / _MB
