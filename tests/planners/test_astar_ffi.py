"""The compiled CPU kernel of ``astar`` (pbjax/planners/_csrc/astar_ffi.cc) against oracles it
did not compute: MovingAI's optimal lengths (2D street, game and maze maps, a Warframe voxel
map) and scipy's Dijkstra on random maps under every movement model, plus the definition of
A*'s closed set (with a consistent heuristic it closes every cell with ``g* + h < C*`` and none
with ``g* + h > C*``), failure cases, and agreement with the JAX kernel.

The move graph for scipy is built here with numpy slicing from :func:`pbjax.moves.sweep_offsets`
(the sub-box rule of DESIGN.md §3), not from pbjax.grid.
"""

from __future__ import annotations

import math
import warnings
import zlib

import jax
import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

import pbjax.planners as planners
from pbjax.maps.io.movingai import load_movingai
from pbjax.maps.io.voxel import load_voxel
from pbjax.moves import MovementModel, moves, path_cost, path_is_legal, sweep_offsets
from pbjax.planners import astar as astar_mod
from pbjax.types import make_problems

REL = 1e-5


def compiled(**options):
    """``astar`` on its compiled kernel (``impl="auto"`` picks it on the CPU as well)."""
    return planners.make("astar", impl="compiled", **options)


# ---------------------------------------------------------------------------------------------
# oracles


def move_graph(occ: np.ndarray, movement: MovementModel) -> csr_matrix:
    """The legal move graph of one map (``occ`` True = blocked; outside is blocked)."""
    nd = occ.ndim
    pad = np.pad(~occ, 1, constant_values=False)
    idx = np.arange(occ.size).reshape(occ.shape)
    pidx = np.pad(idx, 1, constant_values=-1)
    rows, cols, w = [], [], []
    for d in moves(nd, movement.connectivity):
        need = [d] if movement.corner_cutting else list(sweep_offsets(d))
        ok = ~occ
        for c in need:
            ok = ok & pad[tuple(slice(1 + ci, n + 1 + ci) for ci, n in zip(c, occ.shape))]
        target = pidx[tuple(slice(1 + di, n + 1 + di) for di, n in zip(d, occ.shape))]
        rows.append(idx[ok])
        cols.append(target[ok])
        w.append(np.full(int(ok.sum()), 1.0 if movement.unit_cost else float(np.linalg.norm(d))))
    return csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(occ.size, occ.size))


def exact_h(delta: np.ndarray, movement: MovementModel) -> np.ndarray:
    """Empty-grid cost of ``delta`` in float64 (the heuristic, written out independently)."""
    d = np.sort(np.abs(delta).astype(np.float64), axis=-1)
    conn = movement.connectivity_for(d.shape[-1])
    if conn in (4, 6):
        return d.sum(-1)
    if movement.unit_cost:
        return d[..., -1] if conn in (8, 26) else np.maximum(d[..., -1], np.ceil(d.sum(-1) / 2))
    if d.shape[-1] == 2:
        return d[..., 1] - d[..., 0] + math.sqrt(2) * d[..., 0]
    return math.sqrt(3) * d[..., 0] + math.sqrt(2) * (d[..., 1] - d[..., 0]) + d[..., 2] - d[..., 1]


def random_problems(rng, b, shape, density):
    """``b`` random maps with a free start and goal each (possibly unreachable from each other)."""
    occ = rng.random((b,) + shape) < density
    start, goal = [], []
    for o in occ:
        free = np.argwhere(~o)
        while len(free) < 2:
            o[tuple(rng.integers(0, shape))] = False
            free = np.argwhere(~o)
        i, j = rng.choice(len(free), 2, replace=False)
        start.append(free[i])
        goal.append(free[j])
    return make_problems(occ, np.array(start), np.array(goal))


