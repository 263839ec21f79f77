"""Wall-clock timing of JAX calls, shared by the benchmark runner, the analyses and ``benchmarks/``.

JAX dispatches asynchronously, so every timed call here ends with ``jax.block_until_ready``
on its result: the seconds cover the computation, not just its dispatch.

    out, seconds = timed(planner.plan, key, problems)        # one call (compilation included)
    t = time_calls(lambda: planner.plan(key, problems), 5)   # a warm-up call, then 5 timed ones
    t.first, t.median, t.cpu_median
"""

from __future__ import annotations

import statistics
import time
from typing import Any, Callable, NamedTuple

import jax

__all__ = ["timed", "stopwatch", "Timings", "time_calls", "median_seconds", "time_planner"]


def timed(fn: Callable, *args, **kwargs) -> tuple:
    """``(fn(*args, **kwargs), seconds)``, the seconds measured after ``block_until_ready``."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args, **kwargs))
    return out, time.perf_counter() - t0


class stopwatch:
    """Wall seconds of a ``with`` block: ``with stopwatch() as sw: ...`` then ``sw.seconds``.

    For work that is not one call (block on JAX results inside the block yourself); inside the
    block ``sw.seconds`` is the time so far.
    """

    def __enter__(self) -> "stopwatch":
        self._t0, self._t1 = time.perf_counter(), None
        return self

    def __exit__(self, *exc) -> None:
        self._t1 = time.perf_counter()

    @property
    def seconds(self) -> float:
        return (self._t1 if self._t1 is not None else time.perf_counter()) - self._t0


class Timings(NamedTuple):
    """What :func:`time_calls` measured."""

    first: float  # seconds of the warm-up call (compilation included); NaN without warm-up
    wall: tuple  # wall seconds of each timed call
    cpu: tuple  # process CPU seconds (all threads) of each timed call
    out: Any  # the result of the last call

    @property
    def median(self) -> float:
        return statistics.median(self.wall)

    @property
    def min(self) -> float:
        return min(self.wall)

    @property
    def cpu_median(self) -> float:
        """Median CPU seconds: less disturbed than wall time when other jobs share the machine."""
        return statistics.median(self.cpu)


def time_calls(fn: Callable, repeats: int = 3, *, warmup: bool = True, index: bool = False) -> Timings:
    """Times ``repeats`` calls of ``fn`` (each to ``block_until_ready``), after one warm-up call.

    Args:
      fn: the work; called as ``fn()``, or ``fn(i)`` for the ``i``-th timed call with ``index``
        (e.g. to fold ``i`` into a key so every call gets new data).
      repeats: timed calls (at least 1).
      warmup: make one untimed-in-the-statistics first call (its seconds are ``first``), so
        compilation stays out of ``wall`` and ``cpu``.
      index: pass the call's index to ``fn``.
    """
    if int(repeats) < 1:
        raise ValueError(f"repeats: must be at least 1, got {repeats}")
    call = fn if index else (lambda i: fn())
    first, out = float("nan"), None
    if warmup:
        out, first = timed(call, int(repeats))  # an index no timed call uses
    wall, cpu = [], []
    for i in range(int(repeats)):
        c0 = time.process_time()
        out, s = timed(call, i)
        cpu.append(time.process_time() - c0)
        wall.append(s)
    return Timings(first, tuple(wall), tuple(cpu), out)


def median_seconds(fn: Callable, repeats: int = 3) -> float:
    """Median wall seconds of ``fn()`` over ``repeats`` calls, each to ``block_until_ready``
    (no warm-up: call it once first to keep compilation out)."""
    return time_calls(fn, repeats, warmup=False).median


def time_planner(planner, key, problems, *, repeats: int = 3) -> float:
    """Median seconds of a bare ``planner.plan`` call after ``block_until_ready`` (after a warm-up)."""
    return time_calls(lambda: planner.plan(key, problems), repeats).median
