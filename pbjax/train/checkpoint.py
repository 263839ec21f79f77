"""Orbax checkpoints of training state and of finished models.

- :func:`save_state` / :func:`restore_state`: the full training state (parameters, optimiser
  state, best parameters, step) plus JSON metadata (config, history, counters), so that an
  interrupted run resumes exactly.
- :func:`save_model` / :func:`load_model`: one model's parameters and training config, the
  form the learned planners load (also the form of shipped weights), written and read by
  :mod:`pbjax.nets.saved`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp
from flax import nnx

from pbjax.nets import architecture, build, load_network, model_dir, save_network
from pbjax.train.config import TrainConfig

__all__ = ["checkpoint_manager", "latest_step", "save_state", "restore_state", "save_model", "load_model", "build_model",
           "load_init_params", "model_dir"]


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
    """The untrained network that ``cfg`` describes (its model under its movement model),
    initialised from ``key`` (:func:`pbjax.nets.build`)."""
    return build(cfg.model, key, movement=cfg.movement)


def save_model(path, params: Any, cfg: TrainConfig, *, extra: dict | None = None) -> Path:
    """Writes a model (pure-dict ``params`` + config + optional ``extra`` JSON) to ``path``."""
    return save_network(path, params, cfg.to_dict(), extra=extra)


def load_model(path) -> tuple[nnx.Module, TrainConfig, dict]:
    """Loads a model saved by :func:`save_model` (its config nested or in the one-table form).

    Returns:
      ``(model, config, extra)``: the network with its trained parameters, its config and the
      extra JSON entries (e.g. test results).

    Raises:
      FileNotFoundError: when ``path`` holds no saved model.
    """
    model, _, blob = load_network(path)
    cfg = TrainConfig.from_dict(blob.pop("config"), source=str(Path(path).resolve() / "config.json"))
    return model, cfg, blob


def load_init_params(path, cfg: TrainConfig) -> dict:
    """The pure-dict parameters of the saved model at ``path`` (or ``path/best``) for a run of ``cfg``.

    Raises:
      FileNotFoundError: when ``path`` holds no saved model.
      ValueError: when its architecture (:func:`pbjax.nets.architecture`) differs from
        ``cfg``'s (naming the fields).
    """
    path = model_dir(path)
    model, saved, _ = load_network(path)
    there, here = architecture(saved.model, saved.movement), architecture(cfg.model, cfg.movement)
    fields = dict.fromkeys([*there, *here])
    diff = [f"{f}: {there.get(f)!r} there, {here.get(f)!r} here" for f in fields if there.get(f) != here.get(f)]
    if diff:
        raise ValueError(f"config field 'schedule.init_from': {str(path)!r} has another architecture ({'; '.join(diff)})")
    return nnx.to_pure_dict(nnx.state(model, nnx.Param))
