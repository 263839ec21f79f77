"""The training config: validation with clear errors, TOML/JSON files, nested and one-table forms."""

import json

import pytest

from pbjax.moves import MovementModel
from pbjax.nets import GPPNConfig, VINConfig
from pbjax.train.config import DataConfig, OptimConfig, ScheduleConfig, TrainConfig, load_config, nest_config


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(model="vinn"), "'model.name'.*'vinn'.*one of"),
        (dict(optimizer="adagrad"), "'optim.name'"),
        (dict(k=0), "'model.k'.*>= 1"),
        (dict(kernel=4), "'model.kernel'.*odd"),
        (dict(connectivity=6), "'movement.connectivity'"),
        (dict(learning_rate=0.0), "'optim.learning_rate'"),
        (dict(weight_decay=0.1), "'optim.weight_decay'.*adamw"),
        (dict(split=(0.5, 0.5, 0.5)), "'data.split'"),
        (dict(split=(0.8, 0.0, 0.2)), "'data.split'.*validation"),
        (dict(batch_size=2.5), "'schedule.batch_size'.*type int"),
        (dict(epochs=True), "'schedule.epochs'.*type int"),
        (dict(shape=(64,)), "'data.shape'"),
        (dict(val_metric="f1"), "'schedule.val_metric'"),
        (dict(families=()), "'data.families'"),
        (dict(decay_steps=-1), "'optim.decay_steps'.*>= 0"),
        (dict(init_from=3), "'schedule.init_from'.*type str"),
        (dict(model="gppn", lstm_inputs=0), "'model.lstm_inputs'.*>= 1"),
        (dict(model="gppn", policy_kernel=2), "'model.policy_kernel'.*odd"),
        (dict(model="gppn", forget_bias=float("nan")), "'model.forget_bias'.*finite"),
        (dict(vin_init="zeros"), "'model.vin_init'.*'bellman', 'shift', 'random'"),
        (dict(mask_blocked=True), "'model.mask_blocked'.*model 'gppn'"),
        (dict(model="gppn", kernel=3, legal_reads=True), "'model.legal_reads'.*mask_blocked True"),
        (dict(model="gppn", kernel=5, mask_blocked=True, legal_reads=True), "'model.legal_reads'.*kernel 3"),
        (dict(model="gppn", kernel=3, mask_blocked=True, legal_reads=True, corner_cutting=True),
         "'model.legal_reads'.*corner_cutting False"),
        (dict(deep_every=2), "'model.deep_every'.*model 'gppn'"),
        (dict(model="gppn", k=4, deep_every=4), "'model.deep_every'.*1..k-1 \\(k=4\\)"),
        (dict(model="gppn", deep_every=-1), "'model.deep_every'"),
        (dict(model="gppn", deep_every=2, deep_speed=0.0), "'model.deep_speed'.*> 0"),
        (dict(value_head=True), "'model.value_head'.*model 'gppn'"),
        (dict(model="gppn", value_head=True, policy_kernel=3), "'model.value_head'.*policy_kernel 1"),
        (dict(model="gppn", value_head=1), "'model.value_head'.*type bool"),
        (dict(max_steps_factor=0.0), "'max_steps_factor'.*> 0"),
    ],
)
def test_bad_values_name_the_field(kw, match):
    """Through the one-table form (every old config file) and, the same config nested, through
    the parts: either way the error names the field."""
    with pytest.raises(ValueError, match=match):
        TrainConfig.from_dict(kw)
    with pytest.raises(ValueError, match=match):
        TrainConfig.from_dict(nest_config(kw))


