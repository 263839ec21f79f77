"""Checkpoints that cannot be read: a resume falls back to the newest intact one, and every
error names the folder, the step and the damaged file instead of orbax / TensorStore text."""

import importlib
import shutil
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from train_oracle import random_maps

from pbjax import make_problems
from pbjax.grid import legal_moves
from pbjax.nets import config_class
from pbjax.train import OptimConfig, ScheduleConfig, TrainConfig, fit, from_problems, load_model, save_model
from pbjax.train import checkpoint as ckpt
from pbjax.train.checkpoint import CheckpointError, CheckpointWarning
from pbjax.train.data import Dataset


def _truncate_arrays(step_dir):
    """Cuts every array data file of a checkpoint step to 10 bytes (a disk-full / killed write)."""
    files = [f for f in step_dir.rglob("*") if f.is_file() and f.parent.name == "d"]
    assert files
    for f in files:
        f.write_bytes(f.read_bytes()[:10])


def _toy(x):
    return {"w": jnp.full((3, 4), float(x)), "b": {"c": jnp.arange(2, dtype=jnp.int32) + x}, "step": jnp.asarray(x, jnp.int32)}


@pytest.fixture(scope="module")
def toy_dir(tmp_path_factory):
    """Toy training states saved as checkpoints 1, 2 and 3 (state values = the step)."""
    d = tmp_path_factory.mktemp("toy") / "checkpoints"
    with ckpt.checkpoint_manager(d, max_to_keep=3) as m:
        for s in (1, 2, 3):
            ckpt.save_state(m, s, _toy(s), {"step": s})
    return d


@pytest.fixture
def toy(toy_dir, tmp_path):
    d = tmp_path / "checkpoints"
    shutil.copytree(toy_dir, d)
    return d


def _restore(d, step=None):
    with ckpt.checkpoint_manager(d, max_to_keep=3) as m:
        return ckpt.restore_state(m, _toy(0), step)


def test_damaged_meta_json_falls_back_to_the_previous_step(toy):
    (toy / "3" / "meta" / "metadata").write_text('{"step": 3')
    with pytest.warns(CheckpointWarning, match=r"checkpoint step 3 is damaged \(meta/metadata is not valid JSON .*\); "
                                               r"moved it to .*checkpoints\.corrupt/3 and resumed from step 2"):
        state, meta, step = _restore(toy)
    assert step == 2 and meta == {"step": 2} and int(state["step"]) == 2 and float(state["w"][0, 0]) == 2.0
    assert not (toy / "3").exists() and (toy.parent / "checkpoints.corrupt" / "3" / "meta").is_dir()
    with ckpt.checkpoint_manager(toy, max_to_keep=3) as m:  # step 3 can be saved again
        assert m.all_steps() == [1, 2]
        ckpt.save_state(m, 3, _toy(3), {"step": 3})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _restore(toy)[2] == 3


def test_a_named_damaged_step_is_a_clear_error(toy, capfd):
    _truncate_arrays(toy / "3")
    with pytest.raises(CheckpointError, match=r"checkpoints: checkpoint step 3: state/(.*/)?d/\w+ is truncated or corrupt: "
                                              r"Requested byte range .* is not valid for value of size 10 \(OUT_OF_RANGE\)$"):
        _restore(toy, 3)
    (toy / "2" / "state" / "_METADATA").write_text("{")
    with pytest.raises(CheckpointError, match=r"checkpoint step 2: state/_METADATA is not valid JSON"):
        _restore(toy, 2)
    err = capfd.readouterr().err
    assert "Event loop is closed" not in err and "tensorstore_spec" not in err


def test_no_intact_checkpoint_is_a_clear_error_and_moves_nothing(toy):
    for s in (1, 2, 3):
        _truncate_arrays(toy / str(s))
    with pytest.raises(CheckpointError, match=r"checkpoints: no intact checkpoint \(step 3: state/.* is truncated or corrupt.*; "
                                              r"step 2: .*; step 1: .*\); delete the folder or use resume=False"):
        _restore(toy)
    assert sorted(p.name for p in toy.iterdir()) == ["1", "2", "3"]


