"""Benchmark runner: rows, resume after interruption, host-side planners, 2-device sharding."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

import pbjax
import pbjax.planners
from pbjax import PlanResult, make_problems
from pbjax import moves as mv
from pbjax.eval import RESULT_COLUMNS, benchmark
from pbjax.moves import MOVINGAI, MovementModel

TIMING = ["time", "batch_time_s", "compile_s", "load_s", "amortised_time_s"]
# one planner object for the module: the runner caches its compiled executable per object and
# input layout, so the tests below compile A* once
ASTAR = pbjax.planners.make("astar")


class StraightLine:
    """A host-side (numpy) planner: steps straight towards the goal, ignoring obstacles."""

    name = "straight"

    def __init__(self, fail_on_call=None):
        self.calls = 0
        self.fail_on_call = fail_on_call

    def plan(self, key, problems):
        self.calls += 1
        if self.fail_on_call is not None and self.calls == self.fail_on_call:
            raise KeyboardInterrupt("simulated interruption")
        start, goal = np.asarray(problems.start), np.asarray(problems.goal)
        L = sum(problems.shape)
        paths = np.zeros((problems.batch_size, L, problems.ndim), np.float32)
        for i in range(problems.batch_size):
            cur = start[i].copy()
            for j in range(L):
                paths[i, j] = cur
                cur = cur + np.sign(goal[i] - cur)
        return PlanResult(
            path=jnp.asarray(paths),
            path_len=jnp.full(problems.batch_size, L, jnp.int32),
            visited=None,
            expansions=jnp.zeros(problems.batch_size, jnp.int32),
        )


class Counting:
    """Wraps a planner, counting plan calls and optionally raising on one of them."""

    def __init__(self, inner, fail_on_call=None):
        self.inner, self.name, self.calls, self.fail_on_call = inner, inner.name, 0, fail_on_call

    def plan(self, key, problems):
        self.calls += 1
        if self.fail_on_call is not None and self.calls == self.fail_on_call:
            raise KeyboardInterrupt("simulated interruption")
        return self.inner.plan(key, problems)


def _problems(n=20, shape=(12, 12), seed=0):
    rng = np.random.default_rng(seed)
    occ = rng.random((n,) + shape) < 0.15
    occ[: n // 4] = False  # a few open maps, where the straight-line planner succeeds
    start = np.tile([1, 1], (n, 1))
    goal = np.stack([rng.integers(6, 11, n), rng.integers(6, 11, n)], axis=1)
    occ[np.arange(n), 1, 1] = False
    occ[np.arange(n), goal[:, 0], goal[:, 1]] = False
    return make_problems(occ, start, goal, family_id=np.arange(n) % 2, families=("a", "b"))


def _shared(n=20, m=4, shape=(12, 12), seed=4):
    """``(shared, copied)``: ``n`` problems on a table of ``m`` maps (``map_index``), and the same
    problems with each map copied per problem by hand (numpy)."""
    rng = np.random.default_rng(seed)
    maps = rng.random((m,) + shape) < 0.15
    index = np.sort(rng.integers(0, m, n)).astype(np.int32)  # runs of problems per map, as loaders give
    index[:2] = 0
    start, goal = np.zeros((n, 2), np.int32), np.zeros((n, 2), np.int32)
    for i in range(n):
        free = np.argwhere(~maps[index[i]])
        start[i], goal[i] = free[rng.integers(len(free))], free[rng.integers(len(free))]
    fam = index % 2
    shared = make_problems(maps, start, goal, map_index=index, family_id=fam, families=("a", "b"))
    copied = make_problems(maps[index], start, goal, map_id=index, family_id=fam, families=("a", "b"))
    return shared, copied


class Tables(StraightLine):
    """The straight-line planner, recording the map table and the maps of each call."""

    def plan(self, key, problems):
        self.tables = getattr(self, "tables", []) + [(problems.num_maps, np.asarray(problems.occupancy))]
        return super().plan(key, problems)


def test_shared_maps_give_the_results_of_copied_maps():
    """Planner results and every metric on a map table equal those on per-problem copies; each
    chunk the runner plans holds only the maps its problems use, in one layout for all chunks
    (one compile)."""
    from pbjax.eval.benchmark import _cache_for

    shared, copied = _shared()
    assert shared.num_maps == 4 and copied.num_maps == 20
    tables = Tables()
    fresh = pbjax.planners.make("astar")  # a new object: an empty executable cache
    planners = {"astar": ASTAR, "fresh": fresh, "straight": tables}
    a = benchmark(planners, shared, key=2, chunk_size=8)
    assert len(_cache_for(fresh)) == 1
    b = benchmark({"astar": ASTAR, "fresh": "astar", "straight": StraightLine()}, copied, key=2, chunk_size=8)
    cols = [c for c in RESULT_COLUMNS if c not in TIMING + ["max_memory", "memory_batch_mb"]]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert a[a.planner == "astar"].success.any()
    _astar_legal(a, copied)
    index = np.asarray(shared.map_index)
    maps = np.asarray(shared.maps)
    chunks = [index[np.minimum(np.arange(c * 8, c * 8 + 8), 19)] for c in range(3)]  # the last repeats its last problem
    most = max(len(np.unique(chunk)) for chunk in chunks)
    assert most < 4 and min(len(np.unique(chunk)) for chunk in chunks) < most
    for chunk, (n_maps, occ) in zip(chunks, tables.tables):
        assert n_maps == most  # padded to the chunk with the most maps
        np.testing.assert_array_equal(occ, maps[chunk])
    # a planner handed a chunk sees the same result as on copies
    r_shared, r_copied = ASTAR.plan(None, shared[:8]), ASTAR.plan(None, copied[:8])
    for name in ("path", "path_len", "visited", "expansions"):
        np.testing.assert_array_equal(np.asarray(getattr(r_shared, name)), np.asarray(getattr(r_copied, name)))


def _astar_legal(df, problems):
    """Independent check of the runner's rows: A* succeeds exactly where scipy finds a path."""
    from tests.eval.test_metrics import ref_optimal

    occ = np.asarray(problems.occupancy)
    for _, row in df[df.planner == "astar"].iterrows():
        i = int(row.problem)
        opt = ref_optimal(occ[i], np.asarray(problems.start[i]), np.asarray(problems.goal[i]))
        assert bool(row.success) == np.isfinite(opt)
        if np.isfinite(opt):
            assert row.path_length == pytest.approx(opt, rel=1e-5)
            assert row.optimal == pytest.approx(opt, rel=1e-5)


