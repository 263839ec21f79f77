"""Orbax checkpoints of training state and of finished models.

- :func:`save_state` / :func:`restore_state`: the full training state (parameters, optimiser
  state, best parameters, step) plus JSON metadata (config, history, counters), so that an
  interrupted run resumes exactly. Resuming takes the newest intact checkpoint: a damaged
  newer one (a truncated array file, broken JSON) is moved aside with a warning.
- :func:`save_model` / :func:`load_model`: one model's parameters and training config, the
  form the learned planners load (also the form of shipped weights), written and read by
  :mod:`pbjax.nets.saved`.

A folder that cannot be read raises :class:`CheckpointError` (a ``ValueError``) naming the
folder, the step and the damaged file.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp
from flax import nnx

from pbjax.checkpoint_errors import CheckpointError, describe, is_mismatch, quiet_orbax
from pbjax.nets import architecture, build, load_network, model_dir, save_network
from pbjax.train.config import TrainConfig

__all__ = ["CheckpointError", "CheckpointWarning", "checkpoint_manager", "latest_step", "save_state", "restore_state",
           "save_model", "load_model", "build_model", "load_init_params", "model_dir"]

log = logging.getLogger("pbjax.train")


class CheckpointWarning(UserWarning):
    """A damaged training checkpoint was skipped (moved aside) and an older one resumed."""


def checkpoint_manager(directory, *, max_to_keep: int = 2) -> ocp.CheckpointManager:
    """An orbax manager for ``directory`` (created if missing)."""
    directory = Path(directory).resolve()
    return ocp.CheckpointManager(directory, options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True))


def latest_step(directory) -> int | None:
    """The newest saved step under ``directory``, or None when there is none (intact or not:
    :func:`restore_state` checks)."""
    directory = Path(directory).resolve()
    if not directory.is_dir():
        return None
    with ocp.CheckpointManager(directory) as m:
        return m.latest_step()


def save_state(manager: ocp.CheckpointManager, step: int, state: dict, meta: dict) -> None:
    """Saves the pytree ``state`` and the JSON-serialisable ``meta`` as checkpoint ``step``."""
    manager.save(int(step), args=ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta)), force=True)
    manager.wait_until_finished()


def _restore_one(manager: ocp.CheckpointManager, abstract, step: int) -> tuple[dict, dict]:
    """Checkpoint ``step`` or CheckpointError; a tree of other shapes is a CheckpointError
    with ``mismatch = True``."""
    folder = Path(manager.directory) / str(step)
    try:
        with quiet_orbax():
            out = manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract),
                                                                 meta=ocp.args.JsonRestore()))
    except Exception as e:  # orbax / TensorStore / json raise many types for a damaged folder
        if is_mismatch(e):
            err = CheckpointError(manager.directory, f"holds a training state of other shapes than this run's "
                                  f"({str(e).splitlines()[0][:200]}); was it made with a different config? Use a new "
                                  f"workdir or resume=False (pbjax train --no-resume)", step)
            err.mismatch = True
            raise err from None
        raise CheckpointError(manager.directory, describe(e, folder), step) from None
    if not isinstance(out.meta, dict):
        raise CheckpointError(manager.directory, f"meta/metadata holds {type(out.meta).__name__}, not a JSON object", step)
    # orbax gives committed arrays, for which jitted functions compile again (a fresh state is
    # uncommitted): through the host once, a resumed run reuses the steps it compiled
    return jax.tree.map(jnp.asarray, jax.device_get(out.state)), out.meta


def _set_aside(directory: Path, step: int) -> Path:
    """Moves ``directory/step`` to ``directory.corrupt/step`` (a free name) and returns it."""
    dest_dir = directory.parent / f"{directory.name}.corrupt"
    dest_dir.mkdir(parents=True, exist_ok=True)
    dest, k = dest_dir / str(step), 1
    while dest.exists():
        dest, k = dest_dir / f"{step}-{k}", k + 1
    (directory / str(step)).rename(dest)
    return dest


def restore_state(manager: ocp.CheckpointManager, like: dict, step: int | None = None) -> tuple[dict, dict, int]:
    """Restores ``(state, meta, step)``; ``like`` gives the pytree structure, shapes and dtypes.

    With ``step`` None, the newest intact checkpoint: each newer one that cannot be read
    (truncated or overwritten array files, broken JSON metadata) is moved from
    ``DIR/<step>`` to ``DIR.corrupt/<step>`` (so later saves of that step succeed) with a
    :class:`CheckpointWarning` (also logged to the ``pbjax.train`` logger) naming the step,
    the damaged file and the step resumed instead. Nothing is moved when no checkpoint is
    intact.

    Raises:
      FileNotFoundError: when the manager's directory holds no checkpoint.
      CheckpointError: checkpoint ``step`` (given) cannot be read; no checkpoint is intact;
        or the newest one holds a tree of other shapes than ``like`` (another model).
    """
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
    directory = Path(manager.directory)
    if step is not None:
        state, meta = _restore_one(manager, abstract, int(step))
        return state, meta, int(step)
    steps = sorted(manager.all_steps(), reverse=True)
    if not steps:
        raise FileNotFoundError(f"no checkpoint in {str(directory)!r}")
    skipped = []
    for s in steps:
        try:
            state, meta = _restore_one(manager, abstract, s)
        except CheckpointError as e:
            if getattr(e, "mismatch", False):
                raise
            skipped.append((s, e.reason))
            continue
        for bad, reason in skipped:
            moved = _set_aside(directory, bad)
            msg = f"{directory}: checkpoint step {bad} is damaged ({reason}); moved it to {moved} and resumed from step {s}"
            log.warning(msg)
            warnings.warn(msg, CheckpointWarning, stacklevel=2)
        if skipped:
            manager.reload()
        return state, meta, s
    lines = "; ".join(f"step {s}: {reason}" for s, reason in skipped)
    raise CheckpointError(directory, f"no intact checkpoint ({lines}); delete the folder or use resume=False "
                          f"(pbjax train --no-resume) to start over")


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
