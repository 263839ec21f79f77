"""The paper's three analyses: simple, complex and training-dataset.

- simple: ``n`` generated maps of each family x ``m`` planners;
- complex: ``n`` maps (generated or external) x ``k`` random start/goal pairs each;
- training dataset: per problem obstacle ratio, Euclidean and optimal start-goal distance,
  solvability, A* search space and path steps (and their summary).
"""

from __future__ import annotations

from typing import Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from pbjax.eval.benchmark import benchmark
from pbjax.eval.metrics import metrics, optimal_lengths
from pbjax.moves import MovementModel, as_movement
from pbjax.timing import stopwatch, timed
from pbjax.types import Problems

__all__ = [
    "generate_families",
    "simple_analysis",
    "random_pairs",
    "complex_analysis",
    "training_dataset_analysis",
    "summarise_dataset",
]


def generate_families(families: Sequence[str], key: jax.Array, n: int, *, shape=(64, 64), **options) -> tuple:
    """``n`` maps of each family in one batch: ``(problems, settings, seconds)``."""
    from pbjax import maps

    if isinstance(families, str):
        families = [f for f in families.split(",") if f]
    if not families:
        raise ValueError("families: give at least one map family")
    def make():
        keys = jax.random.split(key, len(families))
        batches = [maps.generate(f, k, int(n), shape=tuple(shape), **options) for f, k in zip(families, keys)]
        return batches[0] if len(batches) == 1 else maps.stack_problems(batches)

    problems, seconds = timed(make)
    settings = {"families": list(families), "n_per_family": int(n), "shape": list(shape), "options": options}
    return problems, settings, seconds


def simple_analysis(
    planners,
    *,
    key,
    families: Sequence[str] = ("uniform", "block", "house"),
    n: int = 100,
    shape=(64, 64),
    trials: int = 1,
    out=None,
    generator_options: Optional[dict] = None,
    **benchmark_options,
) -> pd.DataFrame:
    """Simple analysis: ``n`` generated maps of each family, every planner on every map.

    Args:
      planners: as for :func:`pbjax.eval.benchmark`.
      key: PRNG key or int seed; split into a map key and a planning key.
      families: generator family names.
      n: maps per family.
      shape: map shape, ``(H, W)`` or ``(D, H, W)``.
      trials, out, **benchmark_options: passed to :func:`pbjax.eval.benchmark`.
      generator_options: passed to ``pbjax.maps.generate``.

    Returns:
      The results DataFrame.
    """
    key = jax.random.key(key) if isinstance(key, (int, np.integer)) else key
    map_key, plan_key = jax.random.split(key)
    problems, settings, seconds = generate_families(families, map_key, n, shape=shape, **(generator_options or {}))
    settings["analysis"] = "simple"
    return benchmark(planners, problems, key=plan_key, trials=trials, out=out, generator=settings, load_time=seconds, **benchmark_options)


def random_pairs(problems: Problems, key: jax.Array, k: int, *, movement: Optional[MovementModel] = None) -> Problems:
    """``k`` random connected start/goal pairs on every map of ``problems``: a batch of ``B * k``.

    The start is uniform over free cells; the goal uniform over the other cells reachable from
    it under ``movement`` (MovingAI by default; a map without such a pair keeps start = goal).
    Problem ``i * k + j`` is pair ``j`` on map ``i``; map ids, families and names are kept, and
    the ``k`` problems on a map share its row of the map table (``map_index``), not ``k`` copies.
    """
    from pbjax.grid import distance_field

    if int(k) < 1:
        raise ValueError(f"k: must be at least 1, got {k}")
    b = problems.batch_size
    idx = np.repeat(np.arange(b), int(k))
    if problems.map_index is None:
        problems = problems.replace(map_index=jnp.arange(b, dtype=jnp.int32))
    rep = problems[idx]
    occ = rep.occupancy
    n = occ.shape[0]
    k_start, k_goal = jax.random.split(key)
    flat_free = ~occ.reshape(n, -1)
    g1 = jax.random.gumbel(k_start, flat_free.shape)
    s = jnp.argmax(jnp.where(flat_free, g1, -jnp.inf), axis=1)
    start = jnp.stack(jnp.unravel_index(s, occ.shape[1:]), axis=1).astype(jnp.int32)
    field = distance_field(occ, start, movement=as_movement(movement)).reshape(n, -1)
    reach = jnp.isfinite(field) & (field > 0)
    g2 = jax.random.gumbel(k_goal, reach.shape)
    gidx = jnp.where(jnp.any(reach, axis=1), jnp.argmax(jnp.where(reach, g2, -jnp.inf), axis=1), s)
    goal = jnp.stack(jnp.unravel_index(gidx, occ.shape[1:]), axis=1).astype(jnp.int32)
    return rep.replace(start=start, goal=goal, optimal=jnp.full((n,), jnp.nan, jnp.float32))