def test_rows_columns_and_metrics():
    p = _problems()
    df = benchmark({"astar": ASTAR, "straight": StraightLine()}, p, key=3, trials=2, chunk_size=8)
    assert list(df.columns) == list(RESULT_COLUMNS)
    assert len(df) == 2 * 20 * 2
    assert not df.duplicated(["planner", "trial", "problem"]).any()
    assert set(df.family) == {"a", "b"} and (df.seed == 3).all()
    assert (df[df.planner == "straight"].compile_s == 0).all()  # host-side: nothing compiled
    assert (df.time > 0).all() and (df.batch_size == 8).all()
    assert np.allclose(df.time, df.batch_time_s / df.batch_size)  # timing="batch": the amortised figure
    assert (df.amortised_time_s == df.batch_time_s / df.batch_size).all() and set(df.time_kind) == {"batch/B"}
    assert list(df.drop_duplicates("planner").memory_kind) == ["compiled/B", "none"]  # straight reports no memory
    astar = df[df.planner == "astar"]
    assert (astar.memory_batch_mb > 0).all() and np.isfinite(astar.search_space).all()
    assert np.isnan(df[df.planner == "straight"].max_memory).all()  # host-side: no compiled analysis
    _astar_legal(df, p)
    # the straight-line planner's success agrees with the numpy reference checker
    s = df[(df.planner == "straight") & (df.trial == 0)].sort_values("problem")
    planner = StraightLine()
    r = planner.plan(None, p)
    occ = np.asarray(p.occupancy)
    want = [
        mv.path_is_legal(occ[i], np.asarray(r.path[i]), start=np.asarray(p.start[i]), goal=np.asarray(p.goal[i]))
        for i in range(20)
    ]
    assert list(s.success) == want and 0 < sum(want) < 20


