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

- Termination: ``time_limit`` seconds and/or a budget of ``max_iterations`` collision checks
  (state validity plus motion checks; one motion check per iteration for RRT, so for the RRT
  family it is about the iteration count), whichever comes first. ``extras["iterations"]``
  records the checks made.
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

Seeds and determinism: problem ``i`` gets the OMPL seed ``fold_in(key, i)`` (32 bits, never
0), recorded in ``extras["seed"]``. OMPL's seed is process-global: ``RNG::setSeed`` reseeds
the generator from which every new OMPL random generator takes its seed. The adapter calls it
in the worker immediately before building problem ``i``'s space, planner and samplers, and a
problem is solved start to finish by one process, so its random stream depends on its seed
only, whichever worker runs it and whatever ran there before. Same seed gives the same path
whenever the run is not cut by the clock: first-solution runs that finish before the time
limit, and runs bounded by ``max_iterations`` with an ample time limit. Planners that grow
their roadmap in a second thread (PRM, PRM*) race that thread against the clock and are not
reproducible.

Parallelism: problems are sent in chunks to a :class:`concurrent.futures.Executor`: the one
given to ``plan(..., executor=)`` or ``make(..., executor=)``, else a process pool over
``workers`` processes (default all cores; ``workers=1`` runs in this process). The default
pool is created on first use, reused by later calls with the same worker count and shut down
at exit (or by :func:`shutdown_pools`). Any executor works: for a cluster pass e.g. a Dask
``distributed`` ``Client(...).get_executor()``; the worker function and its arguments are
plain picklable values.

The default pool starts its workers with ``spawn`` (the parent runs JAX's threads, which
``fork`` would copy mid-flight), so a script that plans with it needs the usual
``if __name__ == "__main__":`` guard; its first call pays the workers' start and imports.

Planner ids: the OMPL class name in snake case (``rrt``, ``rrt_star``, ``rrt_connect``,
``prm``, ``prm_star``, ``bit_star``, ``fmt``, ``bfmt``, ``kpiece1``, ``bkpiece1``,
``lbkpiece1``, ``informed_rrt_star``, ``sorrt_star``, ``aorrtc`` on OMPL 2.0.1; see
:data:`OMPL_IDS` and :func:`available_planners`), plus the paper's ``sprm`` and ``rt``
(:mod:`pbjax.planners.sampling`, which OMPL lacks). Planner parameters are the scalar
setters of the OMPL class in snake case (``range``, ``goal_bias``, ``max_nearest_neighbors``,
...; :func:`planner_parameters` lists them) and are checked by name and type at ``make``.