def check_vs_scipy(problems, r, movement: MovementModel):
    """Costs, legality, expansion counts and the closed set of every problem against scipy."""
    occs = np.asarray(problems.occupancy)
    unreachable = 0
    for i in range(problems.batch_size):
        occ, s, g = occs[i], np.asarray(problems.start[i]), np.asarray(problems.goal[i])
        dist = dijkstra(move_graph(occ, movement), indices=np.ravel_multi_index(s, occ.shape)).reshape(occ.shape)
        best = dist[tuple(g)]
        n = int(r.path_len[i])
        visited = np.asarray(r.visited[i])
        exp = int(r.expansions[i])
        assert exp == visited.sum(), f"problem {i}: expansions {exp} but {visited.sum()} cells visited"
        assert exp <= np.isfinite(dist).sum(), f"problem {i}: more expansions than reachable free cells"
        assert not visited[~np.isfinite(dist)].any(), f"problem {i}: an unreachable or blocked cell was closed"
        if np.isinf(best):
            unreachable += 1
            assert n == 0 and np.isinf(float(r.extras["cost"][i]))
            np.testing.assert_array_equal(visited, np.isfinite(dist))  # the start's whole component
            continue
        assert path_is_legal(occ, r.path[i], n, start=s, goal=g, movement=movement), f"problem {i}: illegal path"
        cost = n - 1 if movement.unit_cost else path_cost(r.path[i], n)
        assert abs(cost - best) <= REL * max(best, 1.0), f"problem {i}: cost {cost} vs optimal {best}"
        assert abs(float(r.extras["cost"][i]) - best) <= REL * max(best, 1.0)
        coords = np.stack(np.meshgrid(*[np.arange(k) for k in occ.shape], indexing="ij"), -1)
        f = dist + exact_h(coords - g, movement)
        tol = 1e-4 * max(best, 1.0)
        assert visited[f < best - tol].all(), f"problem {i}: a cell with f < C* was not closed"
        assert not visited[np.isinf(f) | (f > best + tol)].any(), f"problem {i}: a cell with f > C* was closed"
    return unreachable


# ---------------------------------------------------------------------------------------------
# tests


def test_the_compiled_kernel_is_built_and_chosen_on_the_cpu():
    assert astar_mod.compiled_available(), "pbjax.planners._astar_ffi was not built (pip install -e .)"
    occ = np.zeros((2, 5, 6), bool)
    p = make_problems(occ, np.array([[0, 0], [1, 1]]), np.array([[4, 5], [1, 1]]))
    text = astar_mod._astar_jit.lower(
        p.occupancy, p.start, p.goal, movement=MovementModel().resolve(2), max_len=30
    ).as_text()
    assert "pbjax_astar" in text and "while" not in text  # the custom call, not the JAX loop


COMBOS_2D = [MovementModel(c, cc, u) for c in (4, 8) for cc in (False, True) for u in (False, True)]
COMBOS_3D = [MovementModel(c, cc, u) for c in (6, 18, 26) for cc in (False, True) for u in (False, True)]


@pytest.mark.parametrize("movement", COMBOS_2D, ids=str)
def test_2d_vs_scipy_every_movement_model(movement):
    rng = np.random.default_rng(zlib.crc32(str(movement).encode()))
    problems = random_problems(rng, 10, (13, 17), 0.3)
    r = compiled(movement=movement).plan(None, problems)
    check_vs_scipy(problems, r, movement)


@pytest.mark.parametrize("movement", COMBOS_3D, ids=str)
def test_3d_vs_scipy_every_movement_model(movement):
    rng = np.random.default_rng(zlib.crc32(str(movement).encode()))
    problems = random_problems(rng, 6, (5, 7, 6), 0.3)
    r = compiled(movement=movement).plan(None, problems)
    check_vs_scipy(problems, r, movement)


def test_dense_maps_include_unreachable_goals():
    rng = np.random.default_rng(11)
    problems = random_problems(rng, 16, (12, 12), 0.45)
    r = compiled().plan(None, problems)
    assert check_vs_scipy(problems, r, MovementModel()) >= 3  # the case is really exercised


@pytest.mark.parametrize(
    "folder,name",
    [
        ("street", "Boston_1_512"),
        ("games/dao", "arena2"),
        ("mazes_rooms_random/mazes", "maze512-4-0"),
        ("mazes_rooms_random/rooms", None),
    ],
)
def test_movingai_optimal_lengths(data, folder, name):
    root = data / "movingai" / folder
    path = root / f"{name}.map" if name else sorted(root.glob("*.map"))[0]
    problems = load_movingai(path, max_problems=10)
    r = compiled().plan(None, problems)
    occ = np.asarray(problems.occupancy)
    opt = np.asarray(problems.optimal, np.float64)
    n = np.asarray(r.path_len)
    for i in range(problems.batch_size):
        assert n[i] > 0, f"{path.name} problem {i}: no path"
        assert path_is_legal(occ[i], r.path[i], n[i], start=problems.start[i], goal=problems.goal[i])
        cost = path_cost(r.path[i], n[i])
        # street files print 8 decimals, game and maze files 6 significant digits
        assert abs(cost - opt[i]) <= REL * opt[i] + 5e-5, f"{path.name} problem {i}: {cost} vs {opt[i]}"
        assert int(r.expansions[i]) == int(np.asarray(r.visited[i]).sum())