def test_resume_after_interruption(tmp_path):
    p = _problems(n=20)
    full = benchmark({"astar": ASTAR, "straight": StraightLine()}, p, key=1, trials=2, chunk_size=8, out=tmp_path / "full")
    assert (tmp_path / "full" / "results.csv").exists()
    prov = json.loads((tmp_path / "full" / "results.provenance.json").read_text())
    assert prov["pbjax_version"] == pbjax.__version__ and prov["versions"]["jax"] == jax.__version__
    assert prov["seeds"]["seed"] == 1 and prov["device"]["count"] >= 1 and "date" in prov
    assert "commit" in prov["git"] and prov["versions"]["ompl"]

    out = tmp_path / "resumed"
    astar = ASTAR
    # 3 chunks x 2 trials x 2 planners = 12 units; the straight planner is interrupted on its 4th call
    broken = Counting(StraightLine(), fail_on_call=4)
    with pytest.raises(KeyboardInterrupt):
        benchmark({"astar": astar, "straight": broken}, p, key=1, trials=2, chunk_size=8, out=out)
    written = sorted((out / "chunks").glob("*.csv"))
    assert 0 < len(written) < 12 and not (out / "results.csv").exists()
    assert not list((out / "chunks").glob(".*tmp"))  # no half-written files
    again_a, again_s = Counting(astar), Counting(StraightLine())
    resumed = benchmark({"astar": again_a, "straight": again_s}, p, key=1, trials=2, chunk_size=8, out=out)
    assert again_a.calls + again_s.calls == 12 - len(written)  # finished units are not redone
    assert not resumed.duplicated(["planner", "trial", "problem"]).any() and len(resumed) == len(full)
    pd.testing.assert_frame_equal(resumed.drop(columns=TIMING + ["memory_batch_mb", "max_memory"]),
                                  full.drop(columns=TIMING + ["memory_batch_mb", "max_memory"]))
    # a third run finds everything done and returns the same rows from disk
    third = benchmark({"astar": Counting(astar), "straight": StraightLine()}, p, key=1, trials=2, chunk_size=8, out=out)
    pd.testing.assert_frame_equal(third, resumed)
    # results.csv holds exactly the returned rows, and an in-memory run gives the same rows
    pd.testing.assert_frame_equal(pd.read_csv(out / "results.csv", dtype={"family": str}).fillna({"family": ""}), third)
    mem = benchmark({"astar": astar, "straight": StraightLine()}, p, key=1, trials=2, chunk_size=8)
    pd.testing.assert_frame_equal(mem.drop(columns=TIMING + ["memory_batch_mb", "max_memory"]),
                                  full.drop(columns=TIMING + ["memory_batch_mb", "max_memory"]), check_dtype=False)
    # resuming with different settings into the same folder is refused
    with pytest.raises(ValueError, match="different run"):
        benchmark(["astar"], p, key=1, trials=2, chunk_size=8, out=out)
    # a chunk file with other columns (another pbjax version) is not merged: it is recomputed,
    # with a warning naming it
    first = sorted((out / "chunks").glob("*.csv"))[0]
    first.write_text(first.read_text().replace("planner,", "planner_name,", 1))
    again_a = Counting(astar)
    with pytest.warns(UserWarning, match=f"{first.name} does not match the sha256"):
        fourth = benchmark({"astar": again_a, "straight": StraightLine()}, p, key=1, trials=2, chunk_size=8, out=out)
    assert again_a.calls == 1 and first.read_text().startswith("planner,")
    pd.testing.assert_frame_equal(fourth.drop(columns=TIMING + ["memory_batch_mb", "max_memory"]),
                                  full.drop(columns=TIMING + ["memory_batch_mb", "max_memory"]))


