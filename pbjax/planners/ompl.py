"""OMPL on the side path: one adapter for every geometric planner the installed OMPL exposes.

``make("rrt_connect", time_limit=1.0, range=8.0).plan(key, problems) -> PlanResult``, the same
result type as the JAX planners. Each problem is solved on the CPU by OMPL 2 (nanobind
bindings) in a ``RealVectorStateSpace(nd)`` over the grid's extent, ``[-0.5, extent - 0.5]``
per axis, in continuous cell coordinates of the same axis order as ``Problems``
(``(row, col)`` / ``(z, row, col)``).

Collision checking is exact for grid obstacles (:mod:`pbjax.planners._grid`): the state
validity checker is an O(1) cell lookup and the motion validator walks every cell a segment
touches, so every returned segment is legal under DESIGN.md §3 (OMPL's default motion check
samples at a resolution and clips obstacle corners).

Behaviour, per problem:

- Termination: a budget of ``max_iterations`` collision checks (state validity plus motion
  checks; one motion check per iteration for RRT, so for the RRT family it is about the
  iteration count) and a ``time_limit`` in seconds, whichever comes first. The budget is the
  bound that normally ends a failing solve, so a seed gives the same result however loaded
  the machine is: by default (``max_iterations="auto"``) it is the planner's entry of
  :data:`DEFAULT_MAX_ITERATIONS` (about 0.3-1 s of solving on one idle core for a 64x64 map,
  up to about 4x that for 3D or 512x512 maps), and ``time_limit`` (default
  :data:`DEFAULT_TIME_LIMIT`, 10 s) is a looser safety bound. ``max_iterations=None`` leaves
  the clock alone (not reproducible under load). ``extras["iterations"]`` records the checks
  made; ``extras["hit_max_iterations"]`` / ``extras["hit_time_limit"]`` say which bound ended
  the solve (neither: the planner stopped by itself, at its first solution in
  ``mode="first"`` or out of work, as FMT* and sPRM are after their samples).
- ``mode="first"`` stops at the first exact solution (anytime planners such as RRT*, BIT*,
  PRM get a cost threshold of +inf, so any solution satisfies them); ``mode="full"`` keeps
  improving until the limit.
- Success is judged by ``pbjax.eval`` (path ending within 0.5 cell of the goal). An exact
  solution ends within ``goal_threshold`` (< 0.5) of the goal and is extended to the goal
  itself when that last segment is free. An *approximate* solution is returned as it is
  (``extras["approximate"]`` True): it ends farther than 0.5 cell from the goal, so eval counts
  a failure and reads the distance left from its last point. No solution at all gives
  ``path_len == 0``, the path padded with the start.
- Every path is re-checked in the worker (``extras["path_checked"]``: all segments free) and
  ``extras["exact"]`` is True only for a checked path from the start to within
  ``goal_threshold`` of the goal; ``extras["status"]`` keeps OMPL's own claim. (OMPL 2.0.1's
  AORRTC returns ``[goal, goal]`` as an exact solution when start and goal see each other.)
- ``simplify`` runs OMPL's path simplifier (exact motion checks) and ``interpolate`` inserts
  states along the path; both are recorded in ``extras``.
- ``visited``: the cells touched by the vertices and edges of the tree or roadmap;
  ``expansions``: the number of planner-data vertices. For RRT, RRT-Connect and PRM the tree or
  roadmap is recorded from the collision callbacks while the planner runs (each of them adds
  an edge exactly for every motion check that succeeds, and PRM a milestone for every valid
  sample; a test checks the record against the planner data), which avoids exporting the
  planner data (up to a third of the solve time). PRM's planner data leaves out isolated
  milestones; the record counts them. Every other planner, or
  ``search_space="planner_data"``, reads ``getPlannerData``. For AORRTC (exports no planner
  data) and BIT* (reading it leaks the space information in OMPL 2.0.1) ``visited`` is None,
  so the search-space metric is NaN, expansions are 0 and ``extras["has_planner_data"]`` is
  False.
- Trace (``trace=True``, off by default; :mod:`pbjax.planners.trace`): the tree or roadmap as
  ``trace_points`` / ``trace_parent`` / ``trace_len``, one entry per vertex with the index of
  the vertex it was connected from (:func:`pbjax.planners._ompl_worker.tree_trace`): in the
  order the planner added them for RRT, RRT-Connect and PRM (the recorded tree), by planner-data
  vertex otherwise (OMPL numbers a tree's vertices about in insertion order; a roadmap's edges
  to known vertices repeat their end).
- Memory: ``extras["peak_memory_mb"]`` is the C heap the solve holds when it returns, with
  the planner's tree or roadmap still alive (glibc ``mallinfo2``, measured in the worker
  around each problem; see :mod:`pbjax.planners._ompl_worker`); ``extras["memory_measured"]``
  is False where ``mallinfo2`` is missing and the figure is an estimate from the vertex count.

Seeds and determinism: problem ``i`` gets the OMPL seed ``fold_in(key, i)`` (32 bits, never
0), recorded in ``extras["seed"]``. OMPL's seed is process-global: ``RNG::setSeed`` reseeds
the generator from which every new OMPL random generator takes its seed. The adapter calls it
in the worker immediately before building problem ``i``'s space, planner and samplers, and a
problem is solved start to finish by one process, so its random stream depends on its seed
only, whichever worker runs it and whatever ran there before. Same seed gives the same path
whenever the run is not cut by the clock (``extras["hit_time_limit"]`` False), which the
default iteration budget ensures. OMPL's own ``PRM::solve`` (PRM, PRM*) is not reproducible
(a second thread polls for a solution every millisecond while the roadmap grows, and growth
alternates with random-walk expansion by wall-clock time), so the adapter grows those
roadmaps itself in one thread, by sampling only, and stops after the milestone that joins the
start's and the goal's components (``mode="first"``) or at the budget; the path is the
shortest start-goal path on the roadmap (see ``_ompl_worker._grow_roadmap``).

Parallelism: problems are sent in chunks to a :class:`concurrent.futures.Executor`: the one
given to ``plan(..., executor=)`` or ``make(..., executor=)``, else a process pool over
``workers`` processes (default all cores; ``workers=1`` runs in this process). The default
pool is created on first use, reused by later calls with the same worker count and killed
at exit (or shut down by :func:`shutdown_pools`). Any executor works: for a cluster pass e.g.
a Dask ``distributed`` ``Client(...).get_executor()``; the worker function and its arguments
are plain picklable values.

The default pool is a :class:`~pbjax.planners._procpool.WorkerPool`: fresh interpreters
(nothing forked from the JAX-threaded parent) whose ``__main__`` is a small bootstrap, so a
script that plans at top level needs no ``if __name__ == "__main__":`` guard, and which load
numpy and OMPL but not JAX (a worker starts in about half a second). Workers die with the
parent, however it ends: ``SIGKILL`` from the kernel on its death (Linux), a watchdog on the
parent pid, and in the parent a ``SIGTERM`` handler (installed when the first pool starts,
from the main thread, if ``SIGTERM`` still has its default action) that kills the workers
before the process ends as it would have. A ``KeyboardInterrupt`` (or any exception) while
``plan`` waits kills the default pool, so a Ctrl-C stops the running solves; the next
``plan`` starts a new pool. A Python planner given to the default pool must be importable
from a module (not defined in ``__main__``).

Planner ids: the OMPL class name in snake case (``rrt``, ``rrt_star``, ``rrt_connect``,
``prm``, ``prm_star``, ``bit_star``, ``fmt``, ``bfmt``, ``kpiece1``, ``bkpiece1``,
``lbkpiece1``, ``informed_rrt_star``, ``sorrt_star``, ``aorrtc`` on OMPL 2.0.1; see
:data:`OMPL_IDS` and :func:`available_planners`), plus the paper's ``sprm_ompl`` and ``rt_ompl``
(:mod:`pbjax.planners.sampling`, which OMPL lacks; ``sprm`` and ``rt`` are their batched JAX
kernels, :mod:`pbjax.planners.sprm_jax` and :mod:`pbjax.planners.rt_jax`). Planner parameters are the scalar
setters of the OMPL class in snake case (``range``, ``goal_bias``, ``max_nearest_neighbors``,
...; :func:`planner_parameters` lists them) and are checked by name and type at ``make``.

Code layout: this module is the parent side (registry, options, seeds, pools, assembling the
``PlanResult``); :mod:`pbjax.planners._ompl_worker` holds what runs in a worker process
(:func:`solve_chunk`, the exact motion validator, planner-data export).

Quiet: OMPL's console log is set to ``log_level`` (default ``"none"``) while solving and
restored afterwards; OMPL objects are released in a fixed order so nanobind reports no leaks
at interpreter exit.
"""

