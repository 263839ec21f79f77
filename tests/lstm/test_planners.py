"""The LSTM planners: legal rollouts, bagging's choice, traces, one compile per shape, shipped weights."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pbjax.planners import make
from pbjax.planners import lstm as P

from conftest import legal_path_oracle


@pytest.fixture(scope="module")
def planner():
    return make("online_lstm", init_seed=0, trace=True)


@pytest.fixture(scope="module")
def result(planner, small_problems):
    return planner.plan(jax.random.key(0), small_problems)


@pytest.fixture(scope="module")
def plain(small_problems):
    """The same network without the trace, on the same batch (the same compiled rollout)."""
    return make("online_lstm", init_seed=0).plan(jax.random.key(0), small_problems)


def test_rollouts_stay_on_free_cells_and_make_legal_moves(planner, result, small_problems):
    occ = np.asarray(small_problems.occupancy)
    path, n = np.asarray(result.path), np.asarray(result.path_len)
    stop = np.asarray(result.extras["stop"])
    for b in range(len(occ)):
        ok, why = legal_path_oracle(occ[b], np.asarray(small_problems.start[b]), None, path[b], int(n[b]))
        assert ok, f"problem {b}: {why}"
        reached = tuple(path[b, n[b] - 1].astype(int)) == tuple(np.asarray(small_problems.goal[b]))
        assert reached == (stop[b] == P.STOP_GOAL)
        np.testing.assert_array_equal(path[b, n[b] :], np.broadcast_to(path[b, n[b] - 1], path[b, n[b] :].shape))  # padding
    assert planner.cap((16, 16)) == planner.cap((20, 12)) == 8 * 32  # max_steps_factor (H + W): the map size only
    assert n.max() <= planner.cap((16, 16)) + 1
    vis = np.asarray(result.visited)
    assert not (vis & occ).any()


def test_untrained_rollout_never_walks_into_walls_without_the_visit_rule(small_problems):
    p = make("online_lstm", init_seed=3, avoid_visited=False, stuck_visits=2)
    r = p.plan(jax.random.key(0), small_problems)
    occ = np.asarray(small_problems.occupancy)
    for b in range(len(occ)):
        ok, why = legal_path_oracle(occ[b], np.asarray(small_problems.start[b]), None, np.asarray(r.path[b]), int(r.path_len[b]))
        assert ok, why


def test_trace_shapes_and_one_compile_per_shape(planner, result, plain, small_problems):
    b, t = result.path.shape[:2]
    assert result.extras["trace_points"].shape == (b, t, 2) and result.extras["trace_points"].dtype == jnp.float32
    np.testing.assert_array_equal(result.extras["trace_len"], result.path_len)
    before = P._rollout._cache_size()
    planner.plan(jax.random.key(1), small_problems)
    assert P._rollout._cache_size() == before  # the same shape compiles once
    assert "trace_points" not in plain.extras


def test_select_kernel_hand_case():
    reached = jnp.asarray([[True, False, False], [True, False, False], [False, False, False]])
    length = jnp.asarray([[9.0, 3.0, 1.0], [5.0, 2.0, 1.0], [1.0, 1.0, 1.0]])
    left = jnp.asarray([[0.0, 4.0, 7.0], [0.0, 6.0, 2.0], [3.0, 5.0, 9.0]])
    # problem 0: kernels 0 and 1 reached, 1 is shorter; 1, 2: none reached, the closest end wins
    assert P.select_kernel(reached, length, left).tolist() == [1, 0, 1]


def _exact_length(path) -> float:
    """Grid path length from its move counts (straight + sqrt(2) diagonal): equal-length paths tie exactly."""
    d = np.abs(np.diff(np.asarray(path, np.int64), axis=0)).sum(1)
    return float((d == 1).sum() + np.sqrt(2.0) * (d == 2).sum())


def test_bagging_returns_the_best_kernels_rollout(small_problems, plain):
    """Bagging of three kernels, two architectures, against each kernel rolled out alone and
    chosen by hand (success by the independent path check, length from the path's moves,
    ties to the lower index). The batch runs in two stages (6 problems, then one at a time)."""
    from pbjax.nets import OnlineLSTMConfig
    from pbjax.planners.learned import load_model

    single = make("online_lstm", init_seed=0)
    factor, stuck = single.max_steps_factor, single.stuck_visits  # the rollout settings of `plain`
    other = OnlineLSTMConfig(hidden=16)
    loaded = [load_model("online_lstm", None, None, 0), load_model("online_lstm", None, other, 2), load_model("online_lstm", None, None, 1)]
    bag_planner = P.LSTMPlanner("bagging_lstm", [m for m, _ in loaded], [c for _, c in loaded], max_steps_factor=factor,
                                stuck_visits=stuck, erase_loops=True, trace=True)
    assert bag_planner.stages((16, 16), 6) == ([64, 256], [6, 1])  # 2 (H + W) steps for all, then the rest one by one
    bag = bag_planner.plan(jax.random.key(0), small_problems)
    singles = [plain, make("online_lstm", config=other, init_seed=2, stuck_visits=stuck).plan(jax.random.key(0), small_problems),
               make("online_lstm", init_seed=1, stuck_visits=stuck).plan(jax.random.key(0), small_problems)]
    occ = np.asarray(small_problems.occupancy)
    goal = np.asarray(small_problems.goal)
    for b in range(len(occ)):
        cands = []
        for k, r in enumerate(singles):
            n = int(r.path_len[b])
            path = np.asarray(r.path[b, :n])
            ok, _ = legal_path_oracle(occ[b], np.asarray(small_problems.start[b]), None, path, n)
            assert ok
            reached = tuple(path[-1].astype(int)) == tuple(goal[b])
            cands.append((0 if reached else 1, _exact_length(path) if reached else float(np.linalg.norm(path[-1] - goal[b])), k))
        best = min(cands)[2]
        assert int(bag.extras["kernel"][b]) == best
        n = int(bag.extras["trace_len"][b])  # the trace is the chosen kernel's rollout, the path its loop erasure
        assert n == int(singles[best].path_len[b])
        np.testing.assert_array_equal(np.asarray(bag.extras["trace_points"][b]), np.asarray(singles[best].path[b]))
        assert int(bag.extras["stop"][b]) == int(singles[best].extras["stop"][b])
        erased = _np_erase_loops(np.asarray(singles[best].path[b, :n]))
        assert int(bag.path_len[b]) == len(erased)
        np.testing.assert_array_equal(np.asarray(bag.path[b, : len(erased)]), erased)
    assert bag.extras["trace_points"].shape == bag.path.shape


def _np_erase_loops(cells) -> np.ndarray:
    """Chronological loop erasure, step by step: a cell already on the kept path cuts it back to there."""
    out: list = []
    for c in map(tuple, np.asarray(cells).astype(int)):
        if c in out:
            del out[out.index(c) + 1 :]
        else:
            out.append(c)
    return np.asarray(out, float)


def test_erase_loops_hand_case_and_random_walks():
    # (0,0) (0,1) (1,1) (1,0) (0,1) (0,2) (1,2) (1,1) (2,2): the loop (0,1) .. (0,1) goes; (1,1), cut out
    # with it, is entered again later and stays
    p = np.asarray([[0, 0], [0, 1], [1, 1], [1, 0], [0, 1], [0, 2], [1, 2], [1, 1], [2, 2]])
    rng = np.random.default_rng(0)
    walks = [p]
    for _ in range(5):  # random king-move walks on a 5x5 grid
        w = [rng.integers(0, 5, 2)]
        for _ in range(int(rng.integers(1, 40))):
            w.append(np.clip(w[-1] + rng.integers(-1, 2, 2), 0, 4))
        walks.append(np.asarray(w))
    t = 48
    path = np.stack([np.concatenate([w, np.repeat(w[-1:], t - len(w), 0)]) for w in walks]).astype(np.int32)
    out, n = P.erase_loops(jnp.asarray(path), jnp.asarray([len(w) for w in walks], jnp.int32), shape=(5, 5))
    assert int(n[0]) == 6 and np.asarray(out[0, :6]).tolist() == [[0, 0], [0, 1], [0, 2], [1, 2], [1, 1], [2, 2]]
    for b, w in enumerate(walks):
        e = _np_erase_loops(w)
        assert int(n[b]) == len(e)
        np.testing.assert_array_equal(np.asarray(out[b, : len(e)]), e)
        np.testing.assert_array_equal(np.asarray(out[b, len(e) :]), np.broadcast_to(e[-1], (t - len(e), 2)))  # padding


def test_bagging_schedule_and_defaults():
    p = make("bagging_lstm", init_seeds=(0, 1))
    assert (p.max_steps_factor, p.stuck_visits) == (P.BAGGING_STEPS_FACTOR, P.BAGGING_STUCK_VISITS) == (16.0, 10)
    assert p.erase_loops and not make("online_lstm", init_seed=0).erase_loops
    assert p.cap((64, 64)) == 2048
    assert p.stages((64, 64), 1024) == ([256, 512, 1024, 2048], [1024, 256, 64, 16])
    assert p.stages((512, 512), 21) == ([2048, 4096, 16384], [21, 5, 1])
    assert p.stages((8, 8), 3) == ([256], [3])


def test_bad_options_name_the_argument():
    with pytest.raises(ValueError, match="stuck_visits"):
        make("online_lstm", init_seed=0, stuck_visits=1)
    with pytest.raises(ValueError, match="2D"):
        from pbjax import make_problems

        p3 = make_problems(np.zeros((1, 6, 6, 6), bool), np.zeros((1, 3), int), np.ones((1, 3), int))  # a 3D problem, no generator compile
        make("online_lstm", init_seed=0).plan(jax.random.key(0), p3)


@pytest.mark.parametrize("name", ["online_lstm", "cae_lstm", "bagging_lstm"])
def test_shipped_weights_load_and_plan(name, small_problems):
    from pbjax.eval.metrics import metrics
    from pbjax.planners.learned import shipped_weights

    if not shipped_weights(name).is_dir():
        pytest.fail(f"no shipped weights for {name} in {shipped_weights(name)}")
    p = make(name)
    r = p.plan(jax.random.key(0), small_problems)
    m = metrics(small_problems, r, movement=p.movement)
    assert float(np.mean(m["success"])) >= 0.5