def test_resume_results_folder_of_the_first_format(tmp_path):
    """A folder written before the movement columns (flat connectivity / corner_cutting in the
    manifest, chunk files without path_cost / movement / planner_movement and the timing
    columns, no chunk records) resumes: nothing is redone, the rows come back with those
    columns filled, and each chunk file gets its record."""
    from pbjax.eval.benchmark import _ADDED_COLUMNS, _to_csv

    p = _problems(n=20)
    out = tmp_path / "old"
    full = benchmark({"astar": ASTAR, "straight": StraightLine()}, p, key=1, chunk_size=8, out=out)
    for f in (out / "chunks").glob("*.csv"):
        f.write_text(_to_csv(pd.read_csv(f, dtype={"family": str}).drop(columns=list(_ADDED_COLUMNS))))
        f.with_suffix(".json").unlink()
    manifest = json.loads((out / "manifest.json").read_text())
    del manifest["config"]["movement"]
    manifest["config"].update(connectivity=None, corner_cutting=False)
    (out / "manifest.json").write_text(json.dumps(manifest))
    (out / "results.csv").unlink()
    again_a, again_s = Counting(ASTAR), Counting(StraightLine())
    resumed = benchmark({"astar": again_a, "straight": again_s}, p, key=1, chunk_size=8, out=out)
    assert again_a.calls + again_s.calls == 0
    pd.testing.assert_frame_equal(resumed, full)
    assert len(list((out / "chunks").glob("*.json"))) == 6
    # the old manifest judged every planner under no corner cutting: judging under corner
    # cutting now is another run
    with pytest.raises(ValueError, match="different run"), pytest.warns(UserWarning):
        benchmark({"astar": ASTAR, "straight": StraightLine()}, p, key=1, chunk_size=8, out=out,
                  movement=MovementModel(corner_cutting=True))


class CornerCutter:
    """A host-side planner that follows corner cutting: steps diagonally from (0, 0) to (2, 2)."""

    name = "cutter"
    backend = "python"
    movement = MovementModel(corner_cutting=True)

    def plan(self, key, problems):
        b = problems.batch_size
        path = np.broadcast_to(np.array([[0, 0], [1, 1], [2, 2]], np.float32), (b, 3, 2))
        return PlanResult(jnp.asarray(path), jnp.full(b, 3, jnp.int32), None, jnp.zeros(b, jnp.int32))


def test_planner_judged_under_its_own_movement_model_unless_told(tmp_path):
    occ = np.zeros((2, 4, 4), bool)
    occ[0, 0, 1] = occ[0, 1, 0] = True  # map 0: the diagonal from (0, 0) cuts two corners
    p = make_problems(occ, np.zeros((2, 2), int), np.full((2, 2), 2))
    cut, strict = "8-connected, corner cutting, Euclidean", "8-connected, no corner cutting, Euclidean"
    own = benchmark({"cutter": CornerCutter()}, p, key=0, out=tmp_path / "own")
    assert list(own.success) == [True, True]  # judged under its own model: the cut counts
    assert set(own.movement) == {cut} and set(own.planner_movement) == {cut}
    assert np.allclose(own.path_cost, own.path_length) and np.allclose(own.path_length, 2 * np.sqrt(2))
    prov = json.loads((tmp_path / "own" / "results.provenance.json").read_text())
    assert prov["config"]["movement"]["cutter"]["judged"] == MovementModel(8, True).to_dict()
    with pytest.warns(UserWarning, match="'cutter' follows .*corner cutting.* judged under .*no corner cutting"):
        told = benchmark({"cutter": CornerCutter()}, p, key=0, movement=MOVINGAI)
    assert list(told.success) == [False, True]  # under MovingAI the cut is illegal
    assert set(told.movement) == {strict} and set(told.planner_movement) == {cut}
    assert np.isinf(told.optimal[0]) and told.optimal[1] == pytest.approx(2 * np.sqrt(2))
    # judged in moves (the GPPN paper's model): 2 moves, the fewest there are
    with pytest.warns(UserWarning, match="unit cost"):
        paper = benchmark({"cutter": CornerCutter()}, p, key=0, movement={"corner_cutting": True, "unit_cost": True})
    assert paper.success.all() and list(paper.path_cost) == [2.0, 2.0] and list(paper.optimal) == [2.0, 2.0]
    assert (paper.path_deviation == 0).all() and np.allclose(paper.path_length, 2 * np.sqrt(2))
    assert set(paper.movement) == {"8-connected, corner cutting, unit cost"}


