"""``pbjax train mpnet``: MPNet through the shared training loop (task ``"waypoints"``).

Oracles: the task's loss and accuracy recomputed by hand for a fake network; an
uninterrupted run against one stopped by ``--max-steps`` and resumed (the per-step PRNG keys
must come back the same); the saved model's test-map paths against the numpy reference
segment check (``pbjax.moves.continuous_path_is_legal``).
"""

import contextlib
import io
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cli_runs import FAMILIES, save_random_maps, train
SETS = [f"data.families={list(FAMILIES)}", "data.shape=[16,16]", "schedule.epochs=6", "schedule.batch_size=3",
        "schedule.val_metric=loss", "optim.learning_rate=1e-2", "model.latent=8", "model.enc_hidden=[8,8]",
        "model.hidden=[16,16]", "model.n_points=64"]


def _train(workdir, sets, *extra):
    return train("mpnet", workdir, sets, *extra)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run on 15 random-fill 16x16 maps: its folder and what it printed."""
    tmp = tmp_path_factory.mktemp("mpnet")
    save_random_maps(tmp / "maps.npz", 5)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert _train(tmp / "full", SETS + [f"data.dataset={tmp / 'maps.npz'}"]) == 0
    return tmp / "full", out.getvalue()


def test_waypoint_task_terms_by_hand():
    """A fake network that proposes x + (3, 4) / (0.3, 0.4): squared errors in units of
    ``scale`` summed over the real, weighted samples; within one cell counts as correct."""
    from pbjax.nets.mpnet import MPNetConfig
    from pbjax.train import TrainConfig
    from pbjax.train.tasks import WaypointTask

    cfg = TrainConfig(model=MPNetConfig(n_points=8, scale=10.0))
    occ = np.zeros((2, 6, 6), bool)
    occ[:, 2, 2] = True
    x = jnp.asarray([[[1.0, 1.0], [2.0, 3.0]], [[4.0, 4.0], [0.0, 0.0]]])
    y = x + jnp.asarray([[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]])
    step = jnp.asarray([[[3.0, 4.0], [0.3, 0.4]], [[0.3, 0.4], [3.0, 4.0]]])
    seen = {}

    def apply(params, pts, xx, g, key, o):
        seen.update(pts=pts, key=key, o=o)
        return xx + step

    batch = {"occupancy": jnp.asarray(occ), "mp_x": x, "mp_g": x, "mp_y": y, "mp_mask": jnp.asarray([[True, True], [True, False]]),
             "key": jax.random.key(0)}
    t = WaypointTask().terms(apply, cfg, None, batch, jnp.asarray([1.0, 0.5]), train=False)
    # map 0: squared errors 25 and 0.25 (/ 10^2), correct 0 and 1; map 1 at weight 0.5: 0.25, correct;
    # its second sample is padding
    assert float(t["loss_sum"]) == pytest.approx((25 + 0.25) / 100 + 0.5 * 0.25 / 100)
    assert float(t["correct"]) == pytest.approx(1 + 0.5) and float(t["count"]) == pytest.approx(2 + 0.5)
    assert seen["key"] is None and seen["o"] is None  # no dropout out of training; patch 0 reads no map
    pts = np.asarray(seen["pts"])
    assert pts.shape == (2, 8, 2) and np.all(np.abs(pts - 2.0) <= 0.5)  # inside the one blocked cell's box
    WaypointTask().terms(apply, cfg, None, batch, None, train=True)
    assert seen["key"] is not None  # dropout masks drawn in training


def test_training_lowers_the_loss_and_the_model_plans_legal_paths(reference):
    from pbjax.moves import continuous_path_is_legal
    from pbjax.planners import make
    from pbjax.train import load_dataset, split_indices

    wd, printed = reference
    res = json.loads((wd / "results.json").read_text())
    hist = res["history"]
    assert len(hist) == 6 and res["task"] == "waypoints" and res["test_unit"] == "per-proposal"
    assert hist[-1]["train_loss"] < 0.8 * hist[0]["train_loss"], [h["train_loss"] for h in hist]
    assert "family" in printed and "test per-proposal" in printed
    ds = load_dataset(wd.parent / "maps.npz")
    test = split_indices(jax.random.split(jax.random.key(0), 3)[0], len(ds), (0.6, 0.2, 0.2))[2]
    planner = make("mpnet", checkpoint=wd)
    problems = ds.take(test).problems()
    out = planner.plan(jax.random.key(0), problems)
    path, n = np.asarray(out.path), np.asarray(out.path_len)
    for i in range(len(test)):  # a path the planner returns is legal (its legal prefix when it failed)
        assert continuous_path_is_legal(np.asarray(problems.occupancy[i]), path[i], int(n[i]), start=problems.start[i])
    rates = {f: m["success"] for f, m in res["rollout"].items()}
    assert rates and all(0.0 <= r <= 1.0 for r in rates.values())


def test_resume_after_max_steps_matches_the_uninterrupted_run(reference, tmp_path, capsys):
    """Per-step PRNG keys (point clouds, dropout) depend on the seed and the step only."""
    from flax import nnx

    from pbjax.nets import load_network

    wd, _ = reference
    sets = SETS + [f"data.dataset={wd.parent / 'maps.npz'}"]
    assert _train(tmp_path, sets, "--max-steps", "7") == 0  # 9 train maps, 3 steps per epoch: inside epoch 3
    assert _train(tmp_path, sets) == 0
    assert "resumed at step 7" in (tmp_path / "train.log").read_text()
    full, part = (json.loads((d / "results.json").read_text()) for d in (wd, tmp_path))
    assert part["steps"] == full["steps"] == 18
    for a, b in zip(full["history"], part["history"], strict=True):
        assert {k: v for k, v in a.items() if k != "seconds"} == {k: v for k, v in b.items() if k != "seconds"}
    pa, pb = (jax.tree.leaves(nnx.state(load_network(d / "best")[0], nnx.Param)) for d in (wd, tmp_path))
    assert len(pa) == len(pb) and all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(pa, pb))
