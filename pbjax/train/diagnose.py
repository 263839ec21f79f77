"""How good a learned dense policy is, beyond one rollout per map.

- :func:`all_states_metrics`: the GPPN paper's %Optimal and %Success (Lee et al. 2018): the
  greedy policy followed from *every* free cell of a map, not only from its one start. Those
  are the metrics behind the paper's 28x28 numbers (96.5 % optimal, 97.9 % success); their
  code scores each maze by the fraction of its free cells whose policy path reaches the goal
  (is as short as the optimum), then averages over mazes. Its 8-connected lengths count moves
  and let diagonals cut corners: ``MovementModel(corner_cutting=True, unit_cost=True)``.
- :func:`accuracy_by_cost` and :func:`rollout_failures`: where the policy goes wrong (by the
  distance to the goal) and how rollouts end.

They work on numpy arrays (or anything ``np.asarray`` takes) of a batch of maps, so they apply
to any network with a per-cell policy head; ``experiments/learned_diagnostics.py`` runs them on
a saved model.
"""

from __future__ import annotations

import math

import numpy as np

from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.planners.learned import STOP_CAP, STOP_GOAL, STOP_LOOP, STOP_STUCK

__all__ = ["policy_path_costs", "all_states_metrics", "accuracy_by_cost", "rollout_failures", "STOP_NAMES"]

STOP_NAMES = {STOP_GOAL: "goal", STOP_LOOP: "loop", STOP_CAP: "cap", STOP_STUCK: "stuck"}


def _greedy(logits, legal) -> np.ndarray:
    """The arg-max legal move at every cell (move 0 where none is legal), as the rollout picks it."""
    return np.where(legal, np.asarray(logits, np.float32), -np.inf).argmax(-1)


def policy_path_costs(logits, legal, goal, *, movement: MovementModel = MOVINGAI) -> np.ndarray:
    """Cost of the greedy policy's path from every cell to the goal (``inf`` where it loops).

    The policy moves from each cell by the arg-max of ``logits`` over its ``legal`` moves (a
    cell with no legal move stays, so it never arrives); the goal absorbs. Every cell's path is
    followed at once by pointer doubling: after ``j`` rounds each cell knows the cell ``2^j``
    moves ahead and the cost of those moves, so ``ceil(log2(H W))`` rounds reach past the
    longest path that does not repeat a cell.

    Args:
      logits, legal: ``[B, H, W, K]`` move scores and legal moves.
      goal: ``int[B, 2]``.
      movement: the movement model: its moves are the ``K`` the logits index, their costs the
        path's (with ``unit_cost`` the number of moves instead of their Euclidean lengths).

    Returns:
      ``float64[B, H, W]``: the Euclidean length (or the number of moves) of the policy's
      path to the goal (0 at the goal), ``inf`` where it never gets there.
    """
    legal = np.asarray(legal, bool)
    b, h, w, k = legal.shape
    movement = as_movement(movement).resolve(2)
    mv, mc = movement.moves(2), movement.costs(2)
    if np.shape(logits) != legal.shape or k != len(mv):
        raise ValueError(f"logits {np.shape(logits)} and legal {legal.shape}: expected [B, H, W, {len(mv)}] for connectivity "
                         f"{movement.connectivity}")
    goal = np.asarray(goal).astype(int).reshape(b, 2)
    act = _greedy(logits, legal)
    has = legal.any(-1)
    r, c = np.indices((h, w))
    nxt = np.where(has, (r + mv[act, 0]) * w + (c + mv[act, 1]), r * w + c).reshape(b, h * w)
    acc = np.where(has, mc[act], 0.0).reshape(b, h * w)
    g = goal[:, 0] * w + goal[:, 1]
    rows = np.arange(b)
    nxt[rows, g], acc[rows, g] = g, 0.0
    for _ in range(max(1, math.ceil(math.log2(h * w)))):
        acc = acc + np.take_along_axis(acc, nxt, 1)
        nxt = np.take_along_axis(nxt, nxt, 1)
    return np.where(nxt == g[:, None], acc, np.inf).reshape(b, h, w)