def test_bad_arguments():
    p = _problems(n=4)
    with pytest.raises(KeyError, match="unknown planner"):
        benchmark(["no-such-planner"], p, key=0)
    with pytest.raises(ValueError, match="trials"):
        benchmark(["astar"], p, key=0, trials=0)
    with pytest.raises(TypeError, match="key"):
        benchmark(["astar"], p, key="zero")


_SHARDED = textwrap.dedent(
    """
    import sys
    import jax, numpy as np
    from tests.eval.test_benchmark import _problems
    from pbjax.eval import benchmark
    from pbjax.eval.benchmark import _mesh, _place
    assert jax.device_count() == 2, jax.devices()
    p = _problems(n=20)
    placed = _place(p, _mesh())
    assert len(placed.occupancy.sharding.device_set) == 2
    df = benchmark(["astar"], p, key=5, chunk_size=8)
    df.to_csv(sys.argv[1], index=False, float_format="%.17g")
    # a shared map table is replicated on both devices, the per-problem arrays are sharded
    from tests.eval.test_benchmark import _shared
    shared, _ = _shared()
    placed = _place(shared, _mesh())
    assert placed.maps.sharding.is_fully_replicated and len(placed.start.sharding.device_set) == 2
    df = benchmark(["astar"], shared, key=5, chunk_size=8)
    df.to_csv(sys.argv[2], index=False, float_format="%.17g")
    """
)


def test_sharded_two_devices_equals_one(tmp_path):
    """The runner on two devices gives the rows of one device. A* in chunks of 8, as the tests
    above: the single-device runs here reuse the module planner's compiled executables."""
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip(),
               JAX_PLATFORMS="cpu")
    root = Path(__file__).resolve().parents[2]
    env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    csv = tmp_path / "sharded.csv"
    proc = subprocess.run([sys.executable, "-c", _SHARDED, str(csv), str(tmp_path / "shared.csv")], env=env, cwd=root,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    sharded = pd.read_csv(csv, keep_default_na=True, dtype={"family": str, "map_name": str})
    assert jax.device_count() == 1
    single = benchmark({"astar": ASTAR}, _problems(n=20), key=5, chunk_size=8)
    cols = ["problem", "success", "path_length", "distance_left", "path_deviation", "search_space",
            "obstacle_clearance", "smoothness", "optimal", "expansions", "path_waypoints"]
    pd.testing.assert_frame_equal(sharded[cols].reset_index(drop=True), single[cols].reset_index(drop=True),
                                  check_dtype=False, rtol=1e-6)
    shared = pd.read_csv(tmp_path / "shared.csv", keep_default_na=True, dtype={"family": str, "map_name": str})
    single = benchmark({"astar": ASTAR}, _shared()[1], key=5, chunk_size=8)
    pd.testing.assert_frame_equal(shared[cols].reset_index(drop=True), single[cols].reset_index(drop=True),
                                  check_dtype=False, rtol=1e-6)


def test_ompl_side_path_continuous_metrics():
    """A real OMPL planner through the runner: continuous paths judged by the supercover rule."""
    p = _problems(n=4)
    rrt = pbjax.planners.make("rrt_connect", time_limit=0.5, max_iterations=5000, workers=1)
    df = benchmark({"rrt_connect": rrt}, p, key=2)
    r = rrt.plan(jax.random.key(0), p)  # a fresh run: judge it with the numpy reference
    from pbjax.eval import metrics

    m = metrics(p, r)
    occ, start, goal = np.asarray(p.occupancy), np.asarray(p.start), np.asarray(p.goal)
    for i in range(4):
        want = mv.continuous_path_is_legal(occ[i], np.asarray(r.path[i]), int(r.path_len[i]), start=start[i], goal=goal[i])
        assert bool(m["success"][i]) == want
    assert df.success.sum() >= 1
    # per-problem solve times from the adapter, not batch time / B
    assert df.time.nunique() > 1 and (df.time <= df.batch_time_s).all()
    assert (df.compile_s == 0).all() and np.isfinite(df.max_memory).all()
    # memory: the heap each solve allocated, measured in the worker (never a constant 0)
    assert (df.memory_kind == "heap per solve").all() and (df.max_memory > 0).all()
