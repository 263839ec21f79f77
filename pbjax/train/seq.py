"""Datasets for the sequence models (Online LSTM, CAE-LSTM): optimal trajectories with the
tied-optimal move set at each step, padded with masks.

A sequence dataset is a :class:`pbjax.train.data.Dataset` holding the problem arrays and

- ``traj_cells: int32[N, L+1, nd]`` the optimal trajectory's cells (padded by repeating the
  last), ``traj_mask: bool[N, L]`` real steps, ``traj_length: int32[N]``,
  ``traj_reached: bool[N]`` (False when the path is longer than ``L`` and was cut);
- ``step_labels: bool[N, L, K]`` every optimal move at each step's cell (ties included).

The per-step features are not stored: the training step computes them from the map and the
cells with :func:`pbjax.train.label.sequence_features`, the function the planners' rollout
uses, so training and planning read the same numbers. :func:`pbjax.train.fit` trains on
such a dataset through the ``"sequence"`` task (:mod:`pbjax.train.tasks`).

:func:`rollout_dataset` labels the model's own rollouts instead (DAgger, Ross et al. 2011):
the cells a trained policy visits, each with the optimal moves from there. A policy trained on
optimal trajectories only never sees the states its own mistakes lead to; trained on both, it
learns to recover from them.
"""

from __future__ import annotations

from typing import Sequence

import jax
import numpy as np

from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.train import label as L
from pbjax.train.data import PROBLEM_KEYS, Dataset
from pbjax.types import Problems

__all__ = ["SEQUENCE_KEYS", "sequence_dataset", "add_sequence_labels", "generate_sequence_dataset", "rollout_dataset",
           "concat_datasets", "dagger"]

SEQUENCE_KEYS = ("traj_cells", "traj_mask", "traj_length", "traj_reached", "step_labels")


def sequence_dataset(problems: Problems, *, max_len: int | None = None, movement: MovementModel = MOVINGAI,
                     tol: float = L.DEFAULT_TOL, chunk: int = 256) -> Dataset:
    """Labels problems for the sequence task.

    Args:
      problems: maps with start and goal (2D or 3D).
      max_len: trajectory pad length; default ``2 * sum(S)``.
      movement: the movement model of the labels and the legal moves.
      tol: optimality tolerance (:func:`pbjax.train.label.dense_labels`).
      chunk: maps labelled per compiled call (bounds memory: the dense labels of a chunk are
        built and dropped).
    """
    movement = as_movement(movement).resolve(problems.ndim)
    max_len = int(max_len if max_len is not None else 2 * sum(problems.shape))
    if max_len < 1:
        raise ValueError(f"max_len: must be >= 1, got {max_len}")
    arrays = {k: np.asarray(getattr(problems, k)) for k in PROBLEM_KEYS}
    n = len(arrays["occupancy"])
    parts = []
    for lo in range(0, n, chunk):
        t = L.sequence_labels(arrays["occupancy"][lo : lo + chunk], arrays["start"][lo : lo + chunk],
                              arrays["goal"][lo : lo + chunk], max_len=max_len, movement=movement, tol=tol)
        parts.append(jax.device_get({"traj_" + k if k in ("cells", "mask", "length", "reached") else k: v
                                     for k, v in t.items() if k in ("cells", "mask", "length", "reached", "step_labels")}))
    for k in SEQUENCE_KEYS:
        arrays[k] = np.concatenate([p[k] for p in parts], 0)
    meta = {"tol": float(tol), "max_len": max_len, "view": 5, "families": list(problems.families),
            "map_names": list(problems.map_names)}
    return Dataset(arrays, meta, movement)


def add_sequence_labels(ds: Dataset, *, max_len: int | None = None, chunk: int = 256) -> Dataset:
    """``ds`` with the sequence arrays (:data:`SEQUENCE_KEYS`) of its problems, labelled by
    :func:`sequence_dataset` under ``ds``'s movement model and tolerance.

    Its other arrays are kept (``cost_to_go``, ``labels``), except those of the dense
    ``trajectories`` and ``features`` fields, which share names with the sequence arrays and
    would no longer match them; ``meta["max_len"]`` becomes the sequences' pad length.
    """
    from pbjax.train.data import _FIELD_KEYS

    tol = float(ds.meta.get("tol", L.DEFAULT_TOL))
    s = sequence_dataset(ds.problems(), max_len=max_len, movement=ds.movement, tol=tol, chunk=chunk)
    stale = set(_FIELD_KEYS["trajectories"]) | set(_FIELD_KEYS["features"])
    arrays = {k: v for k, v in ds.arrays.items() if k not in stale}
    arrays.update({k: s[k] for k in SEQUENCE_KEYS})
    return Dataset(arrays, {**ds.meta, "tol": tol, "max_len": s.meta["max_len"]}, ds.movement)


