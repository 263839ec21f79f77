"""Problems from a map family in one compiled call (:func:`generate`), and edits of a batch
that keep it valid (:func:`modify`).

Start and goal are drawn by :func:`pbjax.maps.sampling.sample_start_goal`: free, distinct,
connected under the movement model and at least ``min_distance`` apart. A map without a valid
pair gets new starts and then a new map inside the kernel (``max_attempts`` draws in all);
:func:`generate` raises if some map still has none. ``allow_unsolvable=True`` drops the
connectivity requirement (for failure tests).

Example:
  >>> import jax, pbjax.maps as maps
  >>> p = maps.generate("house", jax.random.key(0), 100)             # 100 problems, 64x64
  >>> p3 = maps.generate("block", jax.random.key(1), 10, shape=(16, 16, 16))
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.maps._checks import DEFAULT_SHAPE, check_key, check_shape, hashable
from pbjax.maps.connectivity import connected
from pbjax.maps.family import MapFamily, check_options, get_family
from pbjax.maps.sampling import sample_start_goal
from pbjax.moves import MovementModel, as_movement
from pbjax.types import Problems, make_problems, validate_problems

__all__ = ["generate", "modify"]

_MOVEMENT_FIELDS = tuple(f.name for f in dataclasses.fields(MovementModel))


@functools.lru_cache(maxsize=128)
def _kernel(fam: MapFamily, n: int, shape: tuple, movement: MovementModel, allow_unsolvable: bool, options: tuple):
    """The compiled generator: one ``lax.while_loop`` of attempts over the whole batch.

    Attempt ``i`` redraws the start/goal pair of every map still without one; the map itself
    is redrawn at attempts ``0, redraw_every, 2 redraw_every, ...`` (a start in a tiny pocket
    is usually fixed by a new start, a map without any valid pair needs a new map) and
    whenever the family's acceptance test rejected it. The family's map function is traced
    once, under a batch-level ``lax.cond`` that skips it when no map needs redrawing.
    ``min_distance``, ``max_attempts`` and ``redraw_every`` are traced: changing them does not
    recompile.
    """
    opts = dict(options)
    nd = len(shape)

    def accept(occ):
        if fam.accept is None:
            return jnp.ones((n,), jnp.bool_)
        return fam.accept(occ, **opts)

    def kernel(key, min_distance, max_attempts, redraw_every):
        def cond(c):
            i, *_, ok, _ = c
            return (i < max_attempts) & ~jnp.all(ok)

        def body(c):
            i, occ, start, goal, ok, acc = c
            k_map, k_pair = jax.random.split(jax.random.fold_in(key, i))
            new_map = ~ok & (~acc | (i % redraw_every == 0))

            def redraw(args):
                occ, acc = args
                occ2 = fam.maps(k_map, n, shape, **opts)
                sel = new_map.reshape((n,) + (1,) * nd)
                return jnp.where(sel, occ2, occ), jnp.where(new_map, accept(occ2), acc)

            occ, acc = lax.cond(jnp.any(new_map), redraw, lambda a: a, (occ, acc))
            todo = ~ok & acc
            s2, g2, ok2 = sample_start_goal(
                k_pair, occ, movement=movement, min_distance=min_distance, allow_unsolvable=allow_unsolvable,
                active=todo,
            )
            take = (todo & ok2)[:, None]
            return i + 1, occ, jnp.where(take, s2, start), jnp.where(take, g2, goal), ok | (todo & ok2), acc

        zeros = jnp.zeros((n, nd), jnp.int32)
        init = (jnp.array(0, jnp.int32), jnp.zeros((n,) + shape, jnp.bool_), zeros, zeros,
                jnp.zeros((n,), jnp.bool_), jnp.zeros((n,), jnp.bool_))
        _, occ, start, goal, ok, _ = lax.while_loop(cond, body, init)
        return occ, start, goal, ok

    return jax.jit(kernel)


def generate(
    family: str,
    key: jax.Array,
    n: int,
    *,
    shape: tuple = DEFAULT_SHAPE,
    movement: MovementModel | None = None,
    min_distance: float = 0.0,
    allow_unsolvable: bool = False,
    max_attempts: int = 12,
    redraw_every: int = 3,
    **family_options: Any,
) -> Problems:
    """Generates ``n`` problems of a map family in one compiled call.

    Args:
      family: a name from :func:`pbjax.maps.generator_names`.
      key: PRNG key.
      n: batch size ``B``.
      shape: spatial shape, ``(H, W)`` or ``(D, H, W)``.
      movement: the movement model the start/goal pair must be connected under (None =
        MovingAI).
      min_distance: minimum start-goal Euclidean distance in cells.
      allow_unsolvable: draw start and goal among all free cells, connected or not (for
        failure tests).
      max_attempts: start/goal draws allowed inside the kernel per map.
      redraw_every: a map still without a valid pair is itself redrawn every this many
        attempts (default 3: two more starts on the same map, then a new map).
      **family_options: the family's options (e.g. ``fill=(0.1, 0.3)``, ``blocks=(1, 6)``).

    Returns:
      :class:`pbjax.Problems` with ``families=(family,)``.

    Raises:
      ValueError: unknown family or bad argument; or some map still had no valid start/goal
        pair after ``max_attempts`` draws.
    """
    fam = get_family(family)
    check_key(key)
    n = int(n)
    if n < 1:
        raise ValueError(f"n: expected a positive batch size, got {n}")
    shape = check_shape(shape)
    loose = [k for k in _MOVEMENT_FIELDS if k in family_options]
    if loose:
        raise TypeError(f"{loose[0]}: pass the movement model as one value, movement=MovementModel({loose[0]}=...)")
    movement = as_movement(movement).resolve(len(shape))
    if not (min_distance >= 0):
        raise ValueError(f"min_distance: expected >= 0, got {min_distance!r}")
    if int(max_attempts) < 1:
        raise ValueError(f"max_attempts: expected >= 1, got {max_attempts!r}")
    if int(redraw_every) < 1:
        raise ValueError(f"redraw_every: expected >= 1, got {redraw_every!r}")
    check_options(fam, family_options)
    options = tuple(sorted((k, hashable(v)) for k, v in family_options.items()))
    kernel = _kernel(fam, n, shape, movement, bool(allow_unsolvable), options)
    occ, start, goal, ok = kernel(key, jnp.float32(min_distance), jnp.int32(max_attempts), jnp.int32(redraw_every))
    ok = np.asarray(ok)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        raise ValueError(
            f"generate({family!r}): {bad.size} of {n} maps (first: {bad[:5].tolist()}) had no valid start/goal pair "
            f"after {max_attempts} attempts (shape {shape}, min_distance {min_distance}, options {dict(options)}); "
            "lower the fill rate or min_distance, raise max_attempts, or pass allow_unsolvable=True"
        )
    return make_problems(occ, start, goal, family_id=jnp.zeros((n,), jnp.int32), families=(family,))


def modify(
    problems: Problems,
    fn: Callable,
    *,
    key: jax.Array | None = None,
    check_connected: bool = True,
    movement: MovementModel | None = None,
) -> Problems:
    """Applies a per-problem function to a batch and re-validates the result.

    ``fn(occupancy, start, goal) -> (occupancy, start, goal)`` (or ``fn(key, occupancy, start,
    goal)`` when ``key`` is given, with one subkey per problem) sees one problem
    (``bool[*S]``, ``int32[nd]``, ``int32[nd]``) and is ``vmap``-ed over the batch: move the
    agent or goal, open doors, add obstacles, ...

    Args:
      problems: the batch.
      fn: the per-problem modification (traceable, shape-preserving).
      key: optional PRNG key for a random modification.
      check_connected: also require every start/goal pair to stay connected.
      movement: movement model of that check (None = MovingAI).

    Returns:
      A new :class:`Problems` (``optimal`` reset to NaN where anything changed): one map per
      problem when ``fn`` changed any map, else sharing the input's map table.

    Raises:
      ValueError: a start/goal on a blocked or outside cell, a changed shape or dtype, or
        (with ``check_connected``) a disconnected pair, naming the problem indices.
    """
    movement = as_movement(movement)
    b = problems.batch_size
    before = problems.occupancy
    if key is None:
        occ, start, goal = jax.vmap(fn)(before, problems.start, problems.goal)
    else:
        occ, start, goal = jax.vmap(fn)(jax.random.split(key, b), before, problems.start, problems.goal)
    occ, start, goal = jnp.asarray(occ), jnp.asarray(start), jnp.asarray(goal)
    if occ.shape != before.shape or occ.dtype != jnp.bool_:
        raise ValueError(f"fn: must return occupancy bool{list(before.shape[1:])}, got {occ.dtype}{list(occ.shape[1:])}")
    map_changed = jnp.any((occ != before).reshape(b, -1), axis=1)
    changed = map_changed | jnp.any(start != problems.start, axis=1) | jnp.any(goal != problems.goal, axis=1)
    optimal = jnp.where(changed, jnp.nan, problems.optimal)
    cells = dict(start=start.astype(jnp.int32), goal=goal.astype(jnp.int32), optimal=optimal)
    if problems.map_index is not None and not bool(jnp.any(map_changed)):
        out = problems.replace_arrays(**cells)  # no map changed: the problems keep sharing the table
    else:
        out = problems.replace_arrays(occupancy=occ, **cells)  # one (modified) map per problem
    del before
    validate_problems(out, check_free=True)
    if check_connected:
        ok = np.asarray(connected(out.occupancy, out.start, out.goal, movement=movement))
        if not ok.all():
            bad = np.flatnonzero(~ok)
            raise ValueError(
                f"modify: start and goal are no longer connected in {bad.size} problems (first: {bad[:5].tolist()}); "
                "pass check_connected=False to allow unsolvable problems"
            )
    return out