from __future__ import annotations

import atexit
import concurrent.futures as cf
import dataclasses
import math
import os
import signal
import threading
from typing import Callable, Mapping, Optional

import jax
import jax.numpy as jnp
import numpy as np

from pbjax.moves import MOVINGAI, MovementModel
from pbjax.planners._ompl_worker import LOG_LEVELS, Spec, ompl_geometric, ompl_params, snake_case, solve_chunk
from pbjax.planners._procpool import WorkerPool
from pbjax.planners.registry import register
from pbjax.planners.trace import trace_option
from pbjax.types import PlanResult, Problems, validate_problems

__all__ = [
    "DEFAULT_MAX_ITERATIONS",
    "DEFAULT_TIME_LIMIT",
    "OMPLPlanner",
    "OMPL_IDS",
    "available_planners",
    "planner_parameters",
    "problem_seeds",
    "register_python_planner",
    "shutdown_pools",
    "solve_chunk",
]

# Registry id for every OMPL geometric planner class we know by name (present or not in the
# installed build). Classes not listed here but exposed by ``ompl.geometric`` get an id from
# :func:`~pbjax.planners._ompl_worker.snake_case`.
OMPL_IDS = {
    "RRT": "rrt",
    "RRTstar": "rrt_star",
    "RRTConnect": "rrt_connect",
    "PRM": "prm",
    "PRMstar": "prm_star",
    "LazyPRM": "lazy_prm",
    "LazyPRMstar": "lazy_prm_star",
    "SPARS": "spars",
    "SPARStwo": "spars2",
    "BITstar": "bit_star",
    "ABITstar": "abit_star",
    "AITstar": "ait_star",
    "EITstar": "eit_star",
    "FMT": "fmt",
    "BFMT": "bfmt",
    "KPIECE1": "kpiece1",
    "BKPIECE1": "bkpiece1",
    "LBKPIECE1": "lbkpiece1",
    "SBL": "sbl",
    "EST": "est",
    "BiEST": "biest",
    "ProjEST": "proj_est",
    "STRIDE": "stride",
    "PDST": "pdst",
    "TRRT": "trrt",
    "BiTRRT": "bitrrt",
    "LBTRRT": "lbtrrt",
    "LazyRRT": "lazy_rrt",
    "SST": "sst",
    "RRTsharp": "rrt_sharp",
    "RRTXstatic": "rrtx_static",
    "InformedRRTstar": "informed_rrt_star",
    "SORRTstar": "sorrt_star",
    "AORRTC": "aorrtc",
}
_SEARCH_SPACES = ("auto", "planner_data")
# Planners whose planner data the adapter does not read (checked on OMPL 2.0.1): their results
# have ``visited=None`` (search-space metric NaN) and 0 expansions.
_NO_PLANNER_DATA = {
    "AORRTC": "getPlannerData exports no vertices",
    "BITstar": "getPlannerData leaks the SpaceInformation, and with it the Python collision callbacks",
}