def generate_sequence_dataset(key: jax.Array, *, families: Sequence[str], n_maps: int, shape=(64, 64),
                              movement: MovementModel = MOVINGAI, max_len: int | None = None, **family_options) -> Dataset:
    """``n_maps`` generated maps per family (family ``i`` from ``fold_in(key, i)``), labelled
    by :func:`sequence_dataset`."""
    from pbjax import maps

    movement = as_movement(movement).resolve(len(shape))
    batches = [maps.generate(f, jax.random.fold_in(key, i), int(n_maps), shape=tuple(shape), movement=movement, **family_options)
               for i, f in enumerate(families)]
    problems = batches[0] if len(batches) == 1 else maps.stack_problems(batches)
    return sequence_dataset(problems, max_len=max_len, movement=movement)


def rollout_dataset(problems: Problems, model, *, max_len: int, movement: MovementModel = MOVINGAI, ray_clip: float = 16.0,
                    avoid_visited: bool = True, tol: float = L.DEFAULT_TOL, chunk: int = 256) -> Dataset:
    """The model's own rollouts on ``problems``, labelled with the optimal moves at every visited cell.

    Args:
      problems: 2D maps with start and goal.
      model: a sequence network (:class:`pbjax.nets.OnlineLSTM` / :class:`pbjax.nets.CAELSTM`).
      max_len: rollout steps kept (the rollout's cap).
      movement, ray_clip, avoid_visited: as the planner runs it (:func:`pbjax.planners.lstm.rollout`).
      tol: optimality tolerance of the labels.
      chunk: problems per compiled call.

    Returns:
      A sequence dataset (the keys of :func:`sequence_dataset`): ``traj_cells`` the rollout's
      cells, ``traj_mask`` True at the cells it visited that have an optimal move (not the
      goal), ``traj_reached`` whether the rollout reached the goal.
    """
    import jax.numpy as jnp

    from pbjax.planners.lstm import STOP_GOAL, rollout

    movement = as_movement(movement).resolve(2)
    max_len = int(max_len)
    arrays = {k: np.asarray(getattr(problems, k)) for k in PROBLEM_KEYS}
    n = len(arrays["occupancy"])
    parts = []
    for lo in range(0, n, chunk):
        occ, start, goal = (jnp.asarray(arrays[k][lo : lo + chunk]) for k in ("occupancy", "start", "goal"))
        path, plen, _, _, stop = rollout(model, occ, start, goal, movement=movement, max_steps=max_len, ray_clip=ray_clip,
                                         avoid_visited=avoid_visited)
        d = L.cost_to_go(occ, goal, movement=movement)
        lab = L.dense_labels(occ, d, movement=movement, tol=tol)
        cells = path[:, :max_len]
        seen = jnp.arange(max_len)[None] < plen[:, None]
        step = L.trajectory_labels(lab, cells, seen)
        mask = seen & jnp.any(step, -1)
        parts.append(jax.device_get({"traj_cells": path, "traj_mask": mask, "traj_length": jnp.sum(mask, 1).astype(jnp.int32),
                                     "traj_reached": stop == STOP_GOAL, "step_labels": step}))
    for k in SEQUENCE_KEYS:
        arrays[k] = np.concatenate([p[k] for p in parts], 0)
    meta = {"tol": float(tol), "max_len": max_len, "view": 5, "families": list(problems.families),
            "map_names": list(problems.map_names)}
    return Dataset(arrays, meta, movement)


