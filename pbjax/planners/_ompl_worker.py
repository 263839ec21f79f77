"""The worker side of the OMPL adapter: what runs in a pool process to solve problems.

:func:`solve_chunk` is the function the executors run; it and its argument :class:`Spec` are
plain picklable values, so any ``concurrent.futures`` executor (a local process pool, Dask,
Ray) can run them. This module imports numpy, the exact grid geometry and (when solving)
OMPL and, for PRM's roadmap query, scipy's csgraph, never JAX (the default pool's workers, :mod:`pbjax.planners._procpool`, load only
this); the parent side, :mod:`pbjax.planners.ompl`, builds the specs, seeds and pools and
assembles the ``PlanResult``. Behaviour is documented there.

Memory per problem (``peak_memory_mb``): the growth of the bytes the C allocator holds for
the process, glibc ``mallinfo2()``'s ``uordblks + hblkhd`` (all arenas, so PRM's second
thread counts too), from just before the problem's OMPL objects are built to just after the
solve returns, with the planner and its tree or roadmap still alive. Structures that only
grow during a solve (trees, roadmaps) are at their peak then. Python objects in CPython's
small-object arenas are not malloc'd and not counted (so for the Python planners, sPRM and
RT, the figure is their numpy buffers only), and the first solve in a process also counts the
one-time allocations OMPL keeps (up to about 1 MB). Where ``mallinfo2`` is unavailable (not
glibc, or glibc < 2.33) it is estimated as ``expansions * (8 * nd + per-vertex bytes)`` with
the per-vertex bytes of ``ESTIMATE_VERTEX_BYTES_BY_CLASS`` (roadmaps) or
``ESTIMATE_VERTEX_BYTES`` (trees, the Python planners), and ``memory_measured`` is False.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import gc
import itertools
import math
import re
import time
from typing import Any, Callable, Optional

import numpy as np

from pbjax.planners._grid import ExactGrid, tree_trace, visited_cells

LOG_LEVELS = ("none", "error", "warn", "info", "debug")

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
_RECORD_CHECK: Optional[Callable] = None  # test hook: called with (spec, record, planner data) per solve


# Fallback memory estimate per planner vertex besides its state: OMPL 2.0.1's heap per vertex
# measured with mallinfo2 on 2D and 3D grids, about 120 bytes for the trees (RRT, RRT-Connect;
# RRT* 100-200, KPIECE1 less), about 1.2 kB for the roadmaps of PRM and FMT*.
ESTIMATE_VERTEX_BYTES = 128
ESTIMATE_VERTEX_BYTES_BY_CLASS = {"PRM": 1200, "PRMstar": 1200, "LazyPRM": 1200, "LazyPRMstar": 1200, "FMT": 1200, "BFMT": 1200}


class _MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]


@functools.lru_cache(maxsize=None)
def _mallinfo2():
    """glibc's ``mallinfo2`` as a ctypes function, or None where the C library lacks it."""
    try:
        fn = ctypes.CDLL(None).mallinfo2
    except (OSError, AttributeError):
        return None
    fn.restype = _MallInfo2
    fn.argtypes = []
    return fn


def heap_bytes() -> Optional[int]:
    """Bytes the C allocator holds for the process (``uordblks + hblkhd``), or None if unknown."""
    fn = _mallinfo2()
    if fn is None:
        return None
    m = fn()
    return int(m.uordblks) + int(m.hblkhd)


def snake_case(name: str) -> str:
    """Registry id of an OMPL class name: ``RRTConnect`` -> ``rrt_connect``, ``RRTstar`` -> ``rrt_star``."""
    s = re.sub(r"star$", "_star", name)
    s = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", s)
    return s.lower()


def ompl_geometric():
    """The ``ompl.geometric`` module (imported on first use)."""
    from ompl import geometric as og

    return og


@functools.lru_cache(maxsize=None)
def ompl_params_cached(cls_name: str) -> tuple:
    """:func:`ompl_params` as a tuple of items, computed once per class and process."""
    return tuple(ompl_params(cls_name).items())


_SETTER_SIG = re.compile(r"^set(\w+)\(self, (\w+): (bool|int|float)\) -> None")