_ADAPTER_OPTIONS = (
    "time_limit",
    "max_iterations",
    "mode",
    "simplify",
    "interpolate",
    "goal_threshold",
    "workers",
    "executor",
    "chunk_size",
    "log_level",
    "search_space",
    "trace",
)
# Just under eval's 0.5-cell success radius, leaving room for the float32 rounding of paths.
DEFAULT_GOAL_THRESHOLD = 0.499
# Collision-check budget per problem for ``max_iterations="auto"``: about 0.3-1 s of solving on
# one idle core for a walled-off 64x64 map, where a solve uses the whole budget (OMPL 2.0.1;
# 3D and 512x512 maps take up to about 4x longer), so the 10 s DEFAULT_TIME_LIMIT stays a loose
# safety bound even on a loaded machine. Other planners get DEFAULT_MAX_ITERATIONS_OTHER.
DEFAULT_MAX_ITERATIONS = {
    "rrt": 50_000,
    "rrt_connect": 50_000,
    "rrt_star": 10_000,
    "informed_rrt_star": 10_000,
    "sorrt_star": 10_000,
    "prm": 10_000,
    "prm_star": 50_000,
    "bit_star": 5_000,
    "aorrtc": 10_000,
    "fmt": 20_000,
    "bfmt": 20_000,
    "kpiece1": 20_000,
    "bkpiece1": 20_000,
    "lbkpiece1": 20_000,
    "rt_ompl": 10_000,
    "sprm_ompl": 1_000_000,  # ends after its n_samples; the budget only guards against huge roadmaps
}
DEFAULT_MAX_ITERATIONS_OTHER = 20_000
DEFAULT_TIME_LIMIT = 10.0


