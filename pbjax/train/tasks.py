"""Training tasks: what a batch holds and how a model's loss is computed on it.

:func:`pbjax.train.fit` trains every registered network with one loop; the network's config
names its task in the class attribute ``task`` (:class:`pbjax.nets.config.ModelConfig`):

- ``"dense"`` (VIN, GPPN; the default): a map and its goal in, move logits at every cell out,
  scored at every labelled cell (:func:`pbjax.train.fit.loss_and_metrics`);
- ``"sequence"`` (Online LSTM, CAE-LSTM): the per-step features
  (:func:`pbjax.train.label.sequence_features`) along an optimal trajectory in, move logits
  at each step out, scored at each real step (the trajectory mask) against the tied-optimal
  move set there: ``-log P(optimal set)`` over the legal moves, as for the dense task;
- ``"reconstruction"`` (the CAE): a map in, the fixed-size map's logits out, scored by the
  per-cell binary cross-entropy; ``accuracy`` is the fraction of cells on the right side of
  0.5.

A task is an object with ``keys`` (the dataset arrays a batch holds) and
``terms(apply, cfg, params, batch, weight) -> {loss_sum, correct, count}`` (sums over the
batch, ``weight: float[B]`` 0 for padding maps); the loop divides ``loss_sum`` and ``correct``
by ``count``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

__all__ = ["SequenceTask", "ReconstructionTask", "TASKS", "task_of", "batch_keys", "DENSE_KEYS"]

DENSE_KEYS = ("occupancy", "goal", "labels")


class SequenceTask:
    """Masked per-step set loss along padded trajectories (see the module docstring).

    Batch: ``occupancy: bool[B, H, W]``, ``goal: int32[B, 2]``, ``traj_cells: int32[B, L+1, 2]``,
    ``traj_mask: bool[B, L]``, ``step_labels: bool[B, L, K]``.
    """

    keys = ("occupancy", "goal", "traj_cells", "traj_mask", "step_labels")

    def terms(self, apply, cfg, params, batch, weight=None) -> dict:
        from pbjax.grid.legal import legal_moves
        from pbjax.train.fit import loss_and_metrics
        from pbjax.train.label import _gather_cells, sequence_features

        occ, cells = batch["occupancy"], batch["traj_cells"][:, :-1]
        x = sequence_features(occ, cells, batch["goal"], movement=cfg.movement, ray_clip=cfg.model.ray_clip)
        legal = _gather_cells(legal_moves(occ, movement=cfg.movement), cells)
        logits = apply(params, x, occ)
        labels = batch["step_labels"] & batch["traj_mask"][..., None]
        return loss_and_metrics(logits, labels, legal, weight)


class ReconstructionTask:
    """Per-cell binary cross-entropy of the fixed-size map (see the module docstring).

    Batch: ``occupancy: bool[B, H, W]``.
    """

    keys = ("occupancy",)

    def terms(self, apply, cfg, params, batch, weight=None) -> dict:
        from pbjax.nets.cae import fixed_size

        occ = batch["occupancy"]
        logits = apply(params, occ, None)
        target = fixed_size(occ, logits.shape[-1])
        w = jnp.ones(occ.shape[0], jnp.float32) if weight is None else weight
        w = jnp.broadcast_to(w[:, None, None], logits.shape)
        bce = optax.sigmoid_binary_cross_entropy(logits, target)
        hit = (logits > 0) == (target > 0.5)
        return {"loss_sum": jnp.sum(w * bce), "correct": jnp.sum(w * hit), "count": jnp.sum(w)}


TASKS = {"sequence": SequenceTask(), "reconstruction": ReconstructionTask()}


def task_of(model_config):
    """The task object of a network config, or None for the dense task (fit's own code)."""
    name = getattr(type(model_config), "task", "dense")
    if name == "dense":
        return None
    if name not in TASKS:
        raise ValueError(f"model {model_config.name!r}: unknown training task {name!r}; known: dense, {', '.join(TASKS)}")
    return TASKS[name]


def batch_keys(model_config, deep: bool = False) -> tuple:
    """The dataset arrays a training batch of this network holds."""
    task = task_of(model_config)
    if task is not None:
        return task.keys
    return DENSE_KEYS + (("cost_to_go",) if deep else ())
