"""The network registry: each network registers its config class and a builder.

``register_model("vin", build_vin, VINConfig)`` makes ``build(VINConfig(...), key)`` and
``model_config_from_dict({"name": "vin", ...})`` work; the trainer and the learned planners
build every network through here, by its config, with no list of names of their own.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, Callable, Mapping

from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.nets.config import ModelConfig

__all__ = ["register_model", "build", "model_names", "config_class", "model_config_from_dict", "model_field_names",
           "architecture", "ModelInfo"]


@dataclasses.dataclass(frozen=True)
class ModelInfo:
    name: str
    builder: Callable  # builder(config, movement, *, rngs) -> nnx.Module
    config_cls: type


_MODELS: dict[str, ModelInfo] = {}


def register_model(name: str, builder: Callable, config_cls: type) -> None:
    """Registers network ``name``: ``builder(config, movement, *, rngs) -> nnx.Module`` builds
    it from a ``config_cls`` instance (a :class:`pbjax.nets.config.ModelConfig` whose ``name``
    is ``name``) and the movement model, with a concrete connectivity, it plans under."""
    if not (isinstance(config_cls, type) and issubclass(config_cls, ModelConfig)) or config_cls.name != name:
        raise ValueError(f"register_model: config_cls must be a ModelConfig subclass named {name!r}, got {config_cls!r}")
    if name in _MODELS and _MODELS[name].config_cls is not config_cls:
        raise ValueError(f"register_model: network {name!r} is already registered")
    _MODELS[name] = ModelInfo(name, builder, config_cls)


def model_names() -> tuple[str, ...]:
    """Registered network names, in registration order."""
    return tuple(_MODELS)


def config_class(name: str) -> type:
    """The config class of network ``name``; an unknown name is an error naming ``model.name``."""
    if name not in _MODELS:
        close = difflib.get_close_matches(str(name), list(_MODELS), n=2)
        hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
        raise ValueError(f"config field 'model.name': got {name!r}; expected one of {model_names()}{hint}")
    return _MODELS[name].config_cls


def model_field_names() -> tuple[str, ...]:
    """Every field of every registered network's config (the model keys of a flat config)."""
    out: dict[str, None] = {}
    for info in _MODELS.values():
        out.update(dict.fromkeys(info.config_cls.field_names()))
    return tuple(out)


def model_config_from_dict(d: Mapping[str, Any], *, where: str = "config", default_name: str = "vin") -> ModelConfig:
    """A network config from ``{"name": ..., field: value, ...}`` (``name`` defaults to ``default_name``).

    A field that only other networks have is dropped at its default value (one-table configs
    list every network's fields) and is an error naming it otherwise; a field no network has is
    an unknown field.
    """
    d = dict(d)
    name = d.pop("name", default_name)
    cls = config_class(name)
    own = set(cls.field_names())
    unknown = []
    for k in [k for k in d if k not in own]:
        owners = [n for n, info in _MODELS.items() if k in info.config_cls.field_names()]
        if not owners:
            unknown.append(k)
            continue
        default = {f.name: f.default for f in dataclasses.fields(_MODELS[owners[0]].config_cls)}[k]
        v = d.pop(k)
        if v != default and not (isinstance(v, list) and tuple(v) == default):
            models = ", ".join(map(repr, owners))
            raise ValueError(f"config field {cls.qualified(k)!r}: got {v!r}; expected no value for model {name!r} "
                             f"(only model {models} has it)")
    if unknown:
        raise ValueError(f"{where}: unknown config field(s) {sorted(cls.qualified(u) for u in unknown)}; "
                         f"valid fields of model {name!r}: {', '.join(cls.field_names())}")
    return cls(**d)


def architecture(config: ModelConfig, movement: MovementModel = MOVINGAI) -> dict[str, Any]:
    """What fixes a network's parameters: its config's architecture fields (``model.<field>``)
    and the number of moves it scores (``movement.connectivity``)."""
    arch = {f"model.{k}": v for k, v in config.architecture().items()}
    arch["movement.connectivity"] = as_movement(movement).connectivity_for(2)
    return arch


def build(config: ModelConfig | str, key, *, movement: MovementModel | None = None):
    """The network of ``config`` (or of a registered name, at its config's defaults),
    initialised from ``key``, scoring the moves of ``movement`` (2D; default MovingAI).

    A non-``rbg`` key is widened to an ``rbg`` one: its initialisers compile several times
    faster than threefry ones on the CPU (the initialisation's compile dominated tiny runs).
    """
    import jax
    import jax.numpy as jnp
    from flax import nnx

    if isinstance(config, str):
        config = config_class(config)()
    info = _MODELS.get(config.name)
    if info is None or not isinstance(config, info.config_cls):
        raise ValueError(f"config: {config!r} is not the config of a registered network ({', '.join(model_names())})")
    if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key) and str(jax.random.key_impl(key)) != "rbg":
        key = jax.random.wrap_key_data(jnp.tile(jax.random.key_data(key), 2), impl="rbg")
    return info.builder(config, as_movement(movement).resolve(2), rngs=nnx.Rngs(params=key))