def available_planners() -> dict:
    """``{registry id: OMPL class name}`` for every geometric planner class the installed OMPL exposes."""
    from ompl import base as ob

    og = ompl_geometric()
    out = {}
    for cls_name in sorted(dir(og)):
        cls = getattr(og, cls_name)
        if isinstance(cls, type) and issubclass(cls, ob.Planner) and cls is not ob.Planner:
            out[OMPL_IDS.get(cls_name, snake_case(cls_name))] = cls_name
    return out


# Python planners on the side path (pbjax.planners.sampling): id -> (function, params, defaults)
_PYTHON_PLANNERS: dict = {}


def register_python_planner(name: str, fn: Callable, params: Mapping[str, type], description: str) -> None:
    """Registers a pure-Python sampling planner behind the OMPL adapter (same options, same result).

    ``fn(grid, start, goal, rng, stop, **params) -> SideSolution`` where ``grid`` is an
    :class:`~pbjax.planners._grid.ExactGrid`, ``start``/``goal`` are ``float64[nd]``, ``rng``
    an ``ompl.util.RNG`` seeded with the problem's seed, ``stop()`` tells when the time or
    iteration budget is spent (each call counts one iteration), and ``params`` the planner
    parameters the user set (``None`` values are dropped). ``fn`` is pickled by reference for
    the worker processes, so it must be importable from a module (not defined in ``__main__``)
    unless the planner runs with ``workers=1``.
    """
    _PYTHON_PLANNERS[name] = (fn, dict(params))
    register(name, _factory(name, None), family="sampling", backend="ompl", dims=(2, 3), description=description, overwrite=True)


def planner_parameters(name: str) -> dict:
    """``{parameter: type}`` that planner ``name`` takes besides the adapter options."""
    if name in _PYTHON_PLANNERS:
        return dict(_PYTHON_PLANNERS[name][1])
    cls_name = available_planners().get(name)
    if cls_name is None:
        raise KeyError(f"unknown OMPL planner {name!r}; available: {', '.join(sorted(available_planners()) + sorted(_PYTHON_PLANNERS))}")
    return {k: t for k, (_, t) in ompl_params(cls_name).items()}


def _check_value(planner: str, key: str, value, typ: type):
    if typ is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f"planner {planner!r}: parameter {key!r} must be a bool, got {value!r}")
        return bool(value)
    if typ is int:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"planner {planner!r}: parameter {key!r} must be an int, got {value!r}")
        return int(value)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"planner {planner!r}: parameter {key!r} must be a number, got {value!r}")
    if not math.isfinite(float(value)):
        raise ValueError(f"planner {planner!r}: parameter {key!r} must be finite, got {value!r}")
    return float(value)


