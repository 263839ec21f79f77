"""Learned planners: rollout stopping rules on hand-made policies, the registry contract, loading."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

import pbjax.planners as P
from pbjax import make_problems
from pbjax.grid import legal_moves
from pbjax.moves import MOVINGAI, MovementModel, moves, path_is_legal
from pbjax.nets import GPPNConfig, VINConfig
from pbjax.planners import learned
from pbjax.train import TrainConfig, build_model, save_model
from pbjax.types import validate_result

MV = [tuple(m) for m in moves(2)]
TINY = {"vin": VINConfig(k=4, channels=6), "gppn": GPPNConfig(k=3, channels=6, kernel=3)}


def _corridor(n=4):
    occ = np.ones((n, 3, 10), bool)
    occ[:, 1, :] = False
    return occ


def _prefer(shape, *moves_by_rank):
    """Logits preferring the given moves in order, at every cell."""
    lg = np.zeros(shape + (8,), np.float32)
    for r, m in enumerate(moves_by_rank):
        lg[..., MV.index(m)] = 10.0 - r
    return lg


def _roll(occ, logits, start, goal, cap):
    legal = legal_moves(jnp.asarray(occ))
    out = learned.rollout(jnp.asarray(logits), legal, jnp.asarray(start), jnp.asarray(goal), max_steps=cap, movement=MovementModel(8))
    return [np.asarray(o) for o in out]


def test_rollout_stops_at_goal_loop_cap_and_when_stuck():
    occ = _corridor(4)
    occ[3, 1, 1] = True  # problem 3: the start (1, 0) is walled in
    lg = _prefer((4, 3, 10), (-1, 0), (0, 1))  # "up" is always illegal here: masked, so "right"
    lg[2, :, 5:] = _prefer((3, 5), (0, -1))  # problem 2: right until column 5, then left
    start = np.array([[1, 0]] * 4)
    goal = np.array([[1, 9]] * 4)
    cap = np.array([20, 3, 20, 20])
    res = {}
    for i in range(4):  # one call per cap; the kernel itself is batched
        path, n, vis, steps, stop = _roll(occ[i : i + 1], lg[i : i + 1], start[i : i + 1], goal[i : i + 1], int(cap[i]))
        res[i] = (path[0], int(n[0]), vis[0], int(steps[0]), int(stop[0]))
    path, n, vis, steps, stop = res[0]
    assert stop == learned.STOP_GOAL and n == 10 and steps == 9
    assert path_is_legal(occ[0], path, n, start=start[0], goal=goal[0])
    assert vis.sum() == 10 and path.shape == (21, 2) and (path[n:] == goal[0]).all()
    path, n, _, steps, stop = res[1]
    assert stop == learned.STOP_CAP and n == 4 and steps == 3
    np.testing.assert_array_equal(path[:4], [[1, 0], [1, 1], [1, 2], [1, 3]])
    path, n, _, _, stop = res[2]
    assert stop == learned.STOP_LOOP and n == 6 and tuple(path[n - 1]) == (1, 5)
    path, n, _, steps, stop = res[3]
    assert stop == learned.STOP_STUCK and n == 1 and steps == 0 and (path == [1, 0]).all()


def test_rollouts_are_batched_and_converge_together():
    occ = _corridor(300)
    lg = _prefer((300, 3, 10), (0, 1))
    start = np.stack([np.ones(300, int), np.arange(300) % 9], 1)
    goal = np.array([[1, 9]] * 300)
    path, n, _, steps, stop = _roll(occ, lg, start, goal, 12)
    assert (stop == learned.STOP_GOAL).all()
    np.testing.assert_array_equal(steps, 9 - start[:, 1])


def _problems(n=3, shape=(12, 12)):
    rng = np.random.default_rng(0)
    occ = rng.random((n,) + shape) < 0.2
    occ[:, 0, 0] = occ[:, -1, -1] = False
    return make_problems(occ, np.zeros((n, 2), int), np.full((n, 2), shape[0] - 1))


@pytest.mark.parametrize("name", ["vin", "gppn"])
def test_registered_planner_contract(name, tmp_path):
    assert name in P.names(family="learned")
    cfg = TrainConfig(model=TINY[name])
    probs = _problems()
    planner = P.make(name, config=cfg, init_seed=3)
    assert planner.movement == MovementModel(8) == cfg.movement  # the model it is judged under: its training config's
    res = planner.plan(jax.random.key(0), probs)
    validate_result(res, probs)
    cap = int(np.ceil(cfg.max_steps_factor * 24))
    assert res.path.shape == (3, cap + 1, 2) and res.path.dtype == jnp.float32
    for i in range(3):
        n = int(res.path_len[i])
        assert 1 <= n <= cap + 1 and int(res.expansions[i]) == n - 1
        assert path_is_legal(np.asarray(probs.occupancy[i]), np.asarray(res.path[i]), n, start=np.asarray(probs.start[i]))
    assert set(np.asarray(res.extras["stop"]).tolist()) <= {1, 2, 3, 4}
    # the same weights through a saved checkpoint give the same rollouts
    model = build_model(cfg, jax.random.key(3))
    save_model(tmp_path / "m", nnx.to_pure_dict(nnx.state(model)), cfg)
    again = P.make(name, checkpoint=tmp_path / "m", max_steps=5).plan(jax.random.key(1), probs)
    assert again.path.shape == (3, 6, 2)
    np.testing.assert_array_equal(np.asarray(again.path[:, :6]), np.asarray(res.path[:, :6]))
    # the network config alone (no training config) builds the same planner
    same = P.make(name, config=cfg.model, init_seed=3).plan(jax.random.key(0), probs)
    np.testing.assert_array_equal(np.asarray(same.path), np.asarray(res.path))


@pytest.mark.parametrize("b,batch_size,sizes", [(7, 3, [3, 3, 3]), (5, 4, [3, 3]), (4, 4, [4]), (2, 4, [2])])
def test_policy_runs_the_fewest_even_forward_passes(b, batch_size, sizes):
    """A batch over ``batch_size`` runs in the fewest passes of at most that size, split
    evenly (the last padded to the same size), and each problem gets the logits it gets alone."""
    probs = _problems(b)
    planner = P.make("vin", config=TINY["vin"], init_seed=1, batch_size=batch_size)
    seen, forward = [], planner._forward
    planner._forward = lambda state, occ, goal: seen.append(occ.shape[0]) or forward(state, occ, goal)
    logits, legal = planner.policy(probs)
    assert seen == sizes and logits.shape[0] == legal.shape[0] == b
    planner._forward = forward
    for i in range(b):
        alone, alone_legal = planner.policy(probs[i : i + 1])
        np.testing.assert_allclose(np.asarray(logits[i]), np.asarray(alone[0]), rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(np.asarray(legal[i]), np.asarray(alone_legal[0]))


def test_a_planner_plans_under_the_movement_model_it_was_trained_under(tmp_path):
    cfg = TrainConfig(model=TINY["vin"], movement=MovementModel(4, unit_cost=True))
    save_model(tmp_path / "m", nnx.to_pure_dict(nnx.state(build_model(cfg, jax.random.key(0)))), cfg)
    planner = P.make("vin", checkpoint=tmp_path / "m")
    assert planner.movement == MovementModel(4, unit_cost=True)
    logits, legal = planner.policy(_problems(1))
    assert logits.shape[-1] == legal.shape[-1] == 4
    assert P.make("vin", checkpoint=tmp_path / "m", connectivity=4, unit_cost=True).movement == planner.movement
    with pytest.raises(ValueError, match="trained under 4-connected.*not 8-connected"):
        P.make("vin", checkpoint=tmp_path / "m", movement=MOVINGAI)
    # an untrained network takes the movement model it is given
    assert P.make("gppn", config=TINY["gppn"], init_seed=0, corner_cutting=True).movement == MovementModel(8, corner_cutting=True)


def test_loading_errors(tmp_path, monkeypatch):
    monkeypatch.setattr(learned, "_WEIGHTS", tmp_path / "none")
    with pytest.raises(FileNotFoundError, match="no pretrained weights are shipped"):
        P.make("vin")
    cfg = TrainConfig(model=TINY["vin"])
    model = build_model(cfg, jax.random.key(0))
    save_model(tmp_path / "v", nnx.to_pure_dict(nnx.state(model)), cfg)
    with pytest.raises(ValueError, match="holds a 'vin' model, not 'gppn'"):
        P.make("gppn", checkpoint=tmp_path / "v")
    with pytest.raises(ValueError, match="max_steps"):
        P.make("vin", checkpoint=tmp_path / "v", max_steps=0)
    occ3 = np.zeros((1, 3, 3, 3), bool)
    p3 = make_problems(occ3, np.zeros((1, 3), int), np.ones((1, 3), int))
    with pytest.raises(ValueError, match="2D maps only"):
        P.make("vin", checkpoint=tmp_path / "v").plan(jax.random.key(0), p3)


def test_shipped_weights_load_and_plan():
    """The pretrained models ship with the package and solve block maps (on 1000 held-out
    ones: VIN 99.9 %, GPPN 100.0 %), judged by the independent path checker."""
    from pbjax.maps import generate

    from pbjax.train import load_model

    probs = generate("block", jax.random.key(11), 24, shape=(64, 64))
    for name in ("vin", "gppn"):
        planner = P.make(name)
        _, cfg, _ = load_model(learned.shipped_weights(name))
        assert cfg.data.shape == (64, 64) and cfg.model.name == name == planner.config.model.name
        assert cfg.network == planner.config and planner.movement == MOVINGAI.resolve(2)
        res = planner.plan(jax.random.key(0), probs)
        validate_result(res, probs)
        ok = [path_is_legal(np.asarray(probs.occupancy[i]), np.asarray(res.path[i]), int(res.path_len[i]),
                            start=np.asarray(probs.start[i]), goal=np.asarray(probs.goal[i])) for i in range(24)]
        assert sum(ok) >= 22, (name, sum(ok))


def test_shipped_weights_name_no_path_of_the_training_machine():
    """Shipped files are package data: no orbax commit marker (it records the folder the
    checkpoint was written to) and no ``init_from`` folder in the config."""
    import json
    from pathlib import Path

    from pbjax.planners.learned import shipped_weights

    for name in ("vin", "gppn"):
        root = Path(shipped_weights(name))
        assert not list(root.rglob("commit_success.txt")), name
        assert TrainConfig.from_dict(json.loads((root / "config.json").read_text())["config"]).schedule.init_from == ""


def test_ship_weights_swaps_the_folder_in_only_when_it_is_complete(tmp_path, monkeypatch):
    monkeypatch.setattr(learned, "_WEIGHTS", tmp_path)
    old = tmp_path / "vin"
    old.mkdir()
    (old / "config.json").write_text("old")

    def broken(d):
        d.mkdir()
        (d / "config.json").write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        learned.ship_weights("vin", broken)
    assert (old / "config.json").read_text() == "old"  # the shipped weights are untouched

    def good(d):
        d.mkdir()
        (d / "config.json").write_text("new")

    assert learned.ship_weights("vin", good) == old
    assert (old / "config.json").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vin"]  # no staged or old copy left
    with pytest.raises(FileNotFoundError, match="fill: wrote no folder"):
        learned.ship_weights("vin", lambda d: None)
    assert (old / "config.json").read_text() == "new"