Quiet: OMPL's console log is set to ``log_level`` (default ``"none"``) while solving and
restored afterwards; OMPL objects are released in a fixed order so nanobind reports no leaks
at interpreter exit.
"""

from __future__ import annotations

import atexit
import concurrent.futures as cf
import dataclasses
import functools
import itertools
import math
import multiprocessing
import os
import re
import resource
import threading
import time
from typing import Any, Callable, Mapping, Optional

import jax
import jax.numpy as jnp
import numpy as np

from pbjax.planners._grid import ExactGrid, visited_cells
from pbjax.planners.registry import register
from pbjax.types import PlanResult, Problems, validate_problems

__all__ = [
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
# :func:`_snake`.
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
# Planners whose tree or roadmap is recorded from the collision callbacks during the solve
# (``search_space="auto"``): an edge for every successful motion check (OMPL 2.0.1: RRT and
# RRT-Connect add a new vertex and edge exactly when ``checkMotion`` succeeds, PRM's
# addMilestone adds an edge exactly when it does), plus these vertices: "start" / "goal" (tree
# roots) and "valid" (every state the validity checker accepts: each PRM sample, start and goal
# become milestones). test_ompl checks the record against the planner data: the same cells and
# vertex count for RRT and RRT-Connect; for PRM the same edges, while the planner data omits
# the roadmap's isolated milestones (PRM::getPlannerData exports start, goal and edges only),
# which the record keeps.
_RECORDED_TREES = {"RRT": ("start",), "RRTConnect": ("start", "goal"), "PRM": ("valid",)}
_SEARCH_SPACES = ("auto", "planner_data")
_RECORD_CHECK: Optional[Callable] = None  # test hook: called with (spec, record, planner data) per solve
# Planners whose planner data the adapter does not read (checked on OMPL 2.0.1): their results
# have ``visited=None`` (search-space metric NaN) and 0 expansions.
_NO_PLANNER_DATA = {
    "AORRTC": "getPlannerData exports no vertices",
    "BITstar": "getPlannerData leaks the SpaceInformation, and with it the Python collision callbacks",
}

_LOG_LEVELS = ("none", "error", "warn", "info", "debug")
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
)
# Just under eval's 0.5-cell success radius, leaving room for the float32 rounding of paths.
DEFAULT_GOAL_THRESHOLD = 0.499


def _snake(name: str) -> str:
    s = re.sub(r"star$", "_star", name)
    s = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", s)
    return s.lower()


def _og():
    from ompl import geometric as og

    return og


def available_planners() -> dict:
    """``{registry id: OMPL class name}`` for every geometric planner class the installed OMPL exposes."""
    from ompl import base as ob

    og = _og()
    out = {}
    for cls_name in sorted(dir(og)):
        cls = getattr(og, cls_name)
        if isinstance(cls, type) and issubclass(cls, ob.Planner) and cls is not ob.Planner:
            out[OMPL_IDS.get(cls_name, _snake(cls_name))] = cls_name
    return out


@functools.lru_cache(maxsize=None)
def _ompl_params_cached(cls_name: str) -> tuple:
    return tuple(_ompl_params(cls_name).items())


_SETTER_SIG = re.compile(r"^set(\w+)\(self, (\w+): (bool|int|float)\) -> None")


def _ompl_params(cls_name: str) -> dict:
    """``{snake name: (setter, python type)}`` from the scalar ``setX(value)`` methods of the class."""
    cls = getattr(_og(), cls_name)
    out = {}
    for attr in dir(cls):
        if not attr.startswith("set") or attr in ("setName", "setProblemDefinition", "setup"):
            continue
        doc = getattr(cls, attr).__doc__ or ""
        m = _SETTER_SIG.match(doc.splitlines()[0] if doc else "")
        if m:
            out[_snake(m.group(1))] = (attr, {"bool": bool, "int": int, "float": float}[m.group(3)])
    return out


# Python planners on the side path (pbjax.planners.sampling): id -> (function, params, defaults)
_PYTHON_PLANNERS: dict = {}


def register_python_planner(name: str, fn: Callable, params: Mapping[str, type], description: str) -> None:
    """Registers a pure-Python sampling planner behind the OMPL adapter (same options, same result).

    ``fn(grid, start, goal, rng, stop, **params) -> SideSolution`` where ``grid`` is an
    :class:`~pbjax.planners._grid.ExactGrid`, ``start``/``goal`` are ``float64[nd]``, ``rng``
    an ``ompl.util.RNG`` seeded with the problem's seed, ``stop()`` tells when the time or
    iteration budget is spent (each call counts one iteration), and ``params`` the planner
    parameters the user set (``None`` values are dropped).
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
    return {k: t for k, (_, t) in _ompl_params(cls_name).items()}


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


@dataclasses.dataclass(frozen=True)
class _Spec:
    """Everything a worker needs to solve problems; plain picklable values."""

    name: str
    ompl_class: Optional[str]  # None for a Python planner
    python_fn: Optional[Callable]
    params: tuple  # ((name, value), ...)
    time_limit: Optional[float]
    max_iterations: Optional[int]
    mode: str
    simplify: bool
    interpolate: Any  # False, True or an int state count
    goal_threshold: float
    log_level: str
    has_planner_data: bool
    search_space: str = "auto"