@dataclasses.dataclass(frozen=True, eq=False)
class OMPLPlanner:
    """A planner on the OMPL side path; built by ``pbjax.planners.make(name, **options)``.

    Attributes:
      name: registry id (``"rrt_connect"``, ``"sprm_ompl"``, ...).
      spec: the planner, its parameters and the termination/post-processing options.
      workers: processes of the default pool (None = all cores; 1 = run in this process).
      executor: a ``concurrent.futures.Executor`` to use instead of the default pool.
      chunk_size: problems per task (None = about four tasks per worker).
      movement: always :data:`pbjax.moves.MOVINGAI`: the paths are continuous, and a segment
        is legal when every cell its supercover touches is free (DESIGN.md §3).
    """

    name: str
    spec: Spec
    workers: Optional[int] = None
    executor: Optional[cf.Executor] = None
    chunk_size: Optional[int] = None

    @property
    def movement(self) -> MovementModel:
        return MOVINGAI

    def plan(self, key: jax.Array, problems: Problems, *, executor: Optional[cf.Executor] = None) -> PlanResult:
        """Plans every problem of the batch.

        Args:
          key: PRNG key; problem ``i`` is seeded from ``fold_in(key, i)``.
          problems: the batch (2D or 3D).
          executor: overrides the planner's executor / default pool for this call.

        Returns:
          ``PlanResult`` with ``path: float32[B, L, nd]`` (``L`` = longest path of the batch, at
          least 1), ``visited: bool[B, *S]``, ``expansions: int32[B]`` and ``extras`` (all
          ``[B]``): ``seed`` uint32, ``exact`` / ``approximate`` / ``simplified`` /
          ``interpolated`` / ``goal_appended`` / ``path_checked`` / ``has_planner_data`` bool,
          ``status`` int32 (OMPL ``PlannerStatus`` code; -1 for Python planners),
          ``iterations`` int32, ``hit_max_iterations`` / ``hit_time_limit`` bool (the bound
          that ended the solve), ``solve_time`` / ``simplify_time`` / ``time`` float32 seconds
          (bare solve, simplification, and the adapter's whole per-problem time in the worker),
          ``peak_memory_mb`` float32 (the solve's C heap, see the module docstring) and
          ``memory_measured`` bool.
        """
        validate_problems(problems)
        nd = problems.ndim
        maps = np.asarray(problems.maps, dtype=bool)  # the map table: a copy per problem only per chunk
        rows = np.arange(problems.batch_size) if problems.map_index is None else np.asarray(problems.map_index)
        start = np.asarray(problems.start, dtype=np.int64)
        goal = np.asarray(problems.goal, dtype=np.int64)
        extent = np.asarray(problems.extent, dtype=np.int64)
        seeds = np.asarray(problem_seeds(key, problems.batch_size), dtype=np.uint64)
        b = problems.batch_size
        ex = executor if executor is not None else self.executor
        default_pool = ex is None and _resolve_workers(self.workers) > 1 and b > 1
        if default_pool:
            fn = self.spec.python_fn
            if fn is not None and getattr(fn, "__module__", None) == "__main__":
                raise ValueError(
                    f"planner {self.name!r}: its function {fn.__qualname__} is defined in __main__, which the worker processes "
                    "cannot import; define it in a module, or plan with workers=1"
                )
            ex = _default_pool(_resolve_workers(self.workers))
        if ex is None:
            out = solve_chunk(self.spec, maps if problems.map_index is None else maps[rows], start, goal, extent, seeds)
        else:
            size = self.chunk_size or max(1, math.ceil(b / (4 * _resolve_workers(self.workers))))
            futs = []
            try:
                for i in range(0, b, size):
                    futs.append(ex.submit(solve_chunk, self.spec, maps[rows[i : i + size]], start[i : i + size], goal[i : i + size], extent[i : i + size], seeds[i : i + size]))
                out = [r for f in futs for r in f.result()]
            except BaseException:
                for f in futs:
                    f.cancel()
                if default_pool and not all(f.done() for f in futs):  # e.g. Ctrl-C: stop the running solves too
                    _discard_pool(ex)
                raise
        return _assemble(out, maps.shape[1:], nd, start, with_visited=self.spec.has_planner_data)


def problem_seeds(key: jax.Array, n: int) -> jax.Array:
    """``uint32[n]`` OMPL seeds: 32 random bits of ``fold_in(key, i)`` per problem, 0 mapped to 1.

    Problem ``i``'s seed does not depend on the batch size.
    """
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(n, dtype=jnp.uint32))
    bits = jax.vmap(lambda k: jax.random.bits(k, (), jnp.uint32))(keys)
    return jnp.where(bits == 0, jnp.uint32(1), bits)


# ----------------------------------------------------------------------------- default pool
_POOLS: dict = {}
_POOLS_LOCK = threading.RLock()  # re-entrant: the SIGTERM handler may run while it is held


def _resolve_workers(workers: Optional[int]) -> int:
    return int(workers) if workers else (os.cpu_count() or 1)


def _default_pool(n: int) -> WorkerPool:
    """The default pool of ``n`` workers: created on first use, replaced when it broke."""
    with _POOLS_LOCK:
        pool = _POOLS.get(n)
        if pool is None or pool.broken:
            _install_sigterm_handler()
            pool = WorkerPool(n)
            _POOLS[n] = pool
        return pool


def _discard_pool(pool) -> None:
    """Kills ``pool`` (a default pool) and forgets it; the next ``plan`` starts a new one."""
    with _POOLS_LOCK:
        for k, v in list(_POOLS.items()):
            if v is pool:
                del _POOLS[k]
    pool.kill()