def ompl_params(cls_name: str) -> dict:
    """``{snake name: (setter, python type)}`` from the scalar ``setX(value)`` methods of the class."""
    cls = getattr(ompl_geometric(), cls_name)
    out = {}
    for attr in dir(cls):
        if not attr.startswith("set") or attr in ("setName", "setProblemDefinition", "setup"):
            continue
        doc = getattr(cls, attr).__doc__ or ""
        m = _SETTER_SIG.match(doc.splitlines()[0] if doc else "")
        if m:
            out[snake_case(m.group(1))] = (attr, {"bool": bool, "int": int, "float": float}[m.group(3)])
    return out


@dataclasses.dataclass(frozen=True)
class Spec:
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
    trace: bool = False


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
                self.on_edge = None  # called with the endpoints of every successful check

            def checkMotion(self, s1, s2):
                self.budget.tick()
                if self.nd == 2:
                    m = (s1[0], s1[1], s2[0], s2[1])
                    ok = self.free2(*m)
                else:
                    m = (s1[0], s1[1], s1[2], s2[0], s2[1], s2[2])
                    ok = self.free3(*m)
                if ok:
                    if self.record is not None:
                        self.record.append(m)
                    if self.on_edge is not None:
                        self.on_edge(m)
                return ok

        _MV = ExactMotionValidator
    return _MV


class _Budget:
    """Counts collision checks; past ``cap`` it trips ``ptc`` (an OMPL termination condition)
    and records that it did (``tripped``).

    The budget is enforced from the collision-check callbacks, not by a Python termination
    condition: OMPL planners that grow a roadmap in a second thread (PRM) deadlock on a
    Python-evaluated termination condition, while callbacks from that thread are fine.
    """

    def __init__(self, cap):
        self.cap = cap
        self.count = 0
        self.ptc = None
        self.tripped = False

    def tick(self) -> None:
        self.count += 1
        if self.cap is not None and self.count > self.cap and self.ptc is not None:
            self.tripped = True
            self.ptc.terminate()


_MV = None


def _log_level(name: str):
    from ompl import util as ou

    return {"none": ou.LOG_NONE, "error": ou.LOG_ERROR, "warn": ou.LOG_WARN, "info": ou.LOG_INFO, "debug": ou.LOG_DEBUG}[name]


def solve_chunk(spec: Spec, occ: np.ndarray, start: np.ndarray, goal: np.ndarray, extent: np.ndarray, seeds: np.ndarray) -> list:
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


def _solve_one(spec: Spec, occ, start, goal, extent, seed: int) -> dict:
    t_begin = time.perf_counter()
    grid = ExactGrid(occ)
    start_f = np.asarray(start, np.float64)
    goal_f = np.asarray(goal, np.float64)
    if spec.ompl_class is None:
        out = _solve_python(spec, grid, start_f, goal_f, extent, seed)
    else:
        collect = gc.isenabled()
        gc.disable()  # a garbage collection freeing older objects mid-solve would read as negative solve memory
        try:
            out = _solve_ompl(spec, grid, start_f, goal_f, extent, seed)
        finally:
            if collect:
                gc.enable()
    path = out["path"]
    out["goal_appended"] = False
    if out["exact"] and len(path) and not np.array_equal(path[-1], goal_f) and grid.segment_free(path[-1], goal_f):
        path = np.concatenate([path, goal_f[None]], axis=0)
        out["goal_appended"] = True
    if len(path) and not np.array_equal(path[0], start_f):
        # an approximate "solution" that does not begin at the start (AORRTC returns the goal
        # alone when the goal is walled off) is no path: returning it would read as a
        # failure with no distance left
        path = np.zeros((0, start_f.size), np.float64)
        out["approximate"] = False
    out["path"] = path
    out["path_checked"] = bool(len(path)) and grid.path_free(path)
    if out["exact"] and not (
        out["path_checked"] and np.array_equal(path[0], start_f) and np.linalg.norm(path[-1] - goal_f) <= spec.goal_threshold + 1e-9
    ):
        out["exact"] = False  # a claimed solution that fails the re-check (AORRTC, see module doc)
    verts, ea, eb = out.pop("vertices"), out.pop("edge_a"), out.pop("edge_b")
    out["visited"] = visited_cells(verts, ea, eb, occ.shape)
    if spec.trace:
        roots = (start_f, goal_f) if spec.ompl_class in _TWO_ROOTS else (start_f,)
        out["trace_points"], out["trace_parent"] = tree_trace(roots, ea, eb, verts)
    out["seed"] = seed
    out["time"] = time.perf_counter() - t_begin
    if out["memory_bytes"] is None:  # no mallinfo2: the documented estimate
        out["memory_bytes"] = out["expansions"] * (8 * grid.ndim + ESTIMATE_VERTEX_BYTES_BY_CLASS.get(spec.ompl_class, ESTIMATE_VERTEX_BYTES))
        out["memory_measured"] = False
    else:
        out["memory_measured"] = True
    out["peak_memory_mb"] = max(0, out.pop("memory_bytes")) / 2**20
    return out