def test_voxel_3dscen_optimal_lengths(data):
    problems = load_voxel(data / "voxel3d" / "Simple.3dmap", max_problems=6)
    r = compiled().plan(None, problems)
    occ = np.asarray(problems.occupancy)
    opt = np.asarray(problems.optimal, np.float64)
    for i in range(problems.batch_size):
        n = int(r.path_len[i])
        assert path_is_legal(occ[i], r.path[i], n, start=problems.start[i], goal=problems.goal[i]), f"problem {i}"
        cost = path_cost(r.path[i], n)
        assert abs(cost - opt[i]) <= REL * opt[i] + 5e-5, f"problem {i}: {cost} vs {opt[i]}"


def test_unsolvable_and_degenerate_problems():
    occ = np.zeros((3, 9, 11), bool)
    occ[:, :, 5] = True  # a wall cuts every map in two
    start = np.array([[4, 1], [4, 4], [2, 2]])
    goal = np.array([[4, 9], [4, 4], [8, 4]])
    r = compiled(max_path_len=60).plan(None, make_problems(occ, start, goal))
    n, exp = np.asarray(r.path_len), np.asarray(r.expansions)
    assert n[0] == 0 and exp[0] == 9 * 5  # behind the wall: the whole left half, then stop
    assert np.isinf(float(r.extras["cost"][0]))
    assert n[1] == 1 and exp[1] == 1  # start == goal
    assert n[2] == 7 and abs(float(r.extras["cost"][2]) - (4 + 2 * math.sqrt(2))) < 1e-5  # 4 straight, 2 diagonal
    assert not np.asarray(r.extras["truncated"]).any()
    # an empty result is the start repeated; a found path is padded with the goal
    np.testing.assert_array_equal(np.asarray(r.path[0]), np.broadcast_to([4, 1], (60, 2)))
    np.testing.assert_array_equal(np.asarray(r.path[2, 7:]), np.broadcast_to([8, 4], (53, 2)))


def test_kernel_with_blocked_or_outside_ends_searches_nothing():
    # make_problems refuses these; the kernel itself must still not search, read out of bounds or hang
    occ = np.zeros((4, 6, 7), bool)
    occ[0, 0, 0] = True  # blocked start
    occ[1, 5, 6] = True  # blocked goal
    start = np.array([[0, 0], [0, 0], [-1, 3], [2, 2]], np.int32)
    goal = np.array([[5, 6], [5, 6], [5, 6], [2, 7]], np.int32)  # 2: start outside, 3: goal outside
    out = astar_mod._astar_jit(occ, start, goal, movement=MovementModel().resolve(2), max_len=20, impl="compiled")
    np.testing.assert_array_equal(np.asarray(out.path_len), 0)
    np.testing.assert_array_equal(np.asarray(out.expansions), 0)
    assert not np.asarray(out.visited).any() and np.isinf(np.asarray(out.extras["cost"])).all()


def test_truncation():
    occ = np.zeros((2, 10, 10), bool)
    p = make_problems(occ, np.array([[0, 0], [0, 0]]), np.array([[9, 0], [4, 0]]))
    r = compiled(max_path_len=5).plan(None, p)
    assert int(r.path_len[0]) == 0 and bool(r.extras["truncated"][0]) and np.isinf(float(r.extras["cost"][0]))
    assert int(r.path_len[1]) == 5 and not bool(r.extras["truncated"][1])  # exactly fits


def test_empty_map_ties_follow_one_path():
    # lowest h first among equal f: on an empty map only the cells of one shortest path close
    occ = np.zeros((2, 40, 40), bool)
    p = make_problems(occ, np.array([[0, 0], [3, 0]]), np.array([[39, 39], [3, 39]]))
    r = compiled().plan(None, p)
    np.testing.assert_array_equal(np.asarray(r.expansions), [40, 40])
    np.testing.assert_array_equal(np.asarray(r.path[1, :40]), np.stack([np.full(40, 3), np.arange(40)], 1))