def shutdown_pools() -> None:
    """Shuts down the default process pools, waiting for running tasks (they are re-created on the next ``plan``)."""
    with _POOLS_LOCK:
        pools = list(_POOLS.values())
        _POOLS.clear()
    for p in pools:
        p.shutdown(wait=True, cancel_futures=True)


def _kill_pools() -> None:
    """Kills the default pools' workers now (at exit and on ``SIGTERM``: no result is awaited)."""
    with _POOLS_LOCK:
        pools = list(_POOLS.values())
        _POOLS.clear()
    for p in pools:
        p.kill()


_SIGTERM_INSTALLED = False


def _install_sigterm_handler() -> None:
    """Kills the pools on ``SIGTERM`` when the program left it at the default (see module docstring)."""
    global _SIGTERM_INSTALLED
    if _SIGTERM_INSTALLED or threading.current_thread() is not threading.main_thread():
        return
    _SIGTERM_INSTALLED = True
    if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _on_sigterm)


def _on_sigterm(signum, frame) -> None:
    _kill_pools()
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)  # end as SIGTERM would have ended the process


atexit.register(_kill_pools)


def _assemble(rows: list, shape: tuple, nd: int, start: np.ndarray, with_visited: bool = True) -> PlanResult:
    b = len(rows)
    lens = np.asarray([len(r["path"]) for r in rows], np.int32)
    L = max(1, int(lens.max()) if b else 1)
    path = np.zeros((b, L, nd), np.float32)
    for i, r in enumerate(rows):
        p = r["path"]
        if len(p) == 0:
            path[i] = start[i]
        else:
            path[i, : len(p)] = p
            path[i, len(p) :] = p[-1]
    visited = np.stack([r["visited"] for r in rows]) if b else np.zeros((0,) + tuple(shape), bool)
    flags = ("exact", "approximate", "simplified", "interpolated", "goal_appended", "path_checked", "has_planner_data")
    extras = {k: jnp.asarray(np.asarray([r[k] for r in rows], bool)) for k in flags}
    extras["seed"] = jnp.asarray(np.asarray([r["seed"] for r in rows], np.uint32))
    extras["status"] = jnp.asarray(np.asarray([r["status"] for r in rows], np.int32))
    extras["iterations"] = jnp.asarray(np.asarray([min(r["iterations"], 2**31 - 1) for r in rows], np.int32))
    for k in ("hit_max_iterations", "hit_time_limit", "memory_measured"):
        extras[k] = jnp.asarray(np.asarray([r[k] for r in rows], bool))
    for k in ("solve_time", "simplify_time", "time", "peak_memory_mb"):
        extras[k] = jnp.asarray(np.asarray([r[k] for r in rows], np.float32))
    if b and "trace_points" in rows[0]:
        tl = np.asarray([len(r["trace_points"]) for r in rows], np.int32)
        T = max(1, int(tl.max()))
        pts = np.zeros((b, T, nd), np.float32)
        par = np.full((b, T), -1, np.int32)
        for i, r in enumerate(rows):
            pts[i, : tl[i]], par[i, : tl[i]] = r["trace_points"], r["trace_parent"]
            pts[i, tl[i] :] = r["trace_points"][-1] if tl[i] else start[i]
        extras.update(trace_points=jnp.asarray(pts), trace_parent=jnp.asarray(par), trace_len=jnp.asarray(tl))
    return PlanResult(
        path=jnp.asarray(path),
        path_len=jnp.asarray(lens),
        visited=jnp.asarray(visited) if with_visited else None,
        expansions=jnp.asarray(np.asarray([r["expansions"] for r in rows], np.int32)),
        extras=extras,
    )