def complex_analysis(
    planners,
    maps,
    *,
    key,
    k: int = 10,
    n: int = 100,
    shape=(64, 64),
    trials: int = 1,
    out=None,
    movement: Optional[MovementModel] = None,
    **benchmark_options,
) -> pd.DataFrame:
    """Complex analysis: ``n`` maps x ``k`` random start/goal pairs each.

    Args:
      planners: as for :func:`pbjax.eval.benchmark`.
      maps: a :class:`Problems` batch (generated or loaded external maps; its start/goal are
        replaced) or family names to generate ``n`` maps of each.
      key: PRNG key or int seed (split into map, pair and planning keys).
      k: start/goal pairs per map.
      n, shape: maps per family and shape when ``maps`` names families.
      trials, out, **benchmark_options: see :func:`pbjax.eval.benchmark`.
      movement: the model the pairs are connected under and every planner is judged under
        (see :func:`pbjax.eval.benchmark`); default: pairs connected under MovingAI, each
        planner judged under its own model.
    """
    key = jax.random.key(key) if isinstance(key, (int, np.integer)) else key
    map_key, pair_key, plan_key = jax.random.split(key, 3)
    with stopwatch() as load:
        if isinstance(maps, Problems):
            base, settings = maps, {"maps": "given", "n_maps": maps.batch_size}
        else:
            base, settings, _ = generate_families(maps, map_key, n, shape=shape)
        problems = jax.block_until_ready(random_pairs(base, pair_key, k, movement=movement))
    settings.update(analysis="complex", pairs_per_map=int(k))
    return benchmark(
        planners,
        problems,
        key=plan_key,
        trials=trials,
        out=out,
        movement=movement,
        generator=settings,
        load_time=load.seconds,
        **benchmark_options,
    )


def training_dataset_analysis(problems: Problems, *, movement: Optional[MovementModel] = None, planner=None, key=None) -> pd.DataFrame:
    """Per-problem statistics of a (training) dataset.

    Args:
      problems: the dataset.
      movement: movement model of the optimum, the A* run and its metrics (MovingAI by default).
      planner: the planner whose search space and path steps are reported (default A*).
      key: PRNG key for the planner (deterministic planners ignore it).

    Returns:
      DataFrame with ``obstacle_ratio`` (blocked share of the original extent),
      ``euclidean_distance`` and ``optimal_distance`` (cells x resolution, moves with
      ``movement.unit_cost``; inf when unsolvable), ``solvable``, ``astar_search_space`` (%), ``path_steps`` and ``family``.
    """
    from pbjax import planners as registry

    movement = as_movement(movement)
    planner = planner or registry.make("astar", movement=movement)
    key = jax.random.key(0) if key is None else key
    occ = np.asarray(problems.occupancy)
    ext = np.asarray(problems.extent)
    b = problems.batch_size
    inside = np.ones_like(occ)
    for ax in range(problems.ndim):
        coords = np.arange(occ.shape[ax + 1]).reshape((1,) * (ax + 1) + (-1,) + (1,) * (problems.ndim - ax - 1))
        inside = inside & (coords < ext[:, ax].reshape((b,) + (1,) * problems.ndim))
    ratio = (occ & inside).reshape(b, -1).sum(1) / np.maximum(inside.reshape(b, -1).sum(1), 1)
    res = np.asarray(problems.resolution, np.float64)
    eucl = np.linalg.norm(np.asarray(problems.goal) - np.asarray(problems.start), axis=1) * res
    opt = np.asarray(optimal_lengths(problems, movement=movement), np.float64)
    result = planner.plan(key, problems)
    m = {k: np.asarray(v) for k, v in metrics(problems, result, movement=movement, optimal=opt).items()}
    fams = problems.families
    return pd.DataFrame(
        {
            "problem": np.arange(b),
            "family": [fams[i] if fams else "" for i in np.asarray(problems.family_id)],
            "obstacle_ratio": ratio,
            "euclidean_distance": eucl,
            "optimal_distance": opt if movement.unit_cost else opt * res,
            "solvable": np.isfinite(opt),
            "astar_search_space": m["search_space"].astype(np.float64),
            "path_steps": np.maximum(np.asarray(result.path_len) - 1, 0).astype(np.int64),
            "astar_success": m["success"].astype(bool),
        }
    )


def summarise_dataset(stats: pd.DataFrame, *, by: Optional[str] = "family") -> pd.DataFrame:
    """Means of :func:`training_dataset_analysis` columns (solvable as a share in %), per ``by``."""
    cols = ["obstacle_ratio", "euclidean_distance", "optimal_distance", "astar_search_space", "path_steps"]

    def agg(g):
        solv = g["solvable"].astype(bool)
        row = {c: float(g.loc[solv, c].mean()) if c != "obstacle_ratio" and c != "euclidean_distance" else float(g[c].mean()) for c in cols}
        row["solvable_share"] = 100.0 * float(solv.mean())
        row["problems"] = len(g)
        return pd.Series(row)

    if by is None or by not in stats.columns:
        return agg(stats).to_frame().T
    return pd.DataFrame({k: agg(g) for k, g in stats.groupby(by, sort=False)}).T
