"""Orbax checkpoints of training state and of finished models.

- :func:`save_state` / :func:`restore_state`: the full training state (parameters, optimiser
  state, best parameters, step) plus JSON metadata (config, history, counters), so that an
  interrupted run resumes exactly.
- :func:`save_model` / :func:`load_model`: one model's parameters and config, the form the
  learned planners load (also the form of shipped weights).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp
from flax import nnx

from pbjax.train.config import TrainConfig

__all__ = ["checkpoint_manager", "latest_step", "save_state", "restore_state", "save_model", "load_model", "build_model",
           "load_init_params", "model_dir", "ARCH_FIELDS"]

# config fields that fix the parameter shapes (k and the map shape do not)
ARCH_FIELDS = ("model", "channels", "q_channels", "kernel", "lstm_inputs", "policy_kernel", "goal_every_step", "value_head", "mask_blocked",
               "connectivity")


def checkpoint_manager(directory, *, max_to_keep: int = 2) -> ocp.CheckpointManager:
    """An orbax manager for ``directory`` (created if missing)."""
    directory = Path(directory).resolve()
    return ocp.CheckpointManager(directory, options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True))


def latest_step(directory) -> int | None:
    """The newest saved step under ``directory``, or None when there is none."""
    directory = Path(directory).resolve()
    if not directory.is_dir():
        return None
    with ocp.CheckpointManager(directory) as m:
        return m.latest_step()


def save_state(manager: ocp.CheckpointManager, step: int, state: dict, meta: dict) -> None:
    """Saves the pytree ``state`` and the JSON-serialisable ``meta`` as checkpoint ``step``."""
    manager.save(int(step), args=ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta)), force=True)
    manager.wait_until_finished()


def restore_state(manager: ocp.CheckpointManager, like: dict, step: int | None = None) -> tuple[dict, dict, int]:
    """Restores ``(state, meta, step)``; ``like`` gives the pytree structure, shapes and dtypes.

    Raises:
      FileNotFoundError: when the manager's directory holds no checkpoint.
    """
    step = manager.latest_step() if step is None else int(step)
    if step is None:
        raise FileNotFoundError(f"no checkpoint in {str(manager.directory)!r}")
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
    out = manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()))
    return out.state, out.meta, step


def build_model(cfg: TrainConfig, key: jax.Array) -> nnx.Module:
    """The untrained network that ``cfg`` describes, initialised from ``key``.

    The initialisers draw from an ``rbg`` key derived from ``key``: the same parameters for the
    same key on one backend, and random-bit kernels that compile several times faster than
    threefry ones on the CPU (initialisation compile time dominated tiny training runs).
    """
    from pbjax.nets import GPPN, VIN

    if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key) and str(jax.random.key_impl(key)) != "rbg":
        key = jax.random.wrap_key_data(jnp.tile(jax.random.key_data(key), 2), impl="rbg")
    rngs = nnx.Rngs(params=key)
    if cfg.model == "vin":
        return VIN(k=cfg.k, h_channels=cfg.channels, q_channels=cfg.q_channels, kernel=cfg.kernel, connectivity=cfg.connectivity,
                   init=cfg.vin_init, goal_step=cfg.goal_step, rngs=rngs)
    if cfg.model == "gppn":
        return GPPN(k=cfg.k, hidden=cfg.channels, kernel=cfg.kernel, connectivity=cfg.connectivity, inputs=cfg.lstm_inputs,
                    policy_kernel=cfg.policy_kernel, forget_bias=cfg.forget_bias, goal_every_step=cfg.goal_every_step,
                    value_head=cfg.value_head, mask_blocked=cfg.mask_blocked, goal_step=cfg.goal_step,
                    legal_reads=cfg.legal_reads, unit_cost=cfg.unit_cost, rngs=rngs)
    raise ValueError(f"model: unknown model {cfg.model!r}")


def save_model(path, params: Any, cfg: TrainConfig, *, extra: dict | None = None) -> Path:
    """Writes a model (pure-dict ``params`` + config + optional ``extra`` JSON) to ``path``."""
    path = Path(path).resolve()
    path.mkdir(parents=True, exist_ok=True)
    with ocp.StandardCheckpointer() as c:
        c.save(path / "params", params, force=True)
    (path / "config.json").write_text(json.dumps({"config": cfg.to_dict(), **(extra or {})}, indent=1))
    return path


def load_model(path) -> tuple[nnx.Module, TrainConfig, dict]:
    """Loads a model saved by :func:`save_model`.

    Returns:
      ``(model, config, extra)``: the network with its trained parameters, its config and the
      extra JSON entries (e.g. test results).

    Raises:
      FileNotFoundError: when ``path`` holds no saved model.
    """
    path = Path(path).resolve()
    if not (path / "config.json").is_file() or not (path / "params").is_dir():
        raise FileNotFoundError(f"{str(path)!r} holds no saved model (expected config.json and params/)")
    blob = json.loads((path / "config.json").read_text())
    cfg = TrainConfig.from_dict(blob.pop("config"), source=str(path / "config.json"))
    model = nnx.eval_shape(lambda: build_model(cfg, jax.random.key(0)))  # shapes only, no compile
    state = nnx.state(model, nnx.Param)
    like = nnx.to_pure_dict(state)
    with ocp.StandardCheckpointer() as c:
        params = c.restore(path / "params", jax.tree.map(ocp.utils.to_shape_dtype_struct, like))
    nnx.replace_by_pure_dict(state, params)
    nnx.update(model, state)
    return model, cfg, blob


def model_dir(path) -> Path:
    """``path`` itself, or ``path/best`` when ``path`` is a training workdir (see :func:`pbjax.train.fit`)."""
    path = Path(path)
    return path / "best" if (path / "best" / "config.json").is_file() else path


def load_init_params(path, cfg: TrainConfig) -> dict:
    """The pure-dict parameters of the saved model at ``path`` (or ``path/best``) for a run of ``cfg``.

    Raises:
      FileNotFoundError: when ``path`` holds no saved model.
      ValueError: when its architecture differs from ``cfg``'s (naming the fields).
    """
    path = model_dir(path)
    model, saved, _ = load_model(path)
    diff = [f"{f}: {getattr(saved, f)!r} there, {getattr(cfg, f)!r} here" for f in ARCH_FIELDS if getattr(saved, f) != getattr(cfg, f)]
    if diff:
        raise ValueError(f"config field 'init_from': {str(path)!r} has another architecture ({'; '.join(diff)})")
    return nnx.to_pure_dict(nnx.state(model, nnx.Param))