def test_threads_and_vmap_do_not_change_results():
    rng = np.random.default_rng(4)
    p = random_problems(rng, 9, (20, 20), 0.3)
    a = compiled().plan(None, p)
    b = compiled(threads=2).plan(None, p)
    for x, y in [(a.path, b.path), (a.path_len, b.path_len), (a.visited, b.visited), (a.expansions, b.expansions)]:
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # a vmapped kernel call (an extra leading axis) plans every problem the same way
    m = MovementModel().resolve(2)
    occ, st, gl = (np.asarray(x).reshape((3, 3) + x.shape[1:]) for x in (p.occupancy, p.start, p.goal))
    out = jax.vmap(lambda o, s, g: astar_mod._astar_jit(o, s, g, movement=m, max_len=400, impl="compiled"))(occ, st, gl)
    np.testing.assert_array_equal(np.asarray(out.expansions).reshape(-1), np.asarray(a.expansions))
    np.testing.assert_array_equal(np.asarray(out.path).reshape(9, 400, 2), np.asarray(a.path))


def test_bad_options_are_named():
    with pytest.raises(ValueError, match="impl"):
        planners.make("astar", impl="gpu")
    with pytest.raises(ValueError, match="threads"):
        planners.make("astar", threads=0)


def test_missing_extension_warns_and_falls_back(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pbjax.planners._astar_ffi", None)  # the import fails
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        assert astar_mod.compiled_available.__wrapped__() is False
    assert any("compiled A* kernel is not available" in str(x.message) for x in w)


@pytest.mark.parametrize(
    "shape,movement",
    [
        ((22, 25), MovementModel()),
        pytest.param((6, 7, 6), MovementModel(), marks=pytest.mark.slow),
        pytest.param((18, 18), MovementModel(4, False, True), marks=pytest.mark.slow),
    ],
)
def test_jax_and_compiled_kernels_agree(shape, movement):
    rng = np.random.default_rng(7)
    p = random_problems(rng, 8, shape, 0.3)
    a = compiled(movement=movement).plan(None, p)
    # lanes=2: one lane phase, the quickest JAX kernel to compile
    b = planners.make("astar", movement=movement, impl="jax", lanes=2).plan(None, p)
    np.testing.assert_allclose(np.asarray(a.extras["cost"]), np.asarray(b.extras["cost"]), rtol=1e-6)
    # the same pop order and float32 arithmetic: the same search, cell for cell
    for x, y in [(a.path, b.path), (a.path_len, b.path_len), (a.visited, b.visited), (a.expansions, b.expansions)]:
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_with_accelerators_the_platform_picks_the_kernel(monkeypatch):
    # where JAX has accelerator backends, "auto" stages out both kernels and the lowering
    # platform picks one: exported for CPU and CUDA, the CPU branch is the custom call and the
    # CUDA branch the JAX loop; run here, the export takes the CPU branch
    monkeypatch.setattr(astar_mod, "_cpu_only", lambda: False)
    occ = np.zeros((2, 6, 9), bool)
    occ[0, 1:5, 4] = True
    start, goal = np.array([[2, 0], [0, 0]], np.int32), np.array([[2, 8], [5, 8]], np.int32)
    m = MovementModel().resolve(2)

    def f(o, s, g):
        return astar_mod._astar_jit(o, s, g, movement=m, max_len=54, lanes=2)

    exp = jax.export.export(
        jax.jit(f),
        platforms=("cpu", "cuda"),
        disabled_checks=[jax.export.DisabledSafetyCheck.custom_call(astar_mod._FFI_TARGET)],
    )(occ, start, goal)
    text = exp.mlir_module()
    assert astar_mod._FFI_TARGET in text and "stablehlo.while" in text
    out = exp.call(occ, start, goal)
    ref = compiled(max_path_len=54).plan(None, make_problems(occ, start, goal))
    np.testing.assert_array_equal(np.asarray(out.path), np.asarray(ref.path))
    np.testing.assert_array_equal(np.asarray(out.expansions), np.asarray(ref.expansions))
