"""The sequence and reconstruction tasks in the shared training loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pbjax.train import TrainConfig, fit
from pbjax.train.fit import loss_and_metrics
from pbjax.train.seq import sequence_dataset


def test_masked_set_loss_hand_case():
    # two steps of one sequence; the second is padding (no labels) and must not count
    logits = jnp.asarray([[[0.0, 1.0, 2.0, 5.0], [9.0, 0.0, 0.0, 0.0]]])
    legal = jnp.asarray([[[True, True, True, False], [True, True, True, True]]])
    labels = jnp.asarray([[[False, True, True, False], [False, False, False, False]]])
    t = loss_and_metrics(logits, labels, legal)
    want = -np.log((np.e**1 + np.e**2) / (1 + np.e**1 + np.e**2))  # move 3 is illegal: out of the sum
    np.testing.assert_allclose(float(t["loss_sum"]), want, rtol=1e-5)
    assert float(t["count"]) == 1 and float(t["correct"]) == 1  # arg-max legal = move 2, optimal


@pytest.fixture(scope="module")
def seq_data(small_problems):
    return sequence_dataset(small_problems, max_len=40)


def test_sequence_dataset_fields(seq_data, small_problems):
    assert seq_data["step_labels"].shape == (6, 40, 8)
    assert seq_data["traj_reached"].all()
    m = seq_data["traj_mask"]
    # every real step has at least one optimal move, none on padding
    assert (seq_data["step_labels"].any(-1) == m).all()
    assert (m.sum(1) == seq_data["traj_length"]).all()


def _cfg(model, epochs, lr=1e-2):
    return TrainConfig(model=model, data={"shape": [16, 16]}, schedule={"batch_size": 3, "epochs": epochs, "val_metric": "loss"},
                       optim={"learning_rate": lr}, max_steps_factor=4.0)


def test_tiny_online_lstm_loss_falls(seq_data, tmp_path):
    ds = seq_data.take(np.concatenate([np.arange(6)] * 2))
    r = fit(_cfg({"name": "online_lstm", "hidden": 8, "head": 8}, 6), ds, tmp_path, progress=False, plot=False)
    losses = [h["train_loss"] for h in r.history]
    assert losses[-1] < 0.8 * losses[0], losses


def test_cae_lstm_encoder_gets_no_gradient_when_frozen(seq_data):
    from pbjax.train import build_model
    from pbjax.train.fit import pure_apply
    from pbjax.train.tasks import SequenceTask

    batch = {k: jnp.asarray(seq_data[k][:3]) for k in SequenceTask.keys}
    for frozen in (True, False):
        cfg = _cfg({"name": "cae_lstm", "hidden": 8, "head": 8, "cae_size": 16, "cae_channels": [4, 4], "cae_latent": 4,
                    "freeze_encoder": frozen}, 1)
        apply, params = pure_apply(build_model(cfg, jax.random.key(0)))
        # one compiled gradient per setting (run eagerly, every op of the model compiled on its own)
        grads = jax.jit(jax.grad(lambda p: SequenceTask().terms(apply, cfg, p, batch)["loss_sum"]))(params)
        enc = max(float(jnp.abs(g).max()) for g in jax.tree.leaves(grads["cae"]["enc"]))
        assert (enc == 0.0) == frozen
        assert max(float(jnp.abs(g).max()) for g in jax.tree.leaves(grads["cells"])) > 0.0


@pytest.mark.slow
def test_tiny_cae_lstm_loss_falls(seq_data, tmp_path):
    cfg = _cfg({"name": "cae_lstm", "hidden": 8, "head": 8, "cae_size": 16, "cae_channels": [4, 4], "cae_latent": 4}, 4)
    r = fit(cfg, seq_data.take(np.concatenate([np.arange(6)] * 2)), tmp_path, progress=False, plot=False)
    assert r.history[-1]["train_loss"] < 0.9 * r.history[0]["train_loss"]


def test_cae_reconstructs_better_than_the_mean_map(small_problems, tmp_path):
    from pbjax import maps
    from pbjax.nets import load_network
    from pbjax.train.data import from_problems

    # 96 training and 32 held-out block maps, independent draws of the generator, made two at a
    # time: the generator the small_problems fixture compiled (block, 2 maps, 16x16), not two more
    pairs = [maps.generate("block", jax.random.fold_in(jax.random.key(1), i), 2, shape=(16, 16)) for i in range(64)]
    train = maps.stack_problems(pairs[:48])
    held = maps.stack_problems(pairs[48:]).occupancy
    cfg = TrainConfig(model={"name": "cae", "size": 16, "channels": [8, 16], "latent": 16}, data={"shape": [16, 16]},
                      schedule={"batch_size": 16, "epochs": 25, "val_metric": "loss"}, optim={"learning_rate": 1e-2})
    fit(cfg, from_problems(train, fields=()), tmp_path, progress=False, plot=False)
    model, _, _ = load_network(tmp_path / "best")
    target = np.asarray(held, np.float64)
    prob = np.clip(1 / (1 + np.exp(-np.asarray(model(held), np.float64))), 1e-6, 1 - 1e-6)
    mean = np.clip(np.asarray(train.occupancy, np.float64).mean(0), 1e-6, 1 - 1e-6)

    def bce(q):
        return float(-(target * np.log(q) + (1 - target) * np.log(1 - q)).mean())

    assert bce(prob) < 0.8 * bce(np.broadcast_to(mean, target.shape)), (bce(prob), bce(mean))


def test_fit_names_missing_sequence_arrays(small_problems, tmp_path):
    from pbjax.train.data import from_problems

    with pytest.raises(ValueError, match="step_labels"):
        fit(_cfg({"name": "online_lstm", "hidden": 8}, 1), from_problems(small_problems, fields=()), tmp_path, progress=False)
