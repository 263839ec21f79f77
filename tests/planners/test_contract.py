"""The planner contract (DESIGN.md §2-§4): every registered planner through the same checks.

Parametrised over ``pbjax.planners.names()``, so a new planner gets these checks by
registering itself. Each planner is run on small hand-built 2D maps (16x16) and, when its
``info(name).dims`` include 3, 3D maps (8x8x8), and checked for:

- the shapes and dtypes of its :class:`~pbjax.types.PlanResult` (``validate_result``, padding);
- paths that start at the start and are legal under the planner's own movement model
  (``movement_of(planner)``), by the plain numpy checkers of :mod:`pbjax.moves` (the grid
  rule for integer unit-step paths, the supercover rule for continuous ones, as eval decides);
- start to goal on every solvable map for the complete (graph) planners;
- failure as data on unsolvable maps: no raise, no hang, no path that ends at the goal;
- determinism for a fixed key;
- one trace per shape for the JAX planners (a second batch of the same shape compiles nothing).

Solvability comes from an independent oracle: start and goal lie in one face-connected
component of the free cells (scipy), which every movement model can traverse.
"""

from __future__ import annotations

import contextlib
import functools
import time

import jax
import numpy as np
import pytest
from scipy import ndimage

import pbjax
from pbjax.moves import MovementModel, continuous_path_is_legal, path_is_legal
from pbjax.planners import info, make, names
from pbjax.planners.registry import movement_of
from pbjax.types import validate_result

# (name, nd) for every registered planner and every dimension it supports
CASES = [pytest.param(n, nd, id=f"{n}-{nd}d") for n in names() for nd in (2, 3) if nd in info(n).dims]
JAX_CASES = [c for c in CASES if info(c.values[0]).backend == "jax"]

# OMPL planners: on the solvable maps a budget of collision checks with an ample clock (a run
# cut by the clock is not reproducible); on the unsolvable maps, where every run spends its
# whole budget, a short clock
OMPL_SOLVE = dict(time_limit=30.0, max_iterations=5000, workers=1)
OMPL_FAIL = dict(time_limit=0.05, workers=1)
# options of the JAX planners under test, where a default only sizes the work: MPNet pads every
# batch to ``chunk`` problems (default 256) and replans all of them, so the contract's batches of
# 2-3 problems ran (and compiled) 256-wide; a chunk of 4 still pads them, at 1/64 the work
SIZE_OPTIONS = {"mpnet": dict(chunk=4), "mpnet_hybrid": dict(chunk=4)}
# planners that are not reproducible for a fixed key (none: PRM and PRM* grow their roadmaps
# in one thread since the adapter drives them itself, pbjax.planners.ompl's module docstring)
NOT_REPRODUCIBLE: set = set()

# the events JAX records for each new trace and each XLA compile
_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/backend_compile_duration")

# ---------------------------------------------------------------------------------------------
# maps


