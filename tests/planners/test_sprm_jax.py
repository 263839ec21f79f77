"""The batched sPRM and RT kernels (pbjax.planners.sprm_jax / rt_jax) against independent
oracles: the numpy reference checker for every path, a numpy + scipy roadmap built from the
same samples, hand-made open and walled maps, and the OMPL-RNG versions' success rates."""

from __future__ import annotations

import functools
import math
import time

import jax
import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

import pbjax
from pbjax.grid.supercover import EPS
from pbjax.maps import generate
from pbjax.moves import continuous_path_is_legal, path_cost, segment_cells
from pbjax.planners import info, make
from pbjax.planners._grid import visited_cells
from pbjax.planners.sampling import prm_star_radius

N = 24  # map side of the shared 2D problems (one compile per planner configuration)
SPRM = dict(n_samples=120)
RT = dict(max_iterations=1500)


@functools.lru_cache(None)
def _block_problems():
    return generate("block", jax.random.key(3), 24, shape=(N, N))


@functools.lru_cache(None)
def _planner(name, **kw):
    return make(name, **kw)


@functools.lru_cache(None)
def _sprm_result(seed=0, search_space=False):
    return jax.block_until_ready(_planner("sprm", search_space=search_space, **SPRM).plan(jax.random.key(seed), _block_problems()))


@functools.lru_cache(None)
def _rt_result(seed=0):
    return jax.block_until_ready(_planner("rt", **RT).plan(jax.random.key(seed), _block_problems()))