# ----------------------------------------------------------------------------- factories
def _factory(name: str, cls_name: Optional[str]):
    def make_planner(
        time_limit: Optional[float] = DEFAULT_TIME_LIMIT,
        max_iterations="auto",
        mode: str = "first",
        simplify: bool = False,
        interpolate=False,
        goal_threshold: float = DEFAULT_GOAL_THRESHOLD,
        workers: Optional[int] = None,
        executor: Optional[cf.Executor] = None,
        chunk_size: Optional[int] = None,
        log_level: str = "none",
        search_space: str = "auto",
        trace: bool = False,
        **params,
    ) -> OMPLPlanner:
        if isinstance(max_iterations, str) and max_iterations == "auto":
            max_iterations = DEFAULT_MAX_ITERATIONS.get(name, DEFAULT_MAX_ITERATIONS_OTHER)
        if time_limit is None and max_iterations is None:
            raise ValueError(f"planner {name!r}: give time_limit and/or max_iterations, else an unsolvable map never ends")
        if time_limit is not None and not (isinstance(time_limit, (int, float)) and time_limit > 0 and math.isfinite(time_limit)):
            raise ValueError(f"planner {name!r}: time_limit must be a positive number of seconds or None, got {time_limit!r}")
        if max_iterations is not None and (isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1):
            raise ValueError(f"planner {name!r}: max_iterations must be a positive int, 'auto' (the planner's default budget) or None, got {max_iterations!r}")
        if mode not in ("first", "full"):
            raise ValueError(f"planner {name!r}: mode must be 'first' (stop at the first solution) or 'full' (use the whole budget), got {mode!r}")
        if not isinstance(simplify, bool):
            raise TypeError(f"planner {name!r}: simplify must be a bool, got {simplify!r}")
        if not (interpolate is False or interpolate is True or (isinstance(interpolate, (int, np.integer)) and interpolate >= 2)):
            raise ValueError(f"planner {name!r}: interpolate must be False, True or a state count >= 2, got {interpolate!r}")
        if not (0 < float(goal_threshold) < 0.5):
            raise ValueError(f"planner {name!r}: goal_threshold must lie in (0, 0.5) cells (eval's success radius is 0.5), got {goal_threshold!r}")
        if log_level not in LOG_LEVELS:
            raise ValueError(f"planner {name!r}: log_level must be one of {LOG_LEVELS}, got {log_level!r}")
        if workers is not None and (not isinstance(workers, (int, np.integer)) or workers < 1):
            raise ValueError(f"planner {name!r}: workers must be a positive int or None, got {workers!r}")
        if executor is not None and not hasattr(executor, "submit"):
            raise TypeError(f"planner {name!r}: executor must be a concurrent.futures.Executor, got {type(executor).__name__}")
        if search_space not in _SEARCH_SPACES:
            raise ValueError(f"planner {name!r}: search_space must be one of {_SEARCH_SPACES}, got {search_space!r}")
        if chunk_size is not None and (not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1):
            raise ValueError(f"planner {name!r}: chunk_size must be a positive int or None, got {chunk_size!r}")
        trace = bool(trace_option(trace))
        spec_params = planner_parameters(name)
        checked = []
        for k, v in sorted(params.items()):
            if k not in spec_params:
                what = f"OMPL {cls_name}" if cls_name else "this planner"
                raise TypeError(
                    f"planner {name!r}: unknown parameter {k!r}; {what} takes {', '.join(sorted(spec_params)) or 'no parameters'}"
                    f" (adapter options: {', '.join(_ADAPTER_OPTIONS)})"
                )
            if v is None and cls_name is None:
                continue
            checked.append((k, _check_value(name, k, v, spec_params[k])))
        py_fn = None if cls_name else _PYTHON_PLANNERS[name][0]
        spec = Spec(
            name=name,
            ompl_class=cls_name,
            python_fn=py_fn,
            params=tuple(checked),
            time_limit=None if time_limit is None else float(time_limit),
            max_iterations=None if max_iterations is None else int(max_iterations),
            mode=mode,
            simplify=simplify,
            interpolate=interpolate if isinstance(interpolate, bool) else int(interpolate),
            goal_threshold=float(goal_threshold),
            log_level=log_level,
            has_planner_data=cls_name not in _NO_PLANNER_DATA,
            search_space=search_space,
            trace=trace,
        )
        return OMPLPlanner(name=name, spec=spec, workers=None if workers is None else int(workers), executor=executor, chunk_size=chunk_size)

    make_planner.__name__ = f"make_{name}"
    make_planner.__doc__ = f"OMPL {cls_name} (geometric), exact grid collision checks" if cls_name else None
    return make_planner


def _register_all() -> None:
    from pbjax.planners.sampling import SIDE_PLANNERS

    for pid, (fn, params, description) in SIDE_PLANNERS.items():  # "sprm" / "rt" are the JAX kernels
        register_python_planner(f"{pid}_ompl", fn, params, description)
    try:
        planners = available_planners()
    except ImportError:  # OMPL missing: the JAX planners still work
        return
    for pid, cls_name in planners.items():
        register(pid, _factory(pid, cls_name), family="sampling", backend="ompl", dims=(2, 3), description=f"OMPL {cls_name} (geometric), exact grid collision checks", overwrite=True)


_register_all()
