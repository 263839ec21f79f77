"""The network registry and saved networks, without the training package."""

import dataclasses
import json
import sys
from typing import ClassVar

import jax
import numpy as np
import pytest
from flax import nnx

from pbjax.moves import MovementModel
from pbjax.nets import (
    GPPN,
    VIN,
    GPPNConfig,
    ModelConfig,
    NetworkConfig,
    VINConfig,
    build,
    config_class,
    load_network,
    model_config_from_dict,
    model_names,
    network_config_from_dict,
    register_model,
    save_network,
)


def test_every_registered_network_builds_from_its_config():
    assert {"vin", "gppn"} <= set(model_names())
    for name in model_names():
        cls = config_class(name)
        assert issubclass(cls, ModelConfig) and cls.name == name
    vin = build(VINConfig(k=2, channels=4), jax.random.key(0), movement=MovementModel(4))
    assert isinstance(vin, VIN) and vin.n_actions == 4
    gppn = build("gppn", jax.random.key(0))  # a name: that network's defaults
    assert isinstance(gppn, GPPN) and gppn.k == GPPNConfig().k and gppn.n_actions == 8
    with pytest.raises(ValueError, match="'model.name'.*'vinn'.*did you mean 'vin'"):
        config_class("vinn")


def test_model_config_from_dict_drops_other_networks_fields_at_their_defaults_only():
    assert model_config_from_dict({"name": "gppn", "k": 3, "q_channels": 10, "vin_init": "bellman"}) == GPPNConfig(k=3)
    with pytest.raises(ValueError, match="'model.q_channels'.*only model 'vin' has it"):
        model_config_from_dict({"name": "gppn", "q_channels": 20})
    with pytest.raises(ValueError, match=r"unknown config field\(s\) \['model.chanels'\]"):
        model_config_from_dict({"name": "vin", "chanels": 3})


def test_network_config_reads_nested_and_one_table_configs():
    nested = {"model": {"name": "gppn", "k": 5, "kernel": 3}, "movement": {"corner_cutting": True}, "max_steps_factor": 4}
    flat = {"model": "gppn", "k": 5, "kernel": 3, "q_channels": 10, "corner_cutting": True, "optimizer": "adam",
            "epochs": 3, "max_steps_factor": 4}
    want = NetworkConfig(GPPNConfig(k=5, kernel=3), MovementModel(8, corner_cutting=True), 4)
    assert network_config_from_dict(nested) == network_config_from_dict(flat) == want
    assert want.movement.connectivity == 8  # held concrete
    with pytest.raises(ValueError, match="max_steps_factor"):
        NetworkConfig(VINConfig(), max_steps_factor=0)


def test_saved_network_round_trip_needs_no_training_package(tmp_path):
    cfg = GPPNConfig(k=2, channels=4, kernel=3, value_head=True)
    mm = MovementModel(unit_cost=True)
    net = build(cfg, jax.random.key(1), movement=mm)
    params = jax.tree.map(lambda x: x + 0.5, nnx.to_pure_dict(nnx.state(net, nnx.Param)))
    config = {"model": cfg.to_dict(), "movement": mm.to_dict(), "optim": {"name": "adam"}}
    save_network(tmp_path / "m", params, config, extra={"note": 1})
    model, got, blob = load_network(tmp_path / "m")
    assert got == NetworkConfig(cfg, mm) and blob == {"config": json.loads(json.dumps(config)), "note": 1}
    np.testing.assert_array_equal(np.asarray(model.b_gates[...]), np.asarray(params["b_gates"]))
    with pytest.raises(FileNotFoundError, match="no saved model"):
        load_network(tmp_path / "nothing")


def test_a_new_network_is_one_registration(monkeypatch):
    @dataclasses.dataclass(frozen=True)
    class TinyConfig(ModelConfig):
        name: ClassVar[str] = "tiny_test_net"
        width: int = 3

    made = []

    def builder(cfg, movement, *, rngs):
        made.append((cfg.width, movement))
        return nnx.Linear(cfg.width, len(movement.moves(2)), rngs=rngs)

    from pbjax.nets import registry

    monkeypatch.setattr(registry, "_MODELS", dict(registry._MODELS))
    register_model("tiny_test_net", builder, TinyConfig)
    assert "tiny_test_net" in model_names()
    m = build(model_config_from_dict({"name": "tiny_test_net", "width": 5}), jax.random.key(0), movement=MovementModel(4))
    assert made == [(5, MovementModel(4))] and m.kernel.shape == (5, 4)
    with pytest.raises(ValueError, match="ModelConfig subclass named 'other'"):
        register_model("other", builder, TinyConfig)


def test_planners_load_and_run_shipped_networks_without_the_training_package():
    import subprocess

    code = ("import sys, jax, pbjax.planners as P; from pbjax.maps import generate; "
            "P.make('vin').plan(jax.random.key(0), generate('block', jax.random.key(1), 2, shape=(16, 16))); "
            "bad = [m for m in sys.modules if m.startswith('pbjax.train')]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=600)