def _stop_fn(spec: Spec):
    """``stop()`` for the Python planners: each call is one collision check against the budget.

    Returns ``(stop, count, hit)``: ``count[0]`` calls so far; ``hit`` the bound that first
    said stop (``"iterations"`` or ``"time"``), else empty.
    """
    deadline = None if spec.time_limit is None else time.perf_counter() + spec.time_limit
    cap = spec.max_iterations
    count = [0]
    hit: list = []
    perf = time.perf_counter

    def stop() -> bool:
        count[0] += 1
        if cap is not None and count[0] > cap:
            hit[:] = hit or ["iterations"]
            return True
        if deadline is not None and perf() >= deadline:
            hit[:] = hit or ["time"]
            return True
        return False

    return stop, count, hit


def _solve_ompl(spec: Spec, grid: ExactGrid, start, goal, extent, seed: int) -> dict:
    from ompl import base as ob
    from ompl import util as ou

    og = ompl_geometric()
    nd = grid.ndim
    stepped = spec.ompl_class in STEPPED_ROADMAPS
    if stepped:  # for _grow_roadmap's query; loaded before the heap is measured and the clock starts
        import scipy.sparse.csgraph  # noqa: F401
    heap0 = heap_bytes()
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
    setters = dict(ompl_params_cached(spec.ompl_class))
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
    if stepped:
        geo_stepped, status = _grow_roadmap(ob, og, spec, ss, planner, mv, ptc, start, goal, nd)
    else:
        status = ss.solve(ptc)
    solve_time = time.perf_counter() - t0
    heap1 = heap_bytes()  # the planner and its tree / roadmap are alive until the `del` below
    hit_iterations = budget.tripped
    hit_time = not hit_iterations and spec.time_limit is not None and solve_time >= spec.time_limit
    mv.record = None  # the tree is complete; simplification's checks are not part of it
    iterations = budget.count
    budget.ptc = None
    pdef = ss.getProblemDefinition()
    if stepped:
        exact, approximate = geo_stepped is not None, False
    else:
        exact = bool(pdef.hasExactSolution())
        approximate = bool(pdef.hasApproximateSolution()) and not exact
    simplified = interpolated = False
    simplify_time = 0.0
    path = np.zeros((0, nd))
    if exact or approximate:
        if exact and spec.simplify:
            t1 = time.perf_counter()
            if stepped:
                ss.getPathSimplifier().simplifyMax(geo_stepped)
            else:
                ss.simplifySolution(0.0)
            simplify_time = time.perf_counter() - t1
            simplified = True
        geo = geo_stepped if stepped else ss.getSolutionPath()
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
        if spec.trace:  # edges by their newer vertex: the planner data numbers vertices as they were added
            o = np.lexsort((ia, ib))
            ia, ib = ia[o], ib[o]
        ea, eb, nv = verts[ia], verts[ib], len(verts)
    else:
        verts = ea = eb = np.zeros((0, nd))
        nv = 0
    status_code = int(status)
    # Release in dependency order: nothing may keep the Python motion validator alive past
    # the SpaceInformation that holds it (that is what nanobind would report as a leak).
    geo_stepped = None
    del ptc, status, pdef, planner, ss, s_state, g_state, objective
    del mv, valid, si, space, bounds
    return {
        "path": path,
        "exact": exact,
        "approximate": approximate,
        "status": status_code,
        "iterations": iterations,
        "hit_max_iterations": hit_iterations,
        "hit_time_limit": hit_time,
        "memory_bytes": None if heap0 is None or heap1 is None else heap1 - heap0,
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


# Roadmap planners whose OMPL ``solve`` is not reproducible: it grows the roadmap in the
# calling thread while a second thread polls for a solution every millisecond (so where the
# growth stops depends on the clock), and it alternates sampling with random-walk expansion
# by wall-clock time (``magic::ROADMAP_BUILD_TIME``). The adapter grows their roadmaps
# itself instead (:func:`_grow_roadmap`), in one thread, by sampling only.
STEPPED_ROADMAPS = ("PRM", "PRMstar")


def _grow_roadmap(ob, og, spec: Spec, ss, planner, mv, ptc, start, goal, nd: int):
    """Grow a PRM / PRM* roadmap reproducibly; the solution path (``PathGeometric`` or None)
    and the OMPL status code.

    One ``solve`` with an already-terminated condition adds the start and goal milestones
    (PRM's own code, which returns at once), then ``growRoadmapPtc`` samples milestones and
    connects each to its neighbours (k nearest for PRM, k log n for PRM*), all in this
    thread. Every successful connection (a successful motion check, exactly when PRM adds
    an edge) joins two components of a union-find kept here; in ``mode="first"`` the growth
    stops after the milestone that joins the start's and the goal's components, otherwise at
    the iteration budget or the time limit. The path is the shortest start-goal path on the
    final roadmap (Dijkstra over the planner data, edge cost the Euclidean length, which is
    the cost PRM's own query minimises). With the same seed and no time limit hit, the same
    roadmap and path result, whatever the load.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    done = ob.plannerAlwaysTerminatingCondition() if hasattr(ob, "plannerAlwaysTerminatingCondition") else None
    if done is None:
        done = ob.plannerNonTerminatingCondition()
        done.terminate()
    ss.solve(done)  # adds the start and goal milestones, grows nothing
    s_key = tuple(float(v) for v in start)
    g_key = tuple(float(v) for v in goal)
    parent: dict = {}

    def find(x):
        root = x
        while parent.get(root, root) != root:
            root = parent[root]
        while parent.get(x, x) != root:
            parent[x], x = root, parent[x]
        return root

    connected = [False]
    first = spec.mode == "first"

    def on_edge(m) -> None:
        a, b = find(tuple(m[:nd])), find(tuple(m[nd:]))
        if a != b:
            parent[a] = b
            if find(s_key) == find(g_key):
                connected[0] = True
                if first:
                    ptc.terminate()  # checked by growRoadmap after this milestone's connections

    mv.on_edge = on_edge
    if not (first and np.array_equal(start, goal)):
        planner.growRoadmapPtc(ptc)
    mv.on_edge = None
    verts, ia, ib = _planner_data(ob, ss.getSpaceInformation(), ss, nd)
    s_at = np.flatnonzero(np.all(verts == np.asarray(s_key), axis=1))
    g_at = np.flatnonzero(np.all(verts == np.asarray(g_key), axis=1))
    geo = None
    if len(s_at) and len(g_at):
        si_, gi = int(s_at[0]), int(g_at[0])
        w = np.linalg.norm(verts[ia] - verts[ib], axis=1)
        g = coo_matrix((w, (ia, ib)), shape=(len(verts), len(verts))).tocsr()
        dist, pred = dijkstra(g, directed=False, indices=si_, return_predecessors=True)
        if np.isfinite(dist[gi]):
            order = [gi]
            while order[-1] != si_:
                order.append(int(pred[order[-1]]))
            si = ss.getSpaceInformation()
            geo = og.PathGeometric(si)
            state = si.allocState()
            for i in reversed(order):
                for k in range(nd):
                    state[k] = float(verts[i, k])
                geo.append(state)
    status = ob.PlannerStatus(ob.PlannerStatus.EXACT_SOLUTION if geo is not None else ob.PlannerStatus.TIMEOUT)
    return geo, status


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


#: the planners whose tree grows from the goal too (their trace has two roots)
_TWO_ROOTS = frozenset({"RRTConnect", "BKPIECE1", "LBKPIECE1", "BFMT"})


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


def _solve_python(spec: Spec, grid: ExactGrid, start, goal, extent, seed: int) -> dict:
    from ompl import util as ou

    heap0 = heap_bytes()
    rng = ou.RNG(seed)
    stop, count, hit = _stop_fn(spec)
    t0 = time.perf_counter()
    sol = spec.python_fn(grid, start, goal, rng, stop, extent=np.asarray(extent, np.float64), goal_threshold=spec.goal_threshold, **dict(spec.params))
    solve_time = time.perf_counter() - t0
    heap1 = heap_bytes()  # `sol` (the tree / roadmap) is alive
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
        "hit_max_iterations": hit == ["iterations"],
        "hit_time_limit": hit == ["time"],
        "memory_bytes": None if heap0 is None or heap1 is None else heap1 - heap0,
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