def _component_pair(occ, rng):
    """A start and a goal in the largest face-connected free component of ``occ``, far apart."""
    lab, _ = ndimage.label(~occ)
    sizes = np.bincount(lab.ravel())[1:]
    cells = np.argwhere(lab == 1 + int(np.argmax(sizes)))
    start = cells[rng.integers(len(cells))]
    far = np.linalg.norm(cells - start, axis=1)
    goal = cells[rng.choice(np.argsort(far)[-max(1, len(cells) // 8) :])]
    return start, goal


def _solvable(nd, seed):
    """Three (2D) or two (3D) solvable problems: a wall with a gap, then random fills."""
    rng = np.random.default_rng(seed)  # test data only
    n = 16 if nd == 2 else 8
    shape = (n,) * nd
    occs, starts, goals = [], [], []
    wall = np.zeros(shape, bool)
    wall[(slice(None),) * (nd - 1) + (n // 2,)] = True
    gap = tuple(int(g) for g in rng.integers(1, n - 1, nd - 1))
    wall[gap + (n // 2,)] = False
    occs.append(wall)
    starts.append((n // 2,) * (nd - 1) + (1,))
    goals.append((n // 2 - 1,) * (nd - 1) + (n - 2,))
    for density in (0.2, 0.3)[: 3 - len(occs) - (nd == 3)]:
        occ = rng.random(shape) < density
        s, g = _component_pair(occ, rng)
        occs.append(occ)
        starts.append(s)
        goals.append(g)
    for occ, s, g in zip(occs, starts, goals):
        lab, _ = ndimage.label(~occ)
        assert lab[tuple(s)] == lab[tuple(g)] != 0 and tuple(s) != tuple(g)
    return pbjax.make_problems(np.stack(occs), np.asarray(starts), np.asarray(goals))


def _unsolvable(nd):
    """The same batch size as :func:`_solvable`: the goal boxed in, the start boxed in, a wall."""
    n = 16 if nd == 2 else 8
    shape = (n,) * nd
    s, g = (2,) * nd, (n - 3,) * nd
    occs = []
    for boxed in (g, s):
        occ = np.zeros(shape, bool)
        occ[tuple(slice(c - 1, c + 2) for c in boxed)] = True
        occ[boxed] = False  # every neighbour blocked: no move in or out under any model
        occs.append(occ)
    wall = np.zeros(shape, bool)
    wall[(slice(None),) * (nd - 1) + (n // 2,)] = True
    occs.append(wall)
    occs = occs[: 3 if nd == 2 else 2]
    b = len(occs)
    return pbjax.make_problems(np.stack(occs), np.tile(s, (b, 1)), np.tile(g, (b, 1)))


PROBLEMS = {
    "solvable": functools.lru_cache(None)(lambda nd: _solvable(nd, 0)),
    "solvable_b": functools.lru_cache(None)(lambda nd: _solvable(nd, 1)),
    "unsolvable": functools.lru_cache(None)(_unsolvable),
}


# ---------------------------------------------------------------------------------------------
# planners and their results (cached: one planner object and one plan per case)


def _planner(name, fail_budget=False):
    """The planner under test (one object per name: a learned planner compiles per object)."""
    if info(name).backend == "ompl":
        return _make(name, **(OMPL_FAIL if fail_budget else OMPL_SOLVE))
    return _make(name, **SIZE_OPTIONS.get(name, {}))


@functools.lru_cache(None)
def _make(name, **options):
    return make(name, **options)


def _plan(name, nd, which, seed=0):
    p = PROBLEMS[which](nd)
    planner = _planner(name, fail_budget=which == "unsolvable")
    t = time.perf_counter()
    res = jax.block_until_ready(planner.plan(jax.random.key(seed), p))
    return p, res, time.perf_counter() - t


_cached_plan = functools.lru_cache(None)(_plan)


def _is_grid_path(path):
    """Eval's rule: integer waypoints and unit steps make a grid path, anything else is continuous."""
    return bool(np.all(path == np.round(path)) and (len(path) < 2 or np.abs(np.diff(path, axis=0)).max() <= 1))


def _legal(planner, occ, path, n, *, start, goal=None):
    """Reference legality of one path under the planner's movement model (grid or continuous)."""
    path = np.asarray(path, np.float64)[:n]
    if _is_grid_path(path):
        return path_is_legal(occ, path, start=start, goal=goal, movement=movement_of(planner))
    return continuous_path_is_legal(occ, path, start=start, goal=goal)


def _rows(p, res):
    occ, start, goal = np.asarray(p.occupancy), np.asarray(p.start), np.asarray(p.goal)
    path, plen = np.asarray(res.path), np.asarray(res.path_len)
    for i in range(p.batch_size):
        yield i, occ[i], start[i], goal[i], path[i], int(plen[i])


# ---------------------------------------------------------------------------------------------
# the contract


@pytest.mark.parametrize("name", names())
def test_planner_exposes_its_movement_model(name):
    planner = _planner(name)
    assert isinstance(getattr(planner, "movement", None), MovementModel), f"{name}: planner.movement = {getattr(planner, 'movement', None)!r}"
    assert movement_of(planner) is planner.movement


@pytest.mark.parametrize("name, nd", CASES)
@pytest.mark.parametrize("which", ["solvable", "unsolvable"])
def test_result_shapes(name, nd, which):
    p, res, _ = _cached_plan(name, nd, which)
    validate_result(res, p)
    assert np.dtype(res.path.dtype) == np.float32 and np.dtype(res.path_len.dtype) == np.int32
    assert np.dtype(res.expansions.dtype).kind in "iu" and np.all(np.asarray(res.expansions) >= 0)
    L = res.path.shape[1]
    for i, _, _, _, path, n in _rows(p, res):
        assert 0 <= n <= L, (name, i, n, L)
        if n:  # padded past path_len by repeating the last waypoint
            np.testing.assert_array_equal(path[n:], np.broadcast_to(path[n - 1], (L - n, nd)), err_msg=f"{name} problem {i}")


@pytest.mark.parametrize("name, nd", CASES)
def test_paths_are_legal_and_start_at_start(name, nd):
    p, res, _ = _cached_plan(name, nd, "solvable")
    planner = _planner(name)
    complete = info(name).family == "graph"
    for i, occ, start, goal, path, n in _rows(p, res):
        if complete:  # the graph planners solve every solvable map
            assert n > 0, f"{name}: no path on solvable problem {i}"
        if n:
            assert _legal(planner, occ, path, n, start=start, goal=goal if complete else None), (
                f"{name} under {movement_of(planner)}: illegal path on problem {i}: {path[:n].tolist()}"
            )


@pytest.mark.parametrize("name, nd", CASES)
def test_failure_is_data(name, nd):
    p, res, elapsed = _cached_plan(name, nd, "unsolvable")
    validate_result(res, p)
    budget = 30.0 + (OMPL_FAIL["time_limit"] * p.batch_size if info(name).backend == "ompl" else 0.0)
    assert elapsed < budget, f"{name}: {elapsed:.1f} s on {p.batch_size} unsolvable problems"
    planner = _planner(name, fail_budget=True)
    for i, occ, start, goal, path, n in _rows(p, res):
        if n:  # a partial path is allowed: legal, from the start, and not at the goal
            assert _legal(planner, occ, path, n, start=start), f"{name}: illegal partial path on problem {i}: {path[:n].tolist()}"
            assert np.linalg.norm(path[n - 1] - goal) > 0.5, f"{name}: path to an unreachable goal on problem {i}"


def _same(a, b, where):
    if a is None or b is None:
        assert a is None and b is None, where
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)


@pytest.mark.parametrize("name, nd", CASES)
def test_deterministic_for_a_fixed_key(name, nd):
    if name in NOT_REPRODUCIBLE:
        pytest.skip(f"{name} grows its roadmap in a thread raced against the clock")
    p, a, _ = _cached_plan(name, nd, "solvable")
    _, b, _ = _plan(name, nd, "solvable")
    for field in ("path", "path_len", "visited", "expansions"):
        _same(getattr(a, field), getattr(b, field), f"{name}: {field}")
    assert set(a.extras) == set(b.extras), name
    ompl = info(name).backend == "ompl"
    for k in a.extras:
        if ompl and np.dtype(a.extras[k].dtype).kind == "f":
            continue  # the OMPL adapter's float extras are wall-clock times and memory
        _same(a.extras[k], b.extras[k], f"{name}: extras[{k!r}]")


@contextlib.contextmanager
def _compiles():
    """Collects ``(event, function name)`` for every trace and XLA compile inside the block."""
    seen = []

    def listener(event, duration, **kw):
        if event in _COMPILE_EVENTS:
            seen.append((event.rsplit("/", 1)[-1], kw.get("fun_name")))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def test_compile_counter_sees_a_compile():
    """The trace counter below is not vacuous: a fresh jitted function is seen."""
    with _compiles() as seen:
        jax.block_until_ready(jax.jit(lambda x: x * 3 + 1)(np.arange(7.0)))
    assert {"jaxpr_trace_duration", "backend_compile_duration"} <= {e for e, _ in seen}, seen


@pytest.mark.parametrize("name, nd", JAX_CASES)
def test_one_trace_per_shape(name, nd):
    _cached_plan(name, nd, "solvable")  # compiles for this shape
    p = PROBLEMS["solvable_b"](nd)
    planner = _planner(name)
    with _compiles() as seen:
        jax.block_until_ready(planner.plan(jax.random.key(1), p))
    assert not seen, f"{name}: a second batch of the same shape traced or compiled {seen}"