def test_bad_values_of_the_parts_themselves():
    with pytest.raises(ValueError, match="'model.k'.*>= 1"):
        GPPNConfig(k=0)
    with pytest.raises(ValueError, match="'optim.name'.*adagrad"):
        OptimConfig(name="adagrad")
    with pytest.raises(ValueError, match="'data.split'"):
        DataConfig(split=(0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="'schedule.epochs'.*>= 1"):
        ScheduleConfig(epochs=0)
    with pytest.raises(ValueError, match="'model.legal_reads'.*corner_cutting False"):
        TrainConfig(model=GPPNConfig(mask_blocked=True, legal_reads=True), movement=MovementModel(corner_cutting=True))
    with pytest.raises(ValueError, match="'movement.connectivity'.*4 or 8"):
        TrainConfig(movement=MovementModel(26))
    with pytest.raises(ValueError, match="'movement'.*corner_cutting"):
        TrainConfig(movement={"corner_cutting": "no"})


def test_one_table_form_equals_the_nested_one():
    """Every key of an old flat config lands in its part; the movement model is held with a
    concrete connectivity, so the default and an explicit 8 are one config."""
    flat = TrainConfig.from_dict(dict(model="gppn", k=12, kernel=5, optimizer="sgd", learning_rate=0.5, shape=[28, 28],
                                      epochs=3, connectivity=8, corner_cutting=True, unit_cost=True, max_steps_factor=4.0))
    nested = TrainConfig(model=GPPNConfig(k=12, kernel=5), optim=OptimConfig(name="sgd", learning_rate=0.5),
                         data=DataConfig(shape=(28, 28)), schedule=ScheduleConfig(epochs=3),
                         movement=MovementModel(corner_cutting=True, unit_cost=True), max_steps_factor=4.0)
    assert flat == nested and TrainConfig.from_dict(nested.to_dict()) == nested
    assert nested.movement.connectivity == 8 and TrainConfig() == TrainConfig(movement=MovementModel(8))
    # a flat file lists every network's fields: another network's at its default is dropped
    every = {**VINConfig().to_dict(), **GPPNConfig().to_dict(), "model": "vin"}
    del every["name"]
    assert TrainConfig.from_dict(every).model == VINConfig()
    # dotted keys, and a later entry wins
    assert TrainConfig.from_dict([("model", {"name": "gppn", "k": 3}), ("model.k", 5), ("epochs", 2)]) == TrainConfig(
        model=GPPNConfig(k=5), schedule=ScheduleConfig(epochs=2))


def test_replace_changes_parts_by_their_fields():
    c = TrainConfig(model=GPPNConfig(k=12, kernel=5))
    d = c.replace(model=dict(k=3), schedule=dict(epochs=2), movement=dict(unit_cost=True))
    assert d.model == GPPNConfig(k=3, kernel=5) and d.schedule.epochs == 2 and d.movement == MovementModel(8, unit_cost=True)
    assert c.replace(model=dict(name="vin")).model == VINConfig()  # another network: its defaults
    with pytest.raises(ValueError, match="'model.k'"):
        c.replace(model=dict(k=0))


def test_architecture_leaves_out_the_init_only_fields():
    from pbjax.nets import architecture

    a = architecture(GPPNConfig(k=4, forget_bias=0.0, goal_step=True, deep_every=2), MovementModel())
    assert a == architecture(GPPNConfig(), MovementModel(8, corner_cutting=True, unit_cost=True))
    assert a["model.channels"] == 150 and a["movement.connectivity"] == 8 and "model.k" not in a
    assert architecture(VINConfig(), MovementModel(4)) != architecture(VINConfig(), MovementModel(8))


def test_cosine_decay_over_the_whole_run():
    c = TrainConfig(data=DataConfig(n_maps=1000, families=("a", "b", "c")), schedule=ScheduleConfig(batch_size=16, epochs=50))
    assert c.with_cosine_decay().optim.decay_steps == 5600  # 0.6 * 3000 = 1800 train maps, 112 steps per epoch
    assert c.with_cosine_decay(101).optim.decay_steps == 3 * 50  # round(60.6) = 61 maps, 3 full batches
    assert c.with_cosine_decay().replace(optim=dict(decay_steps=0)) == c


def test_frozen_and_replace():
    c = TrainConfig()
    with pytest.raises(Exception):
        c.model = VINConfig(k=3)
    with pytest.raises(Exception):
        c.model.k = 3
    assert c.replace(model=dict(k=3)).model.k == 3
    with pytest.raises(ValueError, match="'model.k'"):
        c.replace(model=dict(k=-1))


def test_files_round_trip_and_errors(tmp_path):
    t = tmp_path / "c.toml"
    t.write_text('model = "gppn"\nk = 12\nshape = [28, 28]\nlearning_rate = 0.003\n')
    c = load_config(t, epochs=3)
    assert (c.model.name, c.model.k, c.data.shape, c.schedule.epochs) == ("gppn", 12, (28, 28), 3)
    j = tmp_path / "c.json"
    j.write_text(json.dumps(c.to_dict()))
    assert load_config(j) == c
    n = tmp_path / "n.toml"  # the nested form, one table per part; overrides as dotted keys
    n.write_text('[model]\nname = "gppn"\nk = 12\n[data]\nshape = [28, 28]\n[optim]\nlearning_rate = 0.003\n'
                 '[movement]\ncorner_cutting = true\n')
    assert load_config(n, **{"schedule.epochs": 3}) == c.replace(movement=dict(corner_cutting=True))
    (tmp_path / "m.toml").write_text('[model]\nname = "gppn"\nchanels = 3\n')
    with pytest.raises(ValueError, match=r"m.toml.*unknown config field\(s\) \['model.chanels'\]"):
        load_config(tmp_path / "m.toml")
    (tmp_path / "u.json").write_text('{"model": "vin", "channel": 3}')
    with pytest.raises(ValueError, match=r"u.json.*unknown config field\(s\) \['channel'\]"):
        load_config(tmp_path / "u.json")
    (tmp_path / "b.toml").write_text("model = \n")
    with pytest.raises(ValueError, match="b.toml: cannot parse"):
        load_config(tmp_path / "b.toml")
    (tmp_path / "v.toml").write_text('k = "ten"\n')
    with pytest.raises(ValueError, match="v.toml.*'model.k'"):
        load_config(tmp_path / "v.toml")
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        load_config(tmp_path / "nope.toml")