@dataclasses.dataclass(frozen=True, eq=False)
class OMPLPlanner:
    """A planner on the OMPL side path; built by ``pbjax.planners.make(name, **options)``.

    Attributes:
      name: registry id (``"rrt_connect"``, ``"sprm"``, ...).
      spec: the planner, its parameters and the termination/post-processing options.
      workers: processes of the default pool (None = all cores; 1 = run in this process).
      executor: a ``concurrent.futures.Executor`` to use instead of the default pool.
      chunk_size: problems per task (None = about four tasks per worker).
    """

    name: str
    spec: _Spec
    workers: Optional[int] = None
    executor: Optional[cf.Executor] = None
    chunk_size: Optional[int] = None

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
          ``iterations`` int32, ``solve_time`` / ``simplify_time`` / ``time`` float32 seconds
          (bare solve, simplification, and the adapter's whole per-problem time in the worker),
          ``rss_growth_mb`` float32 (peak resident growth of the worker during the problem).
        """
        validate_problems(problems)
        nd = problems.ndim
        occ = np.asarray(problems.occupancy, dtype=bool)
        start = np.asarray(problems.start, dtype=np.int64)
        goal = np.asarray(problems.goal, dtype=np.int64)
        extent = np.asarray(problems.extent, dtype=np.int64)
        seeds = np.asarray(problem_seeds(key, problems.batch_size), dtype=np.uint64)
        b = problems.batch_size
        ex = executor if executor is not None else self.executor
        if ex is None and _resolve_workers(self.workers) > 1 and b > 1:
            ex = _default_pool(_resolve_workers(self.workers))
        if ex is None:
            rows = solve_chunk(self.spec, occ, start, goal, extent, seeds)
        else:
            size = self.chunk_size or max(1, math.ceil(b / (4 * _resolve_workers(self.workers))))
            futs = [ex.submit(solve_chunk, self.spec, occ[i : i + size], start[i : i + size], goal[i : i + size], extent[i : i + size], seeds[i : i + size]) for i in range(0, b, size)]
            rows = [r for f in futs for r in f.result()]
        return _assemble(rows, occ.shape[1:], nd, start, with_visited=self.spec.has_planner_data)


def problem_seeds(key: jax.Array, n: int) -> jax.Array:
    """``uint32[n]`` OMPL seeds: 32 random bits of ``fold_in(key, i)`` per problem, 0 mapped to 1.

    Problem ``i``'s seed does not depend on the batch size.
    """
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(n, dtype=jnp.uint32))
    bits = jax.vmap(lambda k: jax.random.bits(k, (), jnp.uint32))(keys)
    return jnp.where(bits == 0, jnp.uint32(1), bits)


# ----------------------------------------------------------------------------- default pool
_POOLS: dict = {}
_POOLS_LOCK = threading.Lock()


def _resolve_workers(workers: Optional[int]) -> int:
    return int(workers) if workers else (os.cpu_count() or 1)


def _default_pool(n: int) -> cf.ProcessPoolExecutor:
    with _POOLS_LOCK:
        pool = _POOLS.get(n)
        if pool is None:
            # spawn, not fork: the parent runs JAX's thread pool, which fork would copy mid-flight.
            pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))
            _POOLS[n] = pool
        return pool


def shutdown_pools() -> None:
    """Shuts down the default process pools (they are re-created on the next ``plan``)."""
    with _POOLS_LOCK:
        pools = list(_POOLS.values())
        _POOLS.clear()
    for p in pools:
        p.shutdown(wait=True, cancel_futures=True)


atexit.register(shutdown_pools)


# ----------------------------------------------------------------------------- worker side
def _motion_validator_class():
    from ompl import base as ob

    global _MV
    if _MV is None:

        class ExactMotionValidator(ob.MotionValidator):
            """Segment valid iff every cell it touches is free (supercover walk); counts checks."""

            def __init__(self, si, grid: ExactGrid, budget: "_Budget", record: Optional[list] = None):
                super().__init__(si)
                self.nd = grid.ndim
                self.free2 = grid.segment_free2
                self.free3 = grid.segment_free3
                self.budget = budget
                self.record = record  # endpoints of every successful check, while not None

            def checkMotion(self, s1, s2):
                self.budget.tick()
                if self.nd == 2:
                    m = (s1[0], s1[1], s2[0], s2[1])
                    ok = self.free2(*m)
                else:
                    m = (s1[0], s1[1], s1[2], s2[0], s2[1], s2[2])
                    ok = self.free3(*m)
                if ok and self.record is not None:
                    self.record.append(m)
                return ok

        _MV = ExactMotionValidator
    return _MV


class _Budget:
    """Counts collision checks; past ``cap`` it trips ``ptc`` (an OMPL termination condition).

    The budget is enforced from the collision-check callbacks, not by a Python termination
    condition: OMPL planners that grow a roadmap in a second thread (PRM) deadlock on a
    Python-evaluated termination condition, while callbacks from that thread are fine.
    """

    def __init__(self, cap):
        self.cap = cap
        self.count = 0
        self.ptc = None

    def tick(self) -> None:
        self.count += 1
        if self.cap is not None and self.count > self.cap and self.ptc is not None:
            self.ptc.terminate()


_MV = None


def _log_level(name: str):
    from ompl import util as ou

    return {"none": ou.LOG_NONE, "error": ou.LOG_ERROR, "warn": ou.LOG_WARN, "info": ou.LOG_INFO, "debug": ou.LOG_DEBUG}[name]


def solve_chunk(spec: _Spec, occ: np.ndarray, start: np.ndarray, goal: np.ndarray, extent: np.ndarray, seeds: np.ndarray) -> list:
    """Solves problems ``occ[j], start[j], goal[j]`` one after the other in this process.

    The function the executors run (module-level, arguments picklable).

    Args:
      spec: planner and options.
      occ: ``bool[b, *S]``; start, goal, extent: ``int[b, nd]``; seeds: ``uint[b]``.

    Returns:
      One dict per problem (see :func:`_solve_one`).
    """
    from ompl import util as ou

    previous = ou.getLogLevel()
    ou.setLogLevel(_log_level(spec.log_level))
    try:
        return [_solve_one(spec, occ[j], start[j], goal[j], extent[j], int(seeds[j])) for j in range(len(seeds))]
    finally:
        ou.setLogLevel(previous)


def _solve_one(spec: _Spec, occ, start, goal, extent, seed: int) -> dict:
    t_begin = time.perf_counter()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    grid = ExactGrid(occ)
    start_f = np.asarray(start, np.float64)
    goal_f = np.asarray(goal, np.float64)
    if spec.ompl_class is None:
        out = _solve_python(spec, grid, start_f, goal_f, extent, seed)
    else:
        out = _solve_ompl(spec, grid, start_f, goal_f, extent, seed)
    path = out["path"]
    out["goal_appended"] = False
    if out["exact"] and len(path) and not np.array_equal(path[-1], goal_f) and grid.segment_free(path[-1], goal_f):
        path = np.concatenate([path, goal_f[None]], axis=0)
        out["goal_appended"] = True
    out["path"] = path
    out["path_checked"] = bool(len(path)) and grid.path_free(path)
    if out["exact"] and not (
        out["path_checked"] and np.array_equal(path[0], start_f) and np.linalg.norm(path[-1] - goal_f) <= spec.goal_threshold + 1e-9
    ):
        out["exact"] = False  # a claimed solution that fails the re-check (AORRTC, see module doc)
    verts, ea, eb = out.pop("vertices"), out.pop("edge_a"), out.pop("edge_b")
    out["visited"] = visited_cells(verts, ea, eb, occ.shape)
    out["seed"] = seed
    out["time"] = time.perf_counter() - t_begin
    out["rss_growth_mb"] = max(0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024.0
    return out


def _stop_fn(spec: _Spec):
    """``stop()`` for the Python planners: each call is one collision check against the budget."""
    deadline = None if spec.time_limit is None else time.perf_counter() + spec.time_limit
    cap = spec.max_iterations
    count = [0]
    perf = time.perf_counter

    def stop() -> bool:
        count[0] += 1
        if cap is not None and count[0] > cap:
            return True
        return deadline is not None and perf() >= deadline

    return stop, count


def _solve_ompl(spec: _Spec, grid: ExactGrid, start, goal, extent, seed: int) -> dict:
    from ompl import base as ob
    from ompl import util as ou

    og = _og()
    nd = grid.ndim
    ou.RNG.setSeed(seed)  # before any OMPL object draws a seed (see module docstring)
    space = ob.RealVectorStateSpace(nd)
    bounds = ob.RealVectorBounds(nd)
    for k in range(nd):
        bounds.setLow(k, -0.5)
        bounds.setHigh(k, float(extent[k]) - 0.5)
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    budget = _Budget(spec.max_iterations)
    state_valid = grid.state_valid
    tick = budget.tick
    roots = _RECORDED_TREES.get(spec.ompl_class) if spec.search_space == "auto" and spec.has_planner_data else None
    motions: Optional[list] = [] if roots is not None else None
    valid_states: list = []
    record_state = valid_states.append if roots is not None and "valid" in roots else None

    def valid(state) -> bool:
        tick()
        ok = state_valid(state)
        if ok and record_state is not None:
            record_state(tuple(state[k] for k in range(nd)))
        return ok

    si.setStateValidityChecker(valid)
    mv = _motion_validator_class()(si, grid, budget, motions)
    si.setMotionValidator(mv)
    si.setup()
    ss = og.SimpleSetup(si)
    s_state = si.allocState()
    g_state = si.allocState()
    for k in range(nd):
        s_state[k] = float(start[k])
        g_state[k] = float(goal[k])
    ss.setStartAndGoalStates(s_state, g_state, spec.goal_threshold)
    objective = ob.PathLengthOptimizationObjective(si)
    objective.setCostThreshold(ob.Cost(math.inf if spec.mode == "first" else 0.0))
    ss.setOptimizationObjective(objective)
    planner = getattr(og, spec.ompl_class)(si)
    setters = dict(_ompl_params_cached(spec.ompl_class))
    for k, v in spec.params:
        getattr(planner, setters[k][0])(v)
    ss.setPlanner(planner)
    ss.setup()
    # Only C++ conditions here (see _Budget); the iteration cap trips `ptc` from the callbacks.
    ptc = ob.timedPlannerTerminationCondition(spec.time_limit) if spec.time_limit is not None else ob.plannerNonTerminatingCondition()
    if spec.mode == "first":
        ptc = ob.plannerOrTerminationCondition(ptc, ob.exactSolnPlannerTerminationCondition(ss.getProblemDefinition()))
    budget.ptc = ptc
    t0 = time.perf_counter()
    status = ss.solve(ptc)
    solve_time = time.perf_counter() - t0
    mv.record = None  # the tree is complete; simplification's checks are not part of it
    iterations = budget.count
    budget.ptc = None
    pdef = ss.getProblemDefinition()
    exact = bool(pdef.hasExactSolution())
    approximate = bool(pdef.hasApproximateSolution()) and not exact
    simplified = interpolated = False
    simplify_time = 0.0
    path = np.zeros((0, nd))
    if exact or approximate:
        if exact and spec.simplify:
            t1 = time.perf_counter()
            ss.simplifySolution(0.0)
            simplify_time = time.perf_counter() - t1
            simplified = True
        geo = ss.getSolutionPath()
        if spec.interpolate is not False:
            if spec.interpolate is True:
                geo.interpolate()
            else:
                geo.interpolate(int(spec.interpolate))
            interpolated = True
        path = np.array([[s[k] for k in range(nd)] for s in geo.getStates()], dtype=np.float64).reshape(-1, nd)
        del geo
    if roots is not None:
        verts, ea, eb, nv = _recorded_tree(nd, roots, motions, valid_states, start, goal)
        if _RECORD_CHECK is not None:  # tests: compare the record with the planner data
            _RECORD_CHECK(spec, (verts, ea, eb, nv), _planner_data(ob, si, ss, nd))
    elif spec.has_planner_data:
        verts, ia, ib = _planner_data(ob, si, ss, nd)
        ea, eb, nv = verts[ia], verts[ib], len(verts)
    else:
        verts = ea = eb = np.zeros((0, nd))
        nv = 0
    status_code = int(status)
    # Release in dependency order: nothing may keep the Python motion validator alive past
    # the SpaceInformation that holds it (that is what nanobind would report as a leak).
    del ptc, status, pdef, planner, ss, s_state, g_state, objective
    del mv, valid, si, space, bounds
    return {
        "path": path,
        "exact": exact,
        "approximate": approximate,
        "status": status_code,
        "iterations": iterations,
        "solve_time": solve_time,
        "simplify_time": simplify_time,
        "simplified": simplified,
        "interpolated": interpolated,
        "has_planner_data": spec.has_planner_data and nv > 0,
        "expansions": nv,
        "vertices": verts,
        "edge_a": ea,
        "edge_b": eb,
    }


def _recorded_tree(nd: int, roots, motions: list, valid_states: list, start, goal):
    """Vertices ``float64[V, nd]``, edge endpoints ``float64[E, nd]`` twice, and the vertex
    count, from the callbacks' record (see ``_RECORDED_TREES``); no planner-data export."""
    seg = np.asarray(motions, np.float64).reshape(-1, 2 * nd)
    pts = [np.asarray(valid_states, np.float64).reshape(-1, nd)]
    if "valid" in roots:  # every accepted sample is a milestone (start and goal are checked twice)
        nv = len(set(valid_states))
    else:  # a tree: one new vertex per successful motion, plus the roots
        nv = len(roots) + len(seg)
    if "start" in roots:
        pts.append(np.asarray(start, np.float64).reshape(1, nd))
    if "goal" in roots:
        pts.append(np.asarray(goal, np.float64).reshape(1, nd))
    return np.concatenate(pts), seg[:, :nd], seg[:, nd:], nv


def _planner_data(ob, si, ss, nd: int):
    """Vertices ``float64[V, nd]`` and edge endpoint indices of the planner's tree/roadmap.

    The bindings offer no bulk export (PLY/GraphML text round coordinates), so this is one
    pass of ``getVertex``/``getEdges`` calls collected into lists, converted with
    ``np.fromiter`` (no per-edge Python work besides the bindings' own list).
    """
    pd = ob.PlannerData(si)
    ss.getPlannerData(pd)
    nv = pd.numVertices()
    get_vertex = pd.getVertex
    get_edges = pd.getEdges
    states = [get_vertex(i).getState() for i in range(nv)]
    if nd == 2:
        flat = itertools.chain.from_iterable((st[0], st[1]) for st in states)
    else:
        flat = itertools.chain.from_iterable((st[0], st[1], st[2]) for st in states)
    verts = np.fromiter(flat, np.float64, nv * nd).reshape(nv, nd)
    outs = [get_edges(i) for i in range(nv)]
    del states, pd
    lens = np.fromiter(map(len, outs), np.int64, nv)
    ne = int(lens.sum())
    if ne == 0:
        return verts, np.zeros((0,), np.int64), np.zeros((0,), np.int64)
    dst = np.fromiter(itertools.chain.from_iterable(outs), np.int64, ne)
    src = np.repeat(np.arange(nv, dtype=np.int64), lens)
    # Roadmaps store each edge twice: keep one per unordered pair (sort + neighbour compare,
    # several times faster than np.unique here).
    keys = np.minimum(src, dst) * nv + np.maximum(src, dst)
    keys.sort()
    keys = keys[np.concatenate(([True], keys[1:] != keys[:-1]))]
    return verts, keys // nv, keys % nv


def _solve_python(spec: _Spec, grid: ExactGrid, start, goal, extent, seed: int) -> dict:
    from ompl import util as ou

    rng = ou.RNG(seed)
    stop, count = _stop_fn(spec)
    t0 = time.perf_counter()
    sol = spec.python_fn(grid, start, goal, rng, stop, extent=np.asarray(extent, np.float64), goal_threshold=spec.goal_threshold, **dict(spec.params))
    solve_time = time.perf_counter() - t0
    path = np.asarray(sol.path, np.float64).reshape(-1, grid.ndim)
    interpolated = False
    if spec.interpolate is not False and len(path) > 1:
        path = _interpolate(path, spec.interpolate)
        interpolated = True
    return {
        "path": path,
        "exact": bool(sol.exact),
        "approximate": False,
        "status": -1,
        "iterations": count[0],
        "solve_time": solve_time,
        "simplify_time": 0.0,
        "simplified": False,
        "interpolated": interpolated,
        "has_planner_data": True,
        "expansions": len(sol.vertices),
        "vertices": np.asarray(sol.vertices, np.float64).reshape(-1, grid.ndim),
        "edge_a": np.asarray(sol.vertices, np.float64)[sol.edges[:, 0]] if len(sol.edges) else np.zeros((0, grid.ndim)),
        "edge_b": np.asarray(sol.vertices, np.float64)[sol.edges[:, 1]] if len(sol.edges) else np.zeros((0, grid.ndim)),
    }


def _interpolate(path: np.ndarray, how) -> np.ndarray:
    """Inserts points along ``path`` like OMPL's PathGeometric::interpolate (segments <= 1 cell
    for True, else ``how`` points in total, spread in proportion to segment length)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    if how is True:
        pieces = np.maximum(1, np.ceil(seg)).astype(int)
    else:
        extra = max(0, int(how) - len(path))
        total = seg.sum()
        pieces = 1 + (np.floor(extra * seg / total).astype(int) if total > 0 else np.zeros(len(seg), int))
    out = [path[:1]]
    for p, q, n in zip(path[:-1], path[1:], pieces):
        t = (np.arange(1, n + 1) / n)[:, None]
        out.append(p + t * (q - p))
    return np.concatenate(out, axis=0)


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
    for k in ("solve_time", "simplify_time", "time", "rss_growth_mb"):
        extras[k] = jnp.asarray(np.asarray([r[k] for r in rows], np.float32))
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
        time_limit: Optional[float] = 1.0,
        max_iterations: Optional[int] = None,
        mode: str = "first",
        simplify: bool = False,
        interpolate=False,
        goal_threshold: float = DEFAULT_GOAL_THRESHOLD,
        workers: Optional[int] = None,
        executor: Optional[cf.Executor] = None,
        chunk_size: Optional[int] = None,
        log_level: str = "none",
        search_space: str = "auto",
        **params,
    ) -> OMPLPlanner:
        if time_limit is None and max_iterations is None:
            raise ValueError(f"planner {name!r}: give time_limit and/or max_iterations, else an unsolvable map never ends")
        if time_limit is not None and not (isinstance(time_limit, (int, float)) and time_limit > 0 and math.isfinite(time_limit)):
            raise ValueError(f"planner {name!r}: time_limit must be a positive number of seconds or None, got {time_limit!r}")
        if max_iterations is not None and (isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1):
            raise ValueError(f"planner {name!r}: max_iterations must be a positive int or None, got {max_iterations!r}")
        if mode not in ("first", "full"):
            raise ValueError(f"planner {name!r}: mode must be 'first' (stop at the first solution) or 'full' (use the whole budget), got {mode!r}")
        if not isinstance(simplify, bool):
            raise TypeError(f"planner {name!r}: simplify must be a bool, got {simplify!r}")
        if not (interpolate is False or interpolate is True or (isinstance(interpolate, (int, np.integer)) and interpolate >= 2)):
            raise ValueError(f"planner {name!r}: interpolate must be False, True or a state count >= 2, got {interpolate!r}")
        if not (0 < float(goal_threshold) < 0.5):
            raise ValueError(f"planner {name!r}: goal_threshold must lie in (0, 0.5) cells (eval's success radius is 0.5), got {goal_threshold!r}")
        if log_level not in _LOG_LEVELS:
            raise ValueError(f"planner {name!r}: log_level must be one of {_LOG_LEVELS}, got {log_level!r}")
        if workers is not None and (not isinstance(workers, (int, np.integer)) or workers < 1):
            raise ValueError(f"planner {name!r}: workers must be a positive int or None, got {workers!r}")
        if executor is not None and not hasattr(executor, "submit"):
            raise TypeError(f"planner {name!r}: executor must be a concurrent.futures.Executor, got {type(executor).__name__}")
        if search_space not in _SEARCH_SPACES:
            raise ValueError(f"planner {name!r}: search_space must be one of {_SEARCH_SPACES}, got {search_space!r}")
        if chunk_size is not None and (not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1):
            raise ValueError(f"planner {name!r}: chunk_size must be a positive int or None, got {chunk_size!r}")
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
        spec = _Spec(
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
        )
        return OMPLPlanner(name=name, spec=spec, workers=None if workers is None else int(workers), executor=executor, chunk_size=chunk_size)

    make_planner.__name__ = f"make_{name}"
    make_planner.__doc__ = f"OMPL {cls_name} (geometric), exact grid collision checks" if cls_name else None
    return make_planner


def _register_all() -> None:
    try:
        planners = available_planners()
    except ImportError:  # OMPL missing: the JAX planners still work
        return
    for pid, cls_name in planners.items():
        register(pid, _factory(pid, cls_name), family="sampling", backend="ompl", dims=(2, 3), description=f"OMPL {cls_name} (geometric), exact grid collision checks", overwrite=True)


_register_all()
