"""The training config: validation with clear errors, TOML/JSON files."""

import json

import pytest

from pbjax.train.config import TrainConfig, load_config


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(model="vinn"), "'model'.*'vinn'.*one of"),
        (dict(optimizer="adagrad"), "'optimizer'"),
        (dict(k=0), "'k'.*>= 1"),
        (dict(kernel=4), "'kernel'.*odd"),
        (dict(connectivity=6), "'connectivity'"),
        (dict(learning_rate=0.0), "'learning_rate'"),
        (dict(weight_decay=0.1), "'weight_decay'.*adamw"),
        (dict(split=(0.5, 0.5, 0.5)), "'split'"),
        (dict(split=(0.8, 0.0, 0.2)), "'split'.*validation"),
        (dict(batch_size=2.5), "'batch_size'.*type int"),
        (dict(epochs=True), "'epochs'.*type int"),
        (dict(shape=(64,)), "'shape'"),
        (dict(val_metric="f1"), "'val_metric'"),
        (dict(families=()), "'families'"),
        (dict(decay_steps=-1), "'decay_steps'.*>= 0"),
        (dict(init_from=3), "'init_from'.*type str"),
        (dict(lstm_inputs=0), "'lstm_inputs'.*>= 1"),
        (dict(policy_kernel=2), "'policy_kernel'.*odd"),
        (dict(forget_bias=float("nan")), "'forget_bias'.*finite"),
        (dict(vin_init="zeros"), "'vin_init'.*'bellman', 'shift', 'random'"),
        (dict(mask_blocked=True), "'mask_blocked'.*model 'gppn'"),
        (dict(model="gppn", kernel=3, legal_reads=True), "'legal_reads'.*mask_blocked True"),
        (dict(model="gppn", kernel=5, mask_blocked=True, legal_reads=True), "'legal_reads'.*kernel 3"),
        (dict(model="gppn", kernel=3, mask_blocked=True, legal_reads=True, corner_cutting=True), "'legal_reads'.*corner_cutting False"),
        (dict(deep_every=2), "'deep_every'.*model 'gppn'"),
        (dict(model="gppn", k=4, deep_every=4), "'deep_every'.*1..k-1 \\(k=4\\)"),
        (dict(model="gppn", deep_every=-1), "'deep_every'"),
        (dict(model="gppn", deep_every=2, deep_speed=0.0), "'deep_speed'.*> 0"),
        (dict(value_head=True), "'value_head'.*model 'gppn'"),
        (dict(model="gppn", value_head=True, policy_kernel=3), "'value_head'.*policy_kernel 1"),
        (dict(model="gppn", value_head=1), "'value_head'.*type bool"),
    ],
)
def test_bad_values_name_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**kw)


def test_cosine_decay_over_the_whole_run():
    c = TrainConfig(n_maps=1000, families=("a", "b", "c"), batch_size=16, epochs=50)
    assert c.with_cosine_decay().decay_steps == 5600  # 0.6 * 3000 = 1800 train maps, 112 steps per epoch
    assert c.with_cosine_decay(101).decay_steps == 3 * 50  # round(60.6) = 61 maps, 3 full batches
    assert c.with_cosine_decay().replace(decay_steps=0) == c


def test_frozen_and_replace():
    c = TrainConfig()
    with pytest.raises(Exception):
        c.k = 3
    assert c.replace(k=3).k == 3
    with pytest.raises(ValueError, match="'k'"):
        c.replace(k=-1)


def test_files_round_trip_and_errors(tmp_path):
    t = tmp_path / "c.toml"
    t.write_text('model = "gppn"\nk = 12\nshape = [28, 28]\nlearning_rate = 0.003\n')
    c = load_config(t, epochs=3)
    assert (c.model, c.k, c.shape, c.epochs) == ("gppn", 12, (28, 28), 3)
    j = tmp_path / "c.json"
    j.write_text(json.dumps(c.to_dict()))
    assert load_config(j) == c
    (tmp_path / "u.json").write_text('{"model": "vin", "channel": 3}')
    with pytest.raises(ValueError, match=r"u.json.*unknown config field\(s\) \['channel'\]"):
        load_config(tmp_path / "u.json")
    (tmp_path / "b.toml").write_text("model = \n")
    with pytest.raises(ValueError, match="b.toml: cannot parse"):
        load_config(tmp_path / "b.toml")
    (tmp_path / "v.toml").write_text('k = "ten"\n')
    with pytest.raises(ValueError, match="v.toml.*'k'"):
        load_config(tmp_path / "v.toml")
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        load_config(tmp_path / "nope.toml")
