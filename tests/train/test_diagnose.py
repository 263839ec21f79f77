"""Diagnostics of learned policies, on hand-built cases."""

import numpy as np
import pytest

from pbjax.moves import moves
from pbjax.planners.learned import STOP_CAP, STOP_GOAL, STOP_LOOP
from pbjax.train.diagnose import accuracy_by_cost, rollout_failures

MV = [tuple(m) for m in moves(2, 8)]
WEST, EAST = MV.index((0, -1)), MV.index((0, 1))


def _corridor():
    """A free 1x4 row, goal at the west end: costs 0, 1, 2, 3; the optimal move is west."""
    labels = np.zeros((1, 1, 4, 8), bool)
    labels[0, 0, 1:, WEST] = True
    legal = np.zeros_like(labels)
    legal[0, 0, 1:, WEST] = True
    legal[0, 0, :3, EAST] = True
    cost = np.arange(4, dtype=np.float64).reshape(1, 1, 4)
    return labels, legal, cost


def test_accuracy_by_cost_counts_hand_made_predictions_in_their_bands():
    labels, legal, cost = _corridor()
    logits = np.zeros(labels.shape, np.float32)
    logits[0, 0, 1:3, WEST] = 1.0   # right at costs 1 and 2
    logits[0, 0, 3, EAST] = 5.0     # illegal at the east end: masked, so west wins there too
    logits[0, 0, 2, EAST + 1 :] = 3.0  # other illegal moves never count
    out = accuracy_by_cost(logits, legal, labels, cost, [0, 1.5, 10, 20])
    assert out["cells"] == [1, 2, 0]  # the goal cell has no optimal move and is left out
    assert out["accuracy"][:2] == [1.0, 1.0] and np.isnan(out["accuracy"][2])
    logits[0, 0, 2, EAST] = 2.0     # now wrong at cost 2
    out = accuracy_by_cost(logits, legal, labels, cost, [0, 1.5, 10])
    assert out["accuracy"] == [1.0, 0.5] and out["lo"] == [0.0, 1.5] and out["hi"] == [1.5, 10.0]


def test_accuracy_by_cost_rejects_bad_bins_and_shapes():
    labels, legal, cost = _corridor()
    with pytest.raises(ValueError, match="bins"):
        accuracy_by_cost(np.zeros(labels.shape), legal, labels, cost, [0, 5, 5])
    with pytest.raises(ValueError, match="cost_to_go"):
        accuracy_by_cost(np.zeros(labels.shape), legal, labels, cost[..., :3], [0, 5])


def test_rollout_failures_reads_the_stop_cell_of_each_path():
    cost = np.arange(12, dtype=np.float64).reshape(1, 3, 4).repeat(3, 0)
    path = np.zeros((3, 5, 2), np.float32)
    path[0, :2] = [[2, 3], [0, 0]]          # reached the goal (cost 0) in one step
    path[1, :3] = [[1, 1], [1, 2], [2, 2]]  # loop closed at (2, 2): cost 10
    path[2, :1] = [[0, 3]]                  # capped where it started
    out = rollout_failures([STOP_GOAL, STOP_LOOP, STOP_CAP], path, [2, 3, 1], [[2, 3], [1, 1], [0, 3]], cost)
    assert out["counts"] == {"goal": 1, "loop": 1, "cap": 1, "stuck": 0}
    assert out["start_cost"].tolist() == [11.0, 5.0, 3.0] and out["end_cost"].tolist() == [0.0, 10.0, 3.0]
    assert out["stop"].tolist() == ["goal", "loop", "cap"]
    with pytest.raises(ValueError, match="path_len"):
        rollout_failures([STOP_GOAL], path[:1], [0], [[0, 0]], cost[:1])


def _follow(occ, logits, start, goal, unit_cost=False):
    """Reference: walk the arg-max legal move from one cell until the goal or a repeat; the
    cost of the walk (its number of moves with ``unit_cost``)."""
    from pbjax.moves import step_is_legal

    pos, seen, cost = tuple(start), set(), 0.0
    while pos != tuple(goal):
        if pos in seen:
            return np.inf
        seen.add(pos)
        best, nxt = -np.inf, None
        for a, m in enumerate(MV):
            n = (pos[0] + m[0], pos[1] + m[1])
            if step_is_legal(occ, pos, n) and logits[pos][a] > best:
                best, nxt = logits[pos][a], n
        if nxt is None:
            return np.inf
        cost += 1.0 if unit_cost else float(np.hypot(*np.subtract(nxt, pos)))
        pos = nxt
    return cost


@pytest.mark.parametrize("unit_cost", [False, True])
def test_policy_path_costs_match_walking_every_cell(unit_cost):
    from train_oracle import random_maps

    from pbjax.moves import MovementModel
    from pbjax.train import legal_moves
    from pbjax.train.diagnose import policy_path_costs

    occ, _, goal = random_maps(3, 4, (7, 9), fill=0.3)
    rng = np.random.default_rng(0)
    logits = rng.normal(size=occ.shape + (8,)).astype(np.float32)
    legal = np.asarray(legal_moves(occ, movement=MovementModel(8)))
    got = policy_path_costs(logits, legal, goal, movement=MovementModel(8, unit_cost=unit_cost))
    n_finite = 0
    for i in range(len(occ)):
        for cell in np.argwhere(~occ[i]):
            want = _follow(occ[i], logits[i], cell, goal[i], unit_cost)
            assert got[i][tuple(cell)] == pytest.approx(want), (i, cell)
            n_finite += np.isfinite(want)
    assert 0 < n_finite < (~occ).sum()  # random policies reach the goal from some cells, not all


