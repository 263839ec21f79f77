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
  0.5;
- ``"waypoints"`` (MPNet): the map's obstacle point cloud (a fresh sample every step), a point
  ``x`` of an optimal waypoint sequence and a later point ``g`` in, the next point out, scored
  by the squared error in units of the model's ``scale`` (dropout on while training);
  ``accuracy`` is the fraction of proposals within one cell of the target.

A task is an object with ``keys`` (the dataset arrays a batch holds) and
``terms(apply, cfg, params, batch, weight, train) -> {loss_sum, correct, count}`` (sums over the
batch, ``weight: float[B]`` 0 for padding maps, ``train`` True in the training step); the loop divides ``loss_sum`` and ``correct``
by ``count``. A task with ``needs_key = True`` also gets ``batch["key"]``, a PRNG key that
:func:`pbjax.train.fit` derives from the seed and the step (the same on a resumed run).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

__all__ = ["SequenceTask", "ReconstructionTask", "WaypointTask", "TASKS", "task_of", "batch_keys", "DENSE_KEYS"]

DENSE_KEYS = ("occupancy", "goal", "labels")


class SequenceTask:
    """Masked per-step set loss along padded trajectories (see the module docstring).

    Batch: ``occupancy: bool[B, H, W]``, ``goal: int32[B, 2]``, ``traj_cells: int32[B, L+1, 2]``,
    ``traj_mask: bool[B, L]``, ``step_labels: bool[B, L, K]``.
    """

    keys = ("occupancy", "goal", "traj_cells", "traj_mask", "step_labels")
    made_by = "pbjax.train.seq.sequence_dataset"

    def terms(self, apply, cfg, params, batch, weight=None, train=False) -> dict:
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

    def terms(self, apply, cfg, params, batch, weight=None, train=False) -> dict:
        from pbjax.nets.cae import fixed_size

        occ = batch["occupancy"]
        logits = apply(params, occ, None)
        target = fixed_size(occ, logits.shape[-1])
        w = jnp.ones(occ.shape[0], jnp.float32) if weight is None else weight
        w = jnp.broadcast_to(w[:, None, None], logits.shape)
        bce = optax.sigmoid_binary_cross_entropy(logits, target)
        hit = (logits > 0) == (target > 0.5)
        return {"loss_sum": jnp.sum(w * bce), "correct": jnp.sum(w * hit), "count": jnp.sum(w)}


class WaypointTask:
    """MPNet's next-point regression (see the module docstring).

    Batch: ``occupancy: bool[B, H, W]``, ``mp_x, mp_g, mp_y: float32[B, P, 2]`` (cell
    coordinates), ``mp_mask: bool[B, P]``, ``key`` (a PRNG key: the point clouds and, in
    training, the dropout masks).
    """

    keys = ("occupancy", "mp_x", "mp_g", "mp_y", "mp_mask")
    needs_key = True
    made_by = "pbjax.train.mpnet_data.add_waypoint_samples"

    def terms(self, apply, cfg, params, batch, weight=None, train=False) -> dict:
        from pbjax.maps.pointcloud import to_point_cloud

        occ = batch["occupancy"]
        k_pts, k_drop = jax.random.split(batch["key"])
        pts = to_point_cloud(k_pts, occ, cfg.model.n_points)
        pred = apply(params, pts, batch["mp_x"], batch["mp_g"], k_drop if train else None, occ if cfg.model.patch else None)
        w = jnp.ones(occ.shape[0], jnp.float32) if weight is None else weight
        m = batch["mp_mask"] * w[:, None]
        d = pred - batch["mp_y"]
        err = jnp.sum((d / cfg.model.scale) ** 2, -1)
        near = jnp.sum(d**2, -1) <= 1.0
        return {"loss_sum": jnp.sum(m * err), "correct": jnp.sum(m * near), "count": jnp.sum(m)}


TASKS = {"sequence": SequenceTask(), "reconstruction": ReconstructionTask(), "waypoints": WaypointTask()}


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
