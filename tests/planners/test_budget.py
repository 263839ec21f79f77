"""Memory-budgeted planning: a batch too big for the budget is planned in chunks with the same
results, and one problem too big for it is refused before anything is allocated."""

import numpy as np
import pytest

from pbjax import make_problems, planners
from pbjax.planners import budget
from pbjax.planners.budget import MemoryBudgetError


def _problems(n=5, shape=(24, 20)):
    """``n`` problems sharing two maps with random walls (a table of 2 maps + a map index)."""
    rng = np.random.default_rng(3)
    maps = rng.random((2,) + shape) < 0.25
    maps[:, 1, :] = False
    maps[:, -2, :] = False
    starts = np.stack([[1, rng.integers(shape[1])] for _ in range(n)])
    goals = np.stack([[shape[0] - 2, rng.integers(shape[1])] for _ in range(n)])
    index = np.arange(n) % 2
    return make_problems(maps, starts, goals, map_index=index)


def _chunk_budget(planner, p, c):
    """A budget under which ``planner`` plans ``p`` in chunks of ``c``: the batch's outputs
    plus ``c + 1/2`` times one problem's compiled memory (with the safety factor)."""
    one, out = planner.problem_memory_mb(p)
    assert one > out > 0
    return p.batch_size * out + (c + 0.5) * one * budget.SAFETY


@pytest.mark.parametrize("name,kw", [("dijkstra", {}), ("astar", {"impl": "jax"}), ("astar", {})])
def test_chunked_plan_equals_the_whole_batch(name, kw):
    p = _problems()
    whole = planners.make(name, **kw)
    limit = _chunk_budget(whole, p, 2)
    small = planners.make(name, memory_budget_mb=limit, **kw)
    assert small.chunk_size(p) == 2 and whole.chunk_size(p) == p.batch_size
    a, b = whole.plan(None, p), small.plan(None, p)
    for field in ("path", "path_len", "visited", "expansions"):
        np.testing.assert_array_equal(np.asarray(getattr(a, field)), np.asarray(getattr(b, field)), err_msg=field)
    assert int(np.asarray(b.path_len).min()) > 0  # the corridors keep every problem solvable


def test_one_problem_over_the_budget_is_refused_before_planning():
    p = _problems(3, (40, 40))
    small = planners.make("dijkstra", memory_budget_mb=0.01)
    with pytest.raises(MemoryBudgetError, match=r"dijkstra: one problem on a 40x40 map needs about .* memory budget of 0 MB"):
        small.plan(None, p)


def test_budget_arguments_are_checked():
    with pytest.raises(ValueError, match="memory_budget_mb"):
        planners.make("astar", memory_budget_mb=-1)
    with pytest.raises(ValueError, match="memory_budget_mb"):
        planners.make("astar", memory_budget_mb=float("nan"))
    with pytest.raises(TypeError, match="rrt_connect.*memory_budget_mb"):
        planners.make("rrt_connect", memory_budget_mb=100)


def test_default_budget_reads_the_environment(monkeypatch):
    monkeypatch.setenv("PBJAX_MEMORY_BUDGET_MB", "123.5")
    assert budget.default_budget_mb() == 123.5
    monkeypatch.setenv("PBJAX_MEMORY_BUDGET_MB", "lots")
    with pytest.raises(ValueError, match="PBJAX_MEMORY_BUDGET_MB"):
        budget.default_budget_mb()
    monkeypatch.delenv("PBJAX_MEMORY_BUDGET_MB")
    assert budget.default_budget_mb() > 0  # half of what /proc/meminfo says is available


def test_chunk_size_arithmetic_by_hand():
    calls = []

    def one():
        calls.append(1)
        return 10.0 / budget.SAFETY  # 10 MB a problem, safety included

    # cheap bound: 4 problems x 100 cells x 64 B fits 1 MB, no memory analysis
    assert budget.chunk_size("x", 4, (10, 10), 1.0, one, lambda: 0.5) == 4 and not calls
    # 1000 x 1000 cells: analysis; (100 - 4 x 0.5) // 10 = 9 problems at once, at most the batch
    assert budget.chunk_size("x", 4, (1000, 1000), 100.0, one, lambda: 0.5) == 4
    assert budget.chunk_size("x", 40, (1000, 1000), 100.0, one, lambda: 0.5) == 8  # (100 - 20) // 10
    with pytest.raises(MemoryBudgetError, match="x: one problem on a 1000x1000 map needs about 10 MB"):
        budget.chunk_size("x", 4, (1000, 1000), 9.0, one, lambda: 0.5)


@pytest.mark.slow
@pytest.mark.parametrize("impl", ["auto", pytest.param("jax", id="jax-30min")])
def test_astar_on_twelve_problems_of_a_large_voxel_map(data, impl):
    """12 scenario problems of the Warframe map A1 (255 x 390 x 896 voxels) under a 6 GB budget,
    every cost the scenario's optimum: the compiled CPU kernel (about 10 s, 3 GB resident) and
    the JAX kernel, which needs about 1.7 GB per problem and plans them in chunks (tens of
    minutes on a 2-core CPU)."""
    from pbjax.maps.io import load_voxel

    p = load_voxel(data / "voxel3d" / "A1.3dmap", max_problems=12)
    planner = planners.make("astar", impl=impl, memory_budget_mb=6000)
    assert p.batch_size == 12 and p.num_maps == 1
    r = planner.plan(None, p)
    cost = np.asarray(r.extras["cost"], np.float64)
    np.testing.assert_allclose(cost, np.asarray(p.optimal, np.float64), rtol=1e-4)