def all_states_metrics(policy_cost, cost_to_go, goal, *, tol: float = 1e-3) -> dict:
    """The GPPN paper's %Success and %Optimal from every free cell, averaged over maps.

    A map's success is the fraction of its cells with a finite optimal cost (free, the goal
    reachable; the goal itself left out) from which the policy reaches the goal; its optimal
    rate the fraction whose policy path is within ``tol`` (relative) of the optimal cost.

    Args:
      policy_cost: ``float[B, H, W]`` from :func:`policy_path_costs`.
      cost_to_go: ``float[B, H, W]`` exact cost to the goal.
      goal: ``int[B, 2]``.

    Returns:
      dict with ``success``, ``optimal`` (means over maps with at least one such cell),
      ``success_per_map`` and ``optimal_per_map`` (``float[B]``, ``nan`` for a map without).
    """
    pc, d = np.asarray(policy_cost, np.float64), np.asarray(cost_to_go, np.float64)
    if pc.shape != d.shape:
        raise ValueError(f"policy_cost {pc.shape} and cost_to_go {d.shape}: expected the same [B, H, W]")
    goal = np.asarray(goal).astype(int).reshape(len(d), 2)
    cells = np.isfinite(d)
    cells[np.arange(len(d)), goal[:, 0], goal[:, 1]] = False
    n = cells.sum((1, 2))
    ok = cells & np.isfinite(pc)
    with np.errstate(invalid="ignore", divide="ignore"):  # inf - inf off the counted cells
        opt = ok & (np.abs(pc - d) <= tol * np.maximum(d, 1e-9))
        succ_map = np.where(n > 0, ok.sum((1, 2)) / n, np.nan)
        opt_map = np.where(n > 0, opt.sum((1, 2)) / n, np.nan)
    any_cells = n > 0
    return {
        "success": float(succ_map[any_cells].mean()) if any_cells.any() else float("nan"),
        "optimal": float(opt_map[any_cells].mean()) if any_cells.any() else float("nan"),
        "success_per_map": succ_map,
        "optimal_per_map": opt_map,
    }


def accuracy_by_cost(logits, legal, labels, cost_to_go, bins) -> dict:
    """Per-cell accuracy of the arg-max legal move, by the cell's optimal cost to the goal.

    A cell counts when it has an optimal move (free, not the goal, the goal reachable); its
    prediction is correct when the arg-max of ``logits`` over the ``legal`` moves is one of
    the optimal moves in ``labels`` (tied optimal moves all count as correct).

    Args:
      logits: ``float[B, H, W, K]`` move scores.
      legal: ``bool[B, H, W, K]`` legal moves under the movement model.
      labels: ``bool[B, H, W, K]`` multi-hot optimal moves (``pbjax.train.dense_labels``).
      cost_to_go: ``float[B, H, W]`` exact cost to the goal.
      bins: increasing band edges; band ``j`` holds costs in ``[bins[j], bins[j + 1])``.

    Returns:
      dict with ``lo``, ``hi`` (band edges), ``accuracy`` (``nan`` for an empty band) and
      ``cells`` (cells per band), each a list of ``len(bins) - 1`` entries.
    """
    bins = np.asarray(bins, np.float64)
    if bins.ndim != 1 or len(bins) < 2 or np.any(np.diff(bins) <= 0):
        raise ValueError(f"bins: expected at least two increasing edges, got {bins.tolist()}")
    labels = np.asarray(labels, bool)
    legal = np.asarray(legal, bool)
    if np.shape(logits) != labels.shape or legal.shape != labels.shape or np.shape(cost_to_go) != labels.shape[:-1]:
        raise ValueError(f"logits {np.shape(logits)}, legal {legal.shape}, labels {labels.shape} and cost_to_go "
                         f"{np.shape(cost_to_go)}: expected [B, H, W, K] for the first three and [B, H, W] for cost_to_go")
    pred = _greedy(logits, legal)
    correct = np.take_along_axis(labels, pred[..., None], -1)[..., 0]
    has = labels.any(-1)
    cost = np.asarray(cost_to_go, np.float64)
    acc, cells = [], []
    for lo, hi in zip(bins[:-1], bins[1:]):
        m = has & (cost >= lo) & (cost < hi)
        cells.append(int(m.sum()))
        acc.append(float(correct[m].mean()) if cells[-1] else float("nan"))
    return {"lo": bins[:-1].tolist(), "hi": bins[1:].tolist(), "accuracy": acc, "cells": cells}


def rollout_failures(stop, path, path_len, start, cost_to_go) -> dict:
    """How each rollout ended, and how far from the goal it started and stopped.

    Args:
      stop: ``int[B]`` stop codes of :class:`pbjax.planners.learned.LearnedPlanner`
        (``extras["stop"]``).
      path, path_len: the rollouts' ``PlanResult.path`` ``[B, T, 2]`` and ``path_len`` ``[B]``.
      start: ``int[B, 2]`` start cells.
      cost_to_go: ``float[B, H, W]`` exact cost to the goal.

    Returns:
      dict with ``counts`` (stop name -> rollouts), ``start_cost`` (cost to goal at the start)
      and ``end_cost`` (at the last cell of the path: where a loop closed, the cap hit, or the
      policy got stuck), both ``float[B]``, and ``stop`` (names, ``[B]``).
    """
    stop = np.asarray(stop)
    n = np.asarray(path_len).astype(int)
    if np.any(n < 1):
        raise ValueError("path_len: every rollout has at least its start cell")
    idx = np.arange(len(stop))
    last = np.asarray(path)[idx, n - 1].round().astype(int)
    start = np.asarray(start).astype(int)
    cost = np.asarray(cost_to_go, np.float64)
    names = np.array([STOP_NAMES.get(int(s), f"code {int(s)}") for s in stop])
    return {
        "counts": {name: int((names == name).sum()) for name in STOP_NAMES.values()},
        "start_cost": cost[idx, start[:, 0], start[:, 1]],
        "end_cost": cost[idx, last[:, 0], last[:, 1]],
        "stop": names,
    }