def test_a_checkpoint_of_another_model_is_not_taken_for_a_damaged_one(toy):
    other = {**_toy(0), "w": jnp.zeros((3, 5))}
    with ckpt.checkpoint_manager(toy, max_to_keep=3) as m:
        with pytest.raises(CheckpointError, match="checkpoint step 3: holds a training state of other shapes than this run's"):
            ckpt.restore_state(m, other)
    assert sorted(p.name for p in toy.iterdir()) == ["1", "2", "3"]


def test_damaged_saved_model_names_the_folder_and_file(tmp_path):
    from flax import nnx

    cfg = TrainConfig(model=config_class("vin")(k=2, channels=4))
    shapes = nnx.to_pure_dict(nnx.state(nnx.eval_shape(lambda: ckpt.build_model(cfg, jax.random.key(0))), nnx.Param))
    m = save_model(tmp_path / "m", jax.tree.map(lambda x: np.zeros(x.shape, x.dtype), shapes), cfg)
    shutil.copytree(m, tmp_path / "m2")
    (m / "config.json").write_text('{"config": ')
    with pytest.raises(CheckpointError, match=r"/m: config.json is not valid JSON \(Expecting value, line 1 column 12\)"):
        load_model(m)
    _truncate_arrays(tmp_path / "m2" / "params")
    with pytest.raises(CheckpointError, match=r"/m2: params/(.*/)?d/\w+ is truncated or corrupt"):
        load_model(tmp_path / "m2")
    import pbjax.planners as planners

    with pytest.raises(CheckpointError, match="/m2: params/"):
        planners.make("vin", checkpoint=tmp_path / "m2")


def test_resume_after_a_damaged_newest_checkpoint(tmp_path):
    """Train 4 of 6 steps with a checkpoint every step, damage step 4, resume: the run goes on
    from step 3 (the newest intact one), says so, and finishes like an uninterrupted run."""
    occ, s, g = random_maps(0, 10, (8, 8), 0.2)
    ds = from_problems(make_problems(occ, s, g), fields=())  # 6 train maps / batch 2 = 3 steps per epoch
    # random legal moves as labels: the test is about resuming, not learning (labelling would compile more)
    labels = np.asarray(legal_moves(jnp.asarray(occ))) & (np.random.default_rng(0).random((10, 8, 8, 8)) < 0.3)
    ds = Dataset({**ds.arrays, "labels": labels}, ds.meta, ds.movement)
    cfg = TrainConfig(model=config_class("vin")(k=2, channels=4), optim=OptimConfig(learning_rate=1e-2),
                      schedule=ScheduleConfig(batch_size=2, epochs=2, checkpoint_every=1, max_to_keep=3))
    w = tmp_path / "run"
    assert fit(cfg, ds, w, max_steps=4, progress=False, plot=False).step == 4
    assert ckpt.latest_step(w / "checkpoints") == 4
    _truncate_arrays(w / "checkpoints" / "4")
    (w / "checkpoints" / "4" / "meta" / "metadata").write_text("{")
    with pytest.warns(CheckpointWarning, match=r"checkpoint step 4 is damaged .* resumed from step 3"):
        r = fit(cfg, ds, w, progress=False, plot=False)
    assert r.finished and r.step == 6 and [h["step"] for h in r.history] == [3, 6]
    text = (w / "train.log").read_text()
    assert "checkpoint step 4 is damaged" in text and "resumed at step 3" in text
    whole = fit(cfg, ds, tmp_path / "whole", progress=False, plot=False)  # the same run, never interrupted
    for a, b in zip(jax.tree.leaves(r.params), jax.tree.leaves(whole.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_cli_reports_a_checkpoint_error_without_a_traceback(tmp_path, capsys, monkeypatch):
    import argparse

    from pbjax.train import cli

    def broken(*a, **kw):
        raise CheckpointError(tmp_path / "w" / "checkpoints", "no intact checkpoint (step 4: state/d/x is truncated or corrupt)")

    monkeypatch.setattr(importlib.import_module("pbjax.train.fit"), "train_and_evaluate", broken)
    p = argparse.ArgumentParser()
    cli.add_parser(p.add_subparsers())
    assert cli.run(p.parse_args(["train", "vin", "--workdir", str(tmp_path / "w")])) == 1
    err = capsys.readouterr().err
    assert err.startswith("pbjax train: ") and "checkpoints: no intact checkpoint (step 4" in err and "Traceback" not in err