def _walled(nd=2):
    occ = np.zeros((N,) * nd if nd == 2 else (8, 8, 8), bool)
    occ[(slice(None),) * (nd - 1) + (occ.shape[-1] // 2,)] = True
    s = (2,) * nd
    g = tuple(n - 3 for n in occ.shape)
    return pbjax.make_problems(occ[None].repeat(2, 0), np.asarray([s, s]), np.asarray([g, g]))


def test_registered_as_jax_and_ompl_versions_renamed():
    for name in ("sprm", "rt"):
        assert info(name).backend == "jax" and info(name).dims == (2, 3)
        assert info(f"{name}_ompl").backend == "ompl"


@pytest.mark.parametrize("which", ["sprm", "rt"])
def test_paths_legal_start_to_goal(which):
    p = _block_problems()
    res = _sprm_result() if which == "sprm" else _rt_result()
    occ, st, go = (np.asarray(a) for a in (p.occupancy, p.start, p.goal))
    path, plen = np.asarray(res.path), np.asarray(res.path_len)
    assert (plen > 0).sum() >= p.batch_size // 2, plen
    for i in range(p.batch_size):
        if plen[i]:
            assert continuous_path_is_legal(occ[i], path[i], plen[i], start=st[i], goal=go[i]), (which, i, path[i, : plen[i]])
            np.testing.assert_array_equal(path[i, plen[i] :], np.broadcast_to(path[i, plen[i] - 1], path[i, plen[i] :].shape))
        else:
            np.testing.assert_array_equal(path[i], np.broadcast_to(st[i], path[i].shape))


def test_sprm_open_map_near_straight_line():
    # the open map twice (two problems, two sample sets): the batch size of the walled maps
    # below, so one compiled kernel serves both tests
    occ = np.zeros((N, N), bool)
    p = pbjax.make_problems(np.stack([occ, occ]), np.asarray([[1, 1]] * 2), np.asarray([[N - 2, N - 2]] * 2))
    res = _planner("sprm", **SPRM).plan(jax.random.key(0), p)
    straight = math.hypot(N - 3, N - 3)
    for i in range(2):
        n = int(res.path_len[i])
        assert n >= 2 and continuous_path_is_legal(occ, np.asarray(res.path[i]), n, start=(1, 1), goal=(N - 2, N - 2))
        # a roadmap path hops between samples (PRM* radius ~ 4 cells here): a few percent longer
        assert straight <= path_cost(np.asarray(res.path[i]), n) <= 1.1 * straight


@pytest.mark.parametrize("nd", [2, 3])
def test_wall_without_gap_fails_as_data(nd):
    p = _walled(nd)
    for name, kw in (("sprm", SPRM), ("rt", RT)):
        t = time.perf_counter()
        res = jax.block_until_ready(_planner(name, **kw).plan(jax.random.key(0), p))
        assert time.perf_counter() - t < 120
        assert np.all(np.asarray(res.path_len) == 0), name
        if name == "rt":
            assert np.all(np.asarray(res.extras["iterations"]) == RT["max_iterations"])
            assert np.all(np.asarray(res.extras["hit_max_iterations"]))


def test_same_key_same_result_different_key_different_samples():
    a, b, c = _sprm_result(0), jax.block_until_ready(_planner("sprm", **SPRM).plan(jax.random.key(0), _block_problems())), _sprm_result(1)
    for x, y in ((a.path, b.path), (a.path_len, b.path_len), (a.extras["vertices"], b.extras["vertices"])):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.array_equal(np.asarray(a.extras["vertices"])[:, 2:], np.asarray(c.extras["vertices"])[:, 2:])
    r0, r1 = _rt_result(0), _rt_result(1)
    np.testing.assert_array_equal(np.asarray(r0.path), np.asarray(jax.block_until_ready(_planner("rt", **RT).plan(jax.random.key(0), _block_problems())).path))
    assert not np.array_equal(np.asarray(r0.extras["iterations"]), np.asarray(r1.extras["iterations"]))


def test_problem_result_depends_on_key_and_index_only():
    p = _block_problems()
    full = _sprm_result(0)
    part = _planner("sprm", **SPRM).plan(jax.random.key(0), p[:5])  # another batch size and grouping
    np.testing.assert_array_equal(np.asarray(part.extras["vertices"]), np.asarray(full.extras["vertices"])[:5])
    np.testing.assert_array_equal(np.asarray(part.path_len), np.asarray(full.path_len)[:5])


def _segment_free(occ, a, b):
    for c in segment_cells(np.float64(a), np.float64(b), eps=EPS):
        if np.any(c < 0) or np.any(c >= occ.shape) or occ[tuple(c)]:
            return False
    return True


@pytest.mark.parametrize("search_space", [True, False])  # the JAX kernel; the compiled one on the CPU
def test_sprm_roadmap_equals_numpy_reference(search_space):
    """Same samples -> the same edges (pairs within the radius whose supercover is free) and
    the same shortest-path cost, built here with numpy and scipy's Dijkstra: for the JAX
    kernel (which alone computes the search space) and the kernel the CPU runs by default
    (the compiled one, where it is built)."""
    p = _block_problems()
    res = _sprm_result(0, search_space=search_space)
    occ = np.asarray(p.occupancy)
    for i in range(8):
        nf = int(res.extras["n_found"][i])
        assert nf == SPRM["n_samples"]
        pts = np.asarray(res.extras["vertices"][i], np.float64)[: nf + 2]
        free_cells = float((~occ[i]).sum())
        r = float(res.extras["radius"][i])
        assert r == pytest.approx(prm_star_radius(nf, free_cells, 2), rel=1e-5)
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        ii, jj = np.nonzero(np.triu(d <= r, 1) & (np.abs(d - r) > 1e-4))
        free = np.array([_segment_free(occ[i], pts[a], pts[b]) for a, b in zip(ii, jj)])
        near_r = int((np.triu(np.abs(d - r) <= 1e-4, 1)).sum())  # float32 vs float64 ties at the radius
        assert abs(int(res.extras["candidates"][i]) - len(ii)) <= near_r
        e_a, e_b = ii[free], jj[free]
        assert abs(int(res.extras["edges"][i]) - len(e_a)) <= near_r
        g = csr_matrix((d[e_a, e_b], (e_a, e_b)), shape=d.shape)
        cost = dijkstra(g, directed=False, indices=0)[1]
        plen = int(res.path_len[i])
        if np.isfinite(cost):
            assert plen > 0
            assert float(res.extras["cost"][i]) == pytest.approx(cost, rel=1e-5)
            assert path_cost(np.asarray(res.path[i]), plen) == pytest.approx(cost, rel=1e-5)
        else:
            assert plen == 0 and np.isinf(float(res.extras["cost"][i]))
        # visited: the vertices' and the roadmap edges' cells, as the OMPL-RNG version marks them
        if near_r == 0 and search_space:
            expect = visited_cells(pts, pts[e_a], pts[e_b], occ[i].shape)
            np.testing.assert_array_equal(np.asarray(res.visited[i]), expect)


def test_sprm_trace_is_the_roadmap():
    """``trace=True``: the vertices in draw order, then one entry per edge (its newer vertex,
    parented to the older), the edges being the numpy reference's (pairs within the radius
    whose supercover is free); the same paths as without the trace."""
    p = _block_problems()[:4]
    res = _planner("sprm", trace=True, **SPRM).plan(jax.random.key(0), p)
    plain = _sprm_result(0)
    np.testing.assert_array_equal(np.asarray(res.path), np.asarray(plain.path)[:4])
    assert not any(k.startswith("trace") for k in plain.extras) and "weights" not in res.extras
    occ = np.asarray(p.occupancy)
    for i in range(4):
        v = int(res.expansions[i])
        pts = np.asarray(res.extras["vertices"][i], np.float64)[:v]
        n = int(res.extras["trace_len"][i])
        tp, par = np.asarray(res.extras["trace_points"][i, :n], np.float64), np.asarray(res.extras["trace_parent"][i, :n])
        np.testing.assert_allclose(tp[:v], pts, atol=1e-6)
        assert np.all(par[:v] == -1) and np.all(par[v:] >= 0)
        r = float(res.extras["radius"][i])
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        ii, jj = np.nonzero(np.triu(d <= r, 1) & (np.abs(d - r) > 1e-4))
        ref = {(a, b) for a, b in zip(ii, jj) if _segment_free(occ[i], pts[a], pts[b])}
        near_r = int((np.triu(np.abs(d - r) <= 1e-4, 1)).sum())
        newer = [int(np.flatnonzero(np.all(np.abs(pts - q) < 1e-6, 1))[0]) for q in tp[v:]]
        got = list(zip(par[v:].tolist(), newer))
        assert all(a < b for a, b in got) and newer == sorted(newer)  # by the newer vertex
        assert len(got) == int(res.extras["edges"][i]) and len(set(got) ^ ref) <= near_r


def _success(p, res):
    occ, st, go = (np.asarray(a) for a in (p.occupancy, p.start, p.goal))
    path, plen = np.asarray(res.path), np.asarray(res.path_len)
    return np.array([plen[i] > 0 and continuous_path_is_legal(occ[i], path[i], plen[i], start=st[i], goal=go[i]) for i in range(len(plen))])


def _two_proportion_z(a, b):
    pa, pb = a.mean(), b.mean()
    pool = (a.sum() + b.sum()) / (len(a) + len(b))
    se = math.sqrt(max(pool * (1 - pool), 1e-9) * (1 / len(a) + 1 / len(b)))
    return (pa - pb) / se


@pytest.mark.parametrize("name, kw", [("sprm", dict(n_samples=25)), ("rt", dict(max_iterations=300))])
def test_success_rate_comparable_to_ompl_version(name, kw):
    """Same parameters, 80 generated block maps: the JAX and OMPL-RNG versions' success rates
    agree within a two-proportion z-test at |z| < 3 (the budgets are small so that both fail
    often enough for the comparison to mean something)."""
    p = generate("block", jax.random.key(11), 80, shape=(N, N))
    jax_ok = _success(p, make(name, **kw).plan(jax.random.key(0), p))
    ompl_ok = _success(p, make(f"{name}_ompl", workers=1, time_limit=60.0, **kw).plan(jax.random.key(0), p))
    assert 0.1 < ompl_ok.mean() < 0.95, ompl_ok.mean()
    print(name, "success jax", jax_ok.mean(), "ompl", ompl_ok.mean())
    assert abs(_two_proportion_z(jax_ok, ompl_ok)) < 3, (jax_ok.mean(), ompl_ok.mean())


def test_compiled_and_jax_kernels_agree():
    """The compiled CPU roadmap kernel and the JAX kernel give the same roadmap and paths on
    2D and 3D maps of every family (edge lengths can differ in the last float32 bit: XLA
    may sum the squares in another order, so the costs are compared to 1e-6)."""
    from pbjax import _ffi

    if not _ffi.load("pbjax.planners._sprm_ffi", "sprm", "sprm runs its JAX kernel on the CPU (slower)", what="sPRM kernel"):
        pytest.skip("the compiled sPRM kernel is not built (pip install -e . with a C++17 compiler)")
    from pbjax.maps.io.common import stack_problems

    # 2D: 24 problems (the shared block batch's size: its compiled kernel is reused), 16 of them
    # the shared block maps, and 4 uniform and 4 house maps of the size tests/nets generates
    # (one compiled generator each); 3D: 4 maps of each family
    blocks = _block_problems()[:16]
    for fams, shape, n in [(("uniform", blocks, "house"), (N, N), 4), (("uniform", "block"), (8, 8, 8), 4)]:
        p = stack_problems([f if not isinstance(f, str) else generate(f, jax.random.key(5), n, shape=shape) for f in fams])
        assert p.batch_size == (24 if len(shape) == 2 else 8)
        a = make("sprm", impl="jax", **SPRM).plan(jax.random.key(2), p)
        b = make("sprm", impl="compiled", **SPRM).plan(jax.random.key(2), p)
        np.testing.assert_array_equal(np.asarray(a.path_len), np.asarray(b.path_len))
        np.testing.assert_array_equal(np.asarray(a.path), np.asarray(b.path))
        for k in ("candidates", "edges", "n_found", "draws"):
            np.testing.assert_array_equal(np.asarray(a.extras[k]), np.asarray(b.extras[k]), err_msg=k)
        np.testing.assert_allclose(np.asarray(a.extras["cost"]), np.asarray(b.extras["cost"]), rtol=1e-6)
    with pytest.raises(ValueError, match="search_space"):
        make("sprm", impl="compiled", search_space=True)


def test_bad_options_name_the_argument():
    for name, kw, word in [("sprm", dict(n_samples=0), "n_samples"), ("sprm", dict(radius=-1.0), "radius"),
                           ("sprm", dict(lanes=0), "lanes"), ("sprm", dict(impl="c"), "impl"), ("rt", dict(goal_bias=1.5), "goal_bias"),
                           ("rt", dict(range=0.0), "range"), ("rt", dict(max_iterations=0), "max_iterations"),
                           ("rt", dict(goal_threshold=0.7), "goal_threshold")]:
        with pytest.raises(ValueError, match=word):
            make(name, **kw)
    with pytest.raises(TypeError, match="unexpected keyword"):
        make("sprm", range=3.0)