def test_all_states_metrics_of_the_optimal_policy_and_of_a_hand_broken_one():
    from train_oracle import dijkstra, optimal_moves, random_maps

    from pbjax.train import legal_moves
    from pbjax.train.diagnose import all_states_metrics, policy_path_costs

    occ, _, goal = random_maps(5, 3, (8, 8), fill=0.25)
    d = np.stack([dijkstra(occ[i], goal[i], 8) for i in range(3)])
    labels = np.stack([optimal_moves(occ[i], d[i], 8) for i in range(3)])
    legal = np.asarray(legal_moves(occ))
    perfect = all_states_metrics(policy_path_costs(labels.astype(np.float32), legal, goal), d, goal)
    assert perfect["success"] == 1.0 and perfect["optimal"] == 1.0
    # the corridor (costs 0..3, goal at the west end) with the cell at cost 2 pointing east:
    # cells 2 and 3 then bounce between each other and never arrive; cell 1 still does
    labels1, legal1, cost = _corridor()
    logits = labels1.astype(np.float32)
    logits[0, 0, 2, EAST] = 2.0
    pc = policy_path_costs(logits, legal1, [[0, 0]])
    assert pc[0, 0].tolist() == [0.0, 1.0, np.inf, np.inf]
    out = all_states_metrics(pc, cost, [[0, 0]])
    assert out["success"] == pytest.approx(1 / 3) and out["optimal"] == pytest.approx(1 / 3)
    # a detour: a path that arrives but is longer counts as a success, not as optimal
    longer = np.array([[[0.0, 1.0, 2.5, 3.0]]])
    out = all_states_metrics(longer, cost, [[0, 0]])
    assert out["success"] == 1.0 and out["optimal"] == pytest.approx(2 / 3)


def test_all_states_from_one_forward_pass_match_the_separate_calls():
    """rollout_metrics(all_states=True) reuses the forward pass: its rollout rates equal a plain
    call's, its all-states rates equal policy_path_costs on the planner's own policy."""
    import jax

    from pbjax.nets import GPPNConfig
    from pbjax.planners.learned import LearnedPlanner
    from pbjax.train import DataConfig, TrainConfig, build_model, generate_dataset, rollout_metrics
    from pbjax.train.diagnose import all_states_metrics, policy_path_costs

    cfg = TrainConfig(model=GPPNConfig(k=4, channels=4, kernel=3), data=DataConfig(shape=(12, 12)))
    planner = LearnedPlanner("gppn", build_model(cfg, jax.random.key(3)), cfg.network, batch_size=8)
    ds = generate_dataset(jax.random.key(4), families=("uniform",), n_maps=10, shape=(12, 12), fields=("cost_to_go",))
    both, plain = rollout_metrics(planner, ds, all_states=True), rollout_metrics(planner, ds)
    assert {k: both[k] for k in ("success", "optimal", "n")} == {k: plain[k] for k in ("success", "optimal", "n")}
    logits, legal = planner.policy(ds.problems())
    pc = policy_path_costs(np.asarray(logits), np.asarray(legal), ds["goal"], movement=planner.movement)
    want = all_states_metrics(pc, ds["cost_to_go"], ds["goal"])
    assert (both["all_success"], both["all_optimal"]) == (want["success"], want["optimal"])
    with pytest.raises(ValueError, match="policy: expected logits and legal of shape"):
        planner.plan(jax.random.key(0), ds.problems(), policy=(logits[:3], legal[:3]))


@pytest.mark.parametrize("unit_cost,optimal,deviation", [(True, 1.0, 0.0), (False, 0.0, (2 * np.sqrt(2) - 2) / 2 * 100)])
def test_rollout_metrics_count_moves_on_a_unit_cost_dataset(unit_cost, optimal, deviation):
    """(0, 0) -> (1, 1) -> (2, 0) on an open 3x3 map: 2 moves, the fewest, but 2 sqrt 2 long
    where going straight down is 2."""
    import jax.numpy as jnp

    from pbjax.moves import MovementModel
    from pbjax.train import from_problems, rollout_metrics
    from pbjax.types import PlanResult, make_problems

    class Fixed:
        def plan(self, key, problems):
            path = jnp.asarray([[[0, 0], [1, 1], [2, 0]]], jnp.float32)
            return PlanResult(path=path, path_len=jnp.asarray([3]), visited=None, expansions=jnp.asarray([2]))

    probs = make_problems(np.zeros((1, 3, 3), bool), np.array([[0, 0]]), np.array([[2, 0]]))
    ds = from_problems(probs, fields=("cost_to_go",), movement=MovementModel(corner_cutting=True, unit_cost=unit_cost))
    m = rollout_metrics(Fixed(), ds)
    assert m["success"] == 1.0 and m["optimal"] == optimal
    assert m["deviation"] == pytest.approx(deviation)