def concat_datasets(a: Dataset, b: Dataset) -> Dataset:
    """The maps of ``a`` then those of ``b`` (same arrays, trajectory length and movement model)."""
    if set(a.arrays) != set(b.arrays):
        raise ValueError(f"b: its arrays {sorted(b.arrays)} differ from a's {sorted(a.arrays)}")
    if a.movement != b.movement:
        raise ValueError(f"b: movement {b.movement} differs from a's {a.movement}")
    bad = [k for k in a.arrays if a[k].shape[1:] != b[k].shape[1:]]
    if bad:
        raise ValueError(f"b: arrays {bad} have other shapes than a's (another max_len?)")
    if list(a.meta.get("families", [])) != list(b.meta.get("families", [])):
        raise ValueError("b: its family table differs from a's")
    return Dataset({k: np.concatenate([a[k], b[k]], 0) for k in a.arrays}, dict(a.meta), a.movement)


def dagger(cfg, ds: Dataset, workdir, epochs: Sequence[int], *, learning_rate: float, progress: bool = True,
           split: tuple | None = None, round_dir=None) -> tuple:
    """DAgger rounds after a :func:`pbjax.train.fit` of ``cfg`` on ``ds`` in ``workdir``.

    Round ``r`` rolls the newest model out on ``ds``'s maps as the planner runs it
    (:func:`rollout_dataset`, trajectories as long as ``ds``'s), adds the labelled rollouts to
    ``ds`` and fine-tunes from the newest model (``schedule.init_from``) for ``epochs[r]``
    epochs at ``learning_rate`` (cosine decay over the round), seed ``schedule.seed + 1 + r``,
    in ``round_dir(r)`` (default ``WORKDIR_daggerR``, ``r`` from 1; each round checkpoints and
    resumes like any fit).

    Args:
      split: the first fit's ``(train, val, test)`` indices into ``ds``
        (:attr:`pbjax.train.FitResult.split`). Given, the rounds roll out on the training maps
        only and fit with that split, the new rows joining the training part, so the
        validation and test maps stay unseen. None: the rollouts cover all of ``ds`` and
        each round splits the grown dataset by ``data.split`` (for a ``ds`` that is all
        training data, tested on other maps).
      round_dir: ``round_dir(r) -> folder`` of round ``r`` (from 1).

    Returns:
      ``(best, records)``: the newest model's folder (``workdir/best`` with no rounds) and one
      dict per round: ``workdir``, ``data_seconds``, ``rollouts_reached`` (fraction of the
      rollouts that reached the goal), ``train_seconds``, ``val_loss``, ``val_accuracy``.
    """
    import time
    from pathlib import Path

    from pbjax.nets import load_network
    from pbjax.train.fit import fit

    workdir = Path(workdir)
    if round_dir is None:
        round_dir = lambda r: workdir.parent / f"{workdir.name}_dagger{r}"  # noqa: E731
    best, recs = workdir / "best", []
    max_len = int(ds["step_labels"].shape[1])
    train = None if split is None else np.asarray(split[0], np.int64)
    rolled = ds if train is None else ds.take(train)
    for r, n in enumerate(epochs):
        t0 = time.perf_counter()
        model, net, _ = load_network(best)
        ro = rollout_dataset(rolled.problems(), model, max_len=max_len, movement=net.movement, ray_clip=net.model.ray_clip,
                             tol=float(ds.meta.get("tol", L.DEFAULT_TOL)))
        both = concat_datasets(Dataset({k: ds[k] for k in ro.arrays}, dict(ds.meta), ds.movement), ro)  # ro's arrays only
        both_split = None if train is None else (np.concatenate([train, len(ds) + np.arange(len(ro))]), split[1], split[2])
        t_data = time.perf_counter() - t0
        c = cfg.replace(schedule=dict(init_from=str(best), epochs=int(n), seed=cfg.schedule.seed + 1 + r, dagger_epochs=()),
                        optim=dict(learning_rate=learning_rate))
        c = c.with_cosine_decay(n_maps_total=len(both), n_train=None if train is None else len(both_split[0]))
        wd = Path(round_dir(r + 1))
        t1 = time.perf_counter()
        res = fit(c, both, wd, progress=progress, split=both_split)
        last = res.history[-1] if res.history else {}
        recs.append({"workdir": str(wd), "data_seconds": t_data, "rollouts_reached": float(ro["traj_reached"].mean()),
                     "train_seconds": sum(h["seconds"] for h in res.history) if res.history else time.perf_counter() - t1,
                     "val_loss": last.get("val_loss"), "val_accuracy": last.get("val_accuracy")})
        best = wd / "best"
    return best, recs
