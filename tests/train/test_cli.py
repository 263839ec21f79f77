"""``pbjax train``: argument parsing and clear errors for bad configs (no training here)."""

import argparse
import importlib

import jax

from pbjax.train import cli


def _parse(argv):
    p = argparse.ArgumentParser()
    cli.add_parser(p.add_subparsers())
    return p.parse_args(argv)


def test_parses_overrides():
    a = _parse(["train", "gppn", "--set", "k=12", "--set", "shape=[28,28]", "--set", "optimizer=sgd", "--max-steps", "5"])
    assert a.model == "gppn" and dict(a.sets) == {"k": 12, "shape": [28, 28], "optimizer": "sgd"} and a.max_steps == 5
    assert a.func is cli.run


def test_bad_config_is_a_clear_error(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text("kernel = 4\n")
    assert cli.run(_parse(["train", "vin", "--config", str(f), "--workdir", str(tmp_path / "w")])) == 2
    err = capsys.readouterr().err
    assert "c.toml" in err and "'model.kernel'" in err and "odd" in err
    assert cli.run(_parse(["train", "vin", "--set", "epochs=0", "--workdir", str(tmp_path / "w")])) == 2
    assert "'schedule.epochs'" in capsys.readouterr().err
    assert not (tmp_path / "w").exists()


def test_out_of_memory_names_the_fields_that_set_it(tmp_path, capsys, monkeypatch):
    def oom(*a, **kw):  # what XLA raises when the default (paper-size) GPPN does not fit
        raise jax.errors.JaxRuntimeError("RESOURCE_EXHAUSTED: Out of memory allocating 49041244752 bytes.\nmore")

    monkeypatch.setattr(importlib.import_module("pbjax.train.fit"), "train_and_evaluate", oom)  # the module, not pbjax.train.fit()
    assert cli.run(_parse(["train", "gppn", "--workdir", str(tmp_path / "w")])) == 1
    err = capsys.readouterr().err
    assert "out of memory for gppn with batch_size=32, channels=150, k=40, shape=[64, 64]" in err
    assert "Out of memory allocating 49041244752 bytes." in err and "more" not in err and "--set schedule.batch_size=" in err


def test_max_steps_must_be_a_positive_integer(tmp_path, capsys):
    import pytest

    for bad in ("-1", "0", "2.5", "x"):
        with pytest.raises(SystemExit) as e:
            _parse(["train", "vin", "--max-steps", bad, "--workdir", str(tmp_path / "w")])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert "argument --max-steps: expected an integer >= 1" in err and bad in err
    assert _parse(["train", "vin", "--max-steps", "1"]).max_steps == 1
    assert not (tmp_path / "w").exists()


def test_a_run_stopped_before_any_epoch_names_no_missing_model(tmp_path, capsys, monkeypatch):
    def one_step(cfg, workdir, **kw):  # what train_and_evaluate returns after one step of a longer first epoch
        return {"steps": 1, "train_seconds": 0.1, "data_seconds": 0.1, "best_epoch": None, "test": {}, "rollout": {}}

    monkeypatch.setattr(importlib.import_module("pbjax.train.fit"), "train_and_evaluate", one_step)
    assert cli.run(_parse(["train", "vin", "--max-steps", "1", "--workdir", str(tmp_path / "w")])) == 0
    out = capsys.readouterr().out
    assert "no model saved yet: stopped at step 1" in out and "model: " not in out


def test_untrainable_settings_are_exit_2_naming_the_field(tmp_path, capsys):
    """Checked before any data is made: nothing is written to the workdir."""
    w = str(tmp_path / "w")
    cases = [
        (["cae_lstm"], ["'schedule.init_from'", "freeze_encoder", "pbjax train cae"]),  # a frozen encoder nothing trained
        (["cae_lstm", "--set", "schedule.init_from=" + str(tmp_path / "none")], ["'schedule.init_from'", "no saved model"]),
        (["mpnet", "--set", "schedule.dagger_epochs=[1]"], ["'schedule.dagger_epochs'", "sequence models only", "'mpnet'"]),
        (["online_lstm", "--set", "model.hidden=0"], ["'model.hidden'"]),
        (["online_lstm", "--set", "data.n_maps=50"], ["'schedule.batch_size'", "32 exceeds the 30 training maps"]),
    ]
    for argv, words in cases:
        assert cli.run(_parse(["train", *argv, "--workdir", w])) == 2, argv
        err = capsys.readouterr().err
        assert all(wd in err for wd in words), (argv, err)
    assert not (tmp_path / "w").exists()


def test_cae_lstm_from_a_cae_of_another_size_names_the_fields(tmp_path, capsys):
    from pbjax.train import TrainConfig, build_model, save_model
    from flax import nnx

    cae = TrainConfig(model={"name": "cae", "size": 16, "channels": [4, 4], "latent": 4})
    params = jax.jit(lambda k: nnx.to_pure_dict(nnx.state(build_model(cae, k), nnx.Param)))(jax.random.key(0))  # one compile
    save_model(tmp_path / "cae", params, cae)
    argv = ["train", "cae_lstm", "--set", f"schedule.init_from={tmp_path / 'cae'}", "--workdir", str(tmp_path / "w")]
    assert cli.run(_parse(argv)) == 2
    err = capsys.readouterr().err
    assert "'schedule.init_from'" in err and "size=16" in err and "model.cae_size, model.cae_channels, model.cae_latent" in err
    assert not (tmp_path / "w").exists()
