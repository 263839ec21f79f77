"""Flax (nnx) networks for learned planners, their configs, a registry and saved models."""

from pbjax.nets.common import grid_inputs
from pbjax.nets.config import ConfigPart, ModelConfig, init_only
from pbjax.nets.cae import CAE, CAEConfig
from pbjax.nets.gppn import GPPN, GPPNConfig
from pbjax.nets.lstm import CAELSTM, CAELSTMConfig, OnlineLSTM, OnlineLSTMConfig
from pbjax.nets.mpnet import MPNet, MPNetConfig
from pbjax.nets.registry import architecture, build, config_class, model_config_from_dict, model_names, register_model
from pbjax.nets.saved import NetworkConfig, load_network, model_dir, network_config_from_dict, save_network
from pbjax.nets.vin import VIN, VINConfig

__all__ = [
    "VIN",
    "VINConfig",
    "GPPN",
    "GPPNConfig",
    "CAE",
    "CAEConfig",
    "OnlineLSTM",
    "OnlineLSTMConfig",
    "CAELSTM",
    "CAELSTMConfig",
    "MPNet",
    "MPNetConfig",
    "grid_inputs",
    "ConfigPart",
    "ModelConfig",
    "init_only",
    "register_model",
    "build",
    "model_names",
    "config_class",
    "model_config_from_dict",
    "architecture",
    "NetworkConfig",
    "network_config_from_dict",
    "save_network",
    "load_network",
    "model_dir",
]
