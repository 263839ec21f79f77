"""The LSTM planners of PathBench: ``online_lstm``, ``cae_lstm``, ``bagging_lstm``.

Each is a batched rollout of a recurrent policy (:mod:`pbjax.nets.lstm`): from the start, at
every step the agent reads its local features at its cell (:func:`pbjax.nets.lstm.
sequence_feature_vector`: clipped ray distances, goal direction / distance / angle, legal
moves; CAE-LSTM also the map's autoencoder code, computed once per map), the LSTM advances its
state and the agent takes the best-scoring legal move (illegal moves are masked before the
arg-max). With ``avoid_visited`` (default) the agent prefers the legal moves into the cells it
has entered fewest times, breaking ties by the network's score: its own trace, no map
knowledge beyond the features. A rollout stops at the goal, when no move is legal, when it
enters a cell for the ``stuck_visits``-th time (PathBench's fail-safe: 5), or at the cap of
``ceil(max_steps_factor * (H + W))`` steps, a function of the map size only. Nothing reads the
optimal path.

The rollout is one ``lax.while_loop`` over the whole batch (the batch an explicit axis, the
LSTM state in the carry); ray distances and legal moves are computed once per map and gathered
per step. :func:`rollout` is the public kernel: the path of every problem, successful or not,
with ``stop`` (1 goal, 3 cap, 4 no legal move, 5 a cell entered ``stuck_visits`` times).

``bagging_lstm`` rolls several kernels (Online or CAE-LSTMs trained on other data or seeds)
out together, in one joint ``while_loop`` (same-architecture kernels' parameters stacked and
``vmap``-ed), and returns for each problem, among the kernels whose rollout reached the goal,
the one with the shortest path (ties: the lower kernel index); when none reached it, the one
whose last cell is closest to the goal (straight line). Reaching the goal, path length and the
distance to the goal are what the agent itself observes (it knows where the goal is), so the
choice uses no oracle. Its rollouts run longer than a single LSTM's (cap ``16 (H + W)``,
``stuck_visits=10``: a lost kernel keeps exploring, and is chosen only when no other reached
the goal) and cost little more: a kernel that has not reached the goal and whose path is
already as long as the shortest one that did stops (``stop`` 6: it can no longer be chosen),
and the problems still running after ``2, 4, 8 (H + W)`` steps are gathered into calls of 1/4,
1/16, 1/64 of the batch (:meth:`LSTMPlanner.stages`), since a call costs its whole batch's
steps however few problems still run. Every problem's result is the one of its kernels rolled
out alone.

Trace (``trace=True``): ``trace_points`` / ``trace_len`` in extras, the rollout's cells in
order (the chosen kernel's for bagging).
"""

from __future__ import annotations

import json
import math
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from pbjax.grid.legal import legal_moves
from pbjax.grid.rays import clipped_ray_distances
from pbjax.moves import MovementModel, as_movement
from pbjax.nets.lstm import sequence_feature_vector  # (importing it registers online_lstm, cae_lstm, cae)
from pbjax.planners.learned import even_chunk, load_model, shipped_weights
from pbjax.planners.registry import register
from pbjax.planners.trace import trace_option
from pbjax.types import PlanResult, Problems

__all__ = ["rollout", "select_kernel", "erase_loops", "LSTMPlanner", "BaggingLSTMPlanner", "STOP_GOAL", "STOP_CAP", "STOP_STUCK", "STOP_REVISIT",
           "STOP_PRUNED", "CELL_BUDGET", "BAGGING_STEPS_FACTOR", "BAGGING_STUCK_VISITS"]

STOP_GOAL, STOP_CAP, STOP_STUCK, STOP_REVISIT, STOP_PRUNED = 1, 3, 4, 5, 6
SQRT2 = math.sqrt(2.0)
#: map cells (problems x H x W) per compiled rollout call: bounds the per-map tables' memory
CELL_BUDGET = 1 << 24


def _tables(occ, movement, ray_clip):
    """Per-map ``rays uint8[B, H, W, 8]`` (clipped at ``ray_clip``) and ``legal bool[B, H, W, K]``."""
    rays = clipped_ray_distances(occ, math.ceil(ray_clip)).astype(jnp.uint8)
    return rays, legal_moves(occ, movement=movement)


def _one_kernel(graphdef, state, occ, rays, legal, start, goal, *, max_steps, movement, ray_clip, avoid_visited, stuck_visits):
    net = nnx.merge(graphdef, state)
    mv = jnp.asarray(movement.moves(2), jnp.int32)
    neg = jnp.finfo(jnp.float32).min
    b, h, w = occ.shape
    rows = jnp.arange(b)
    ctx = net.context(occ)
    path0 = jnp.broadcast_to(start[:, None], (b, max_steps + 1, 2))
    vis0 = jnp.zeros((b, h, w), jnp.uint8).at[rows, start[:, 0], start[:, 1]].set(1)
    stop0 = jnp.where(jnp.all(start == goal, -1), STOP_GOAL, 0).astype(jnp.int32)
    lim = jnp.asarray([h - 1, w - 1], jnp.int32)

    def cond(c):
        return jnp.any(c[5] == 0)

    def body(c):
        t, pos, hs, path, vis, stop = c
        live = stop == 0
        lg = legal[rows, pos[:, 0], pos[:, 1]]
        x = sequence_feature_vector(rays[rows, pos[:, 0], pos[:, 1]].astype(jnp.float32), lg, pos, goal, (h, w), ray_clip=ray_clip)
        hs2, logits = net.step(hs, x, ctx)
        score = logits
        if avoid_visited:
            nb = jnp.clip(pos[:, None, :] + mv[None], 0, lim)
            count = vis[rows[:, None], nb[..., 0], nb[..., 1]].astype(jnp.float32)
            score = logits - 1e4 * count  # fewest entries first, then the network's score
        a = jnp.argmax(jnp.where(lg, score, neg), -1)
        stuck = ~jnp.any(lg, -1)
        move = live & ~stuck
        pos2 = jnp.where(move[:, None], jnp.clip(pos + mv[a], 0, lim), pos)
        t2 = t + move.astype(t.dtype)
        path = path.at[rows, t2].set(pos2)
        old = vis[rows, pos2[:, 0], pos2[:, 1]]
        vis = vis.at[rows, pos2[:, 0], pos2[:, 1]].set(jnp.where(move, jnp.minimum(old.astype(jnp.int32) + 1, 255), old).astype(jnp.uint8))
        revisit = move & (old.astype(jnp.int32) + 1 >= stuck_visits)
        now = jnp.where(stuck, STOP_STUCK, jnp.where(jnp.all(pos2 == goal, -1), STOP_GOAL,
                                                      jnp.where(revisit, STOP_REVISIT, jnp.where(t2 >= max_steps, STOP_CAP, 0))))
        hs2 = jnp.where(live[:, None, None, None], hs2, hs)
        return t2, pos2, hs2, path, vis, jnp.where(live, now, stop)

    c0 = (jnp.zeros(b, jnp.int32), start, net.initial_state(b), path0, vis0, stop0)
    t, pos, _, path, vis, stop = jax.lax.while_loop(cond, body, c0)
    n = t + 1
    last = path[rows, t]
    path = jnp.where((jnp.arange(max_steps + 1) < n[:, None])[..., None], path, last[:, None])
    return path, n, vis > 0, t, stop


def select_kernel(reached, length, dist_left) -> jax.Array:
    """Bagging's choice per problem: among the kernels that ``reached`` the goal the shortest
    ``length``; when none did, the smallest ``dist_left`` (the last cell's straight-line
    distance to the goal). Ties go to the lower kernel index.

    Args:
      reached: ``bool[K, B]``; length, dist_left: ``float[K, B]``.

    Returns:
      ``int32[B]`` kernel indices.
    """
    reached = jnp.asarray(reached, bool)
    best_reached = jnp.argmin(jnp.where(reached, length, jnp.inf), 0)
    best_close = jnp.argmin(jnp.asarray(dist_left, jnp.float32), 0)
    return jnp.where(jnp.any(reached, 0), best_reached, best_close).astype(jnp.int32)


@partial(jax.jit, static_argnames=("max_steps", "movement", "ray_clip", "avoid_visited", "stuck_visits"))
def _rollout(graphdef, state, occ, start, goal, *, max_steps, movement, ray_clip, avoid_visited, stuck_visits):
    rays, legal = _tables(occ, movement, ray_clip)
    return _one_kernel(graphdef, state, occ, rays, legal, start, goal, max_steps=max_steps, movement=movement, ray_clip=ray_clip,
                       avoid_visited=avoid_visited, stuck_visits=stuck_visits)


def _kernel_groups(models, configs):
    """Bagging's kernels grouped by architecture: ``(graphdefs, stacked states, ray clips,
    order)``; ``order`` lists the original kernel index of every internal (grouped) slot."""
    groups: dict = {}
    for i, (m, c) in enumerate(zip(models, configs)):
        graphdef, state = nnx.split(m)
        key = (json.dumps(c.model.architecture(), sort_keys=True), float(c.model.ray_clip))
        groups.setdefault(key, (graphdef, [], []))[1].append(state)
        groups[key][2].append(i)
    graphdefs = tuple(g for g, _, _ in groups.values())
    states = tuple(jax.tree.map(lambda *a: jnp.stack(a), *s) for _, s, _ in groups.values())
    clips = tuple(k[1] for k in groups)
    order = tuple(i for _, _, idx in groups.values() for i in idx)
    return graphdefs, states, clips, order


def _group_sizes(states):
    """Kernels per architecture group (the stacked states' leading axis)."""
    return tuple(int(jax.tree.leaves(s)[0].shape[0]) for s in states)


@partial(jax.jit, static_argnames=("max_steps",))
def _bag_init(graphdefs, states, start, goal, occ, *, max_steps):
    """The joint rollout state of every problem and kernel at step 0 (problems first)."""
    b, h, w = occ.shape
    k = sum(_group_sizes(states))
    rows = jnp.arange(b)
    hs = tuple(jnp.moveaxis(jax.vmap(lambda st, g=g: nnx.merge(g, st).initial_state(b))(s), 0, 1) for g, s in zip(graphdefs, states))
    pos = jnp.broadcast_to(start[:, None], (b, k, 2))
    vis = jnp.zeros((b, k, h, w), jnp.uint8).at[rows, :, start[:, 0], start[:, 1]].set(1)
    stop = jnp.broadcast_to(jnp.where(jnp.all(start == goal, -1), STOP_GOAL, 0)[:, None], (b, k)).astype(jnp.int32)
    return {"pos": pos, "hs": hs, "path": jnp.broadcast_to(start[:, None, None].astype(jnp.int16), (b, k, max_steps + 1, 2)),
            "vis": vis, "stop": stop, "t": jnp.zeros((b, k), jnp.int32), "diag": jnp.zeros((b, k), jnp.int32)}


def _bag_length(c):
    """Path lengths ``float32[B, K]`` from the straight and diagonal move counts (exact ties)."""
    return (c["t"] - c["diag"]).astype(jnp.float32) + SQRT2 * c["diag"].astype(jnp.float32)


@partial(jax.jit, static_argnames=("clips", "max_steps", "movement", "avoid_visited", "stuck_visits"), donate_argnames=("carry",))
def _bag_stage(graphdefs, states, carry, occ, goal, idx, until, *, clips, max_steps, movement, avoid_visited, stuck_visits):
    """Advances the problems ``idx`` (rows of every argument; repeats compute the same) of the
    joint rollout state ``carry`` (updated in place) until step ``until``."""
    sub = _bag_advance(graphdefs, states, jax.tree.map(lambda a: a[idx], carry), occ[idx], goal[idx], until, clips=clips,
                       max_steps=max_steps, movement=movement, avoid_visited=avoid_visited, stuck_visits=stuck_visits)
    return jax.tree.map(lambda a, s: a.at[idx].set(s), carry, sub)


def _bag_advance(graphdefs, states, carry, occ, goal, until, *, clips, max_steps, movement, avoid_visited, stuck_visits):
    """Advances the joint rollout until every kernel stopped or step ``until``. After each step
    a kernel that has not reached the goal and whose path is already as long as the shortest
    one that reached it stops (``STOP_PRUNED``): it can no longer be chosen."""
    rays, legal = _tables(occ, movement, max(clips))
    mv = jnp.asarray(movement.moves(2), jnp.int32)
    diag_move = jnp.sum(jnp.abs(mv), -1) == 2
    neg = jnp.finfo(jnp.float32).min
    b, h, w = occ.shape
    sizes = _group_sizes(states)
    k = sum(sizes)
    bi, ki = jnp.arange(b)[:, None], jnp.arange(k)[None, :]
    lim = jnp.asarray([h - 1, w - 1], jnp.int32)
    nets = [partial(lambda g, st: nnx.merge(g, st), g) for g in graphdefs]
    ctx = tuple(jnp.moveaxis(jax.vmap(lambda st, f=f: f(st).context(occ))(s), 0, 1) for f, s in zip(nets, states))
    offs = np.cumsum((0,) + sizes)

    def cond(c):
        return jnp.any((c["stop"] == 0) & (c["t"] < until))

    def body(c):
        pos, stop, t = c["pos"], c["stop"], c["t"]
        live = stop == 0
        lg = legal[bi, pos[..., 0], pos[..., 1]]  # [B, K, M]
        ry = rays[bi, pos[..., 0], pos[..., 1]].astype(jnp.float32)
        logits, hs = [], []
        for j, (f, st) in enumerate(zip(nets, states)):
            sl = slice(int(offs[j]), int(offs[j + 1]))
            x = sequence_feature_vector(ry[:, sl], lg[:, sl], pos[:, sl], goal[:, None], (h, w), ray_clip=clips[j])
            step = jax.vmap(lambda s_, hs_, x_, c_, f=f: f(s_).step(hs_, x_, c_), in_axes=(0, 1, 1, 1), out_axes=(1, 1))
            hs2, lo = step(st, c["hs"][j], x, ctx[j])
            hs.append(hs2)  # a stopped kernel's state is never read again
            logits.append(lo)
        score = jnp.concatenate(logits, 1)
        if avoid_visited:
            nb = jnp.clip(pos[:, :, None, :] + mv[None, None], 0, lim)
            score = score - 1e4 * c["vis"][bi[..., None], ki[..., None], nb[..., 0], nb[..., 1]].astype(jnp.float32)
        a = jnp.argmax(jnp.where(lg, score, neg), -1)
        stuck = ~jnp.any(lg, -1)
        move = live & ~stuck
        pos2 = jnp.where(move[..., None], jnp.clip(pos + mv[a], 0, lim), pos)
        t2 = t + move.astype(jnp.int32)
        diag = c["diag"] + (move & diag_move[a]).astype(jnp.int32)
        path = c["path"].at[bi, ki, t2].set(pos2.astype(jnp.int16))
        old = c["vis"][bi, ki, pos2[..., 0], pos2[..., 1]]
        vis = c["vis"].at[bi, ki, pos2[..., 0], pos2[..., 1]].set(
            jnp.where(move, jnp.minimum(old.astype(jnp.int32) + 1, 255), old).astype(jnp.uint8))
        revisit = move & (old.astype(jnp.int32) + 1 >= stuck_visits)
        now = jnp.where(stuck, STOP_STUCK, jnp.where(jnp.all(pos2 == goal[:, None], -1), STOP_GOAL,
                                                      jnp.where(revisit, STOP_REVISIT, jnp.where(t2 >= max_steps, STOP_CAP, 0))))
        stop2 = jnp.where(live, now, stop)
        out = {"pos": pos2, "hs": tuple(hs), "path": path, "vis": vis, "stop": stop2, "t": t2, "diag": diag}
        length = _bag_length(out)
        best = jnp.min(jnp.where(stop2 == STOP_GOAL, length, jnp.inf), 1, keepdims=True)
        out["stop"] = jnp.where((stop2 == 0) & (length >= best), STOP_PRUNED, stop2)
        return out

    return jax.lax.while_loop(cond, body, carry)


@partial(jax.jit, static_argnames=("order",))
def _bag_finish(carry, goal, *, order):
    """Bagging's choice (:func:`select_kernel`, over the kernels in their given order) and
    the chosen kernel's rollout: ``(path, path_len, visited, steps, stop, kernel)``."""
    inv = np.argsort(np.asarray(order))  # given kernel i sits in internal slot inv[i]
    b = goal.shape[0]
    rows = jnp.arange(b)
    t, stop = carry["t"], carry["stop"]
    last = carry["path"][rows[:, None], jnp.arange(t.shape[1])[None], t].astype(jnp.int32)  # [B, K, 2]
    left = jnp.linalg.norm((last - goal[:, None]).astype(jnp.float32), axis=-1)
    length = _bag_length(carry)
    k = select_kernel((stop == STOP_GOAL).T[inv], length.T[inv], left.T[inv])
    slot = jnp.asarray(inv)[k]
    n = t[rows, slot] + 1
    path = carry["path"][rows, slot].astype(jnp.int32)
    path = jnp.where((jnp.arange(path.shape[1]) < n[:, None])[..., None], path, path[rows, n - 1][:, None])
    return path, n, jnp.any(carry["vis"] > 0, 1), jnp.sum(t, 1), stop[rows, slot], k


@partial(jax.jit, static_argnames=("shape",))
def erase_loops(path, path_len, *, shape):
    """Chronological loop erasure of grid paths: each cycle the path closes (a cell entered
    again) is cut out, so every cell appears once. The result goes from the first to the last
    cell by moves of the path itself (each cell's last visit is followed by the move the path
    made from there).

    Args:
      path: ``int32[B, T, 2]`` cells (rows, cols) of maps of spatial ``shape``; path_len:
        ``int32[B]`` cells used.

    Returns:
      ``(path int32[B, T, 2], path_len int32[B])``, padded with the last cell.
    """
    b, t = path.shape[:2]
    rows = jnp.arange(b)
    cell = path[..., 0] * shape[1] + path[..., 1]
    used = jnp.arange(t)[None] < path_len[:, None]
    last = jnp.full((b, shape[0] * shape[1]), -1, jnp.int32).at[rows[:, None], jnp.where(used, cell, shape[0] * shape[1])].max(
        jnp.broadcast_to(jnp.arange(t, dtype=jnp.int32), (b, t)), mode="drop")
    i0 = last[rows, cell[:, 0]]

    def cond(c):
        return jnp.any(c[0] < path_len - 1)

    def body(c):
        i, k, out = c
        go = i < path_len - 1
        j = jnp.where(go, last[rows, cell[rows, jnp.minimum(i + 1, t - 1)]], i)
        k2 = k + go.astype(jnp.int32)
        return j, k2, out.at[rows, k2].set(path[rows, j])

    _, k, out = jax.lax.while_loop(cond, body, (i0, jnp.zeros(b, jnp.int32), jnp.broadcast_to(path[:, :1], path.shape)))
    return jnp.where((jnp.arange(t) <= k[:, None])[..., None], out, out[rows, k][:, None]), k + 1


def rollout(model, occupancy, start, goal, *, movement: MovementModel, max_steps: int, ray_clip: float = 16.0,
            avoid_visited: bool = True, stuck_visits: int = 5):
    """Batched rollout of a sequence policy (one compiled ``while_loop`` for the batch).

    Args:
      model: an :class:`pbjax.nets.OnlineLSTM` / :class:`pbjax.nets.CAELSTM` (any module with
        ``initial_state``, ``context`` and ``step``).
      occupancy: ``bool[B, H, W]``; start, goal: ``int32[B, 2]``.
      movement: the model's movement model (its moves index the logits).
      max_steps: static step cap.
      ray_clip: the feature clip the model was trained with (``config.ray_clip``).
      avoid_visited: prefer legal moves into cells entered fewer times (see the module docstring).
      stuck_visits: stop when a cell is entered this many times (>= 2).

    Returns:
      ``(path int32[B, max_steps + 1, 2], path_len int32[B], visited bool[B, H, W],
      steps int32[B], stop int32[B])``; every problem's path, whatever its ``stop``.
    """
    graphdef, state = nnx.split(model)
    return _rollout(graphdef, state, jnp.asarray(occupancy, bool), jnp.asarray(start, jnp.int32), jnp.asarray(goal, jnp.int32),
                    max_steps=int(max_steps), movement=as_movement(movement).resolve(2), ray_clip=float(ray_clip),
                    avoid_visited=bool(avoid_visited), stuck_visits=int(stuck_visits))


class LSTMPlanner:
    """A sequence network behind the planner interface.

    Args:
      name: planner name.
      models: one model, or a list of models (bagging kernels; architectures may differ, the
        movement model may not).
      config: the :class:`pbjax.nets.NetworkConfig` of the model, or for a list of models
        one config or a list of one per model.
      max_steps: fixed step cap; default ``ceil(max_steps_factor * (H + W))``.
      max_steps_factor: default the (first) config's ``max_steps_factor``.
      batch_size: most problems per compiled call (also bounded by :data:`CELL_BUDGET` cells).
      avoid_visited, stuck_visits: see :func:`rollout`.
      erase_loops: return the rollout's path with its loops cut out (:func:`erase_loops`);
        ``visited``, ``expansions`` and the trace stay the rollout's.
      trace: record the rollout in extras.
    """

    def __init__(self, name, models, config, *, max_steps=None, max_steps_factor=None, batch_size: int = 1024,
                 avoid_visited: bool = True, stuck_visits: int = 5, erase_loops: bool = False, trace: bool = False):
        from pbjax.nets import NetworkConfig

        self.stacked = isinstance(models, (list, tuple))
        configs = list(config) if isinstance(config, (list, tuple)) else [config] * (len(models) if self.stacked else 1)
        for c in configs:
            if not isinstance(c, NetworkConfig):
                raise TypeError(f"config: expected a pbjax.nets.NetworkConfig, got {type(c).__name__}")
        if max_steps is not None and int(max_steps) < 1:
            raise ValueError(f"max_steps: must be >= 1, got {max_steps}")
        if max_steps_factor is not None and not float(max_steps_factor) > 0:
            raise ValueError(f"max_steps_factor: must be > 0, got {max_steps_factor}")
        if int(batch_size) < 1:
            raise ValueError(f"batch_size: must be >= 1, got {batch_size}")
        if int(stuck_visits) < 2 or int(stuck_visits) > 255:
            raise ValueError(f"stuck_visits: must be in 2..255, got {stuck_visits}")
        self.name = name
        self.config = configs[0] if configs else config
        self.movement = self.config.movement if configs else None
        self.max_steps = None if max_steps is None else int(max_steps)
        self.max_steps_factor = float(self.config.max_steps_factor if max_steps_factor is None else max_steps_factor)
        self.batch_size = int(batch_size)
        self.avoid_visited = bool(avoid_visited)
        self.stuck_visits = int(stuck_visits)
        self.erase_loops = bool(erase_loops)
        self.trace = bool(trace_option(trace))
        if self.stacked:
            if not models:
                raise ValueError("models: bagging needs at least one kernel")
            if len(configs) != len(models):
                raise ValueError(f"config: {len(configs)} configs for {len(models)} models")
            moves = {c.movement for c in configs}
            if len(moves) > 1:
                raise ValueError(f"config: bagging kernels must share one movement model, got {sorted(map(str, moves))}")
            self._graphdefs, self._states, self._clips, self._order = _kernel_groups(models, configs)
            self.n_kernels = len(models)
        else:
            self._graphdef, self._state = nnx.split(models)
            self.n_kernels = 1

    def cap(self, shape) -> int:
        """The step cap for maps of spatial ``shape``."""
        return self.max_steps if self.max_steps is not None else int(math.ceil(self.max_steps_factor * sum(shape)))

    def stages(self, shape, batch: int) -> tuple[list, list]:
        """Bagging's rollout schedule: ``(ends, sizes)``. Stage ``i`` advances the problems
        still running until step ``ends[i]``, ``sizes[i]`` problems per compiled call:
        the whole batch first (in chunks of ``batch``), then the few problems left, gathered
        into ever smaller calls (a call's cost is its batch's, however few still run)."""
        cap, span = self.cap(shape), int(sum(shape))
        sizes = [batch]
        while len(sizes) < 4 and sizes[-1] // 4 >= 1:
            sizes.append(sizes[-1] // 4)
        ends = [e for e in (2 * span, 4 * span, 8 * span) if e < cap][: len(sizes) - 1] + [cap]
        return ends, sizes[: len(ends)]

    def plan(self, key: jax.Array, problems: Problems) -> PlanResult:
        """Rolls the policy out for every problem (``key`` is unused: greedy)."""
        del key
        if problems.ndim != 2:
            raise ValueError(f"problems: planner {self.name!r} handles 2D maps only, got {problems.ndim}D")
        b = problems.batch_size
        bs = even_chunk(b, max(1, min(self.batch_size, CELL_BUDGET // max(1, math.prod(problems.shape) * self.n_kernels))))
        cat = self._bagging(problems, bs) if self.stacked else self._single(problems, bs)
        path, n, vis, steps, stop = cat[:5]
        extras = {"stop": stop.astype(jnp.int32)}
        if self.stacked:
            extras["kernel"] = cat[5]
        if self.trace:
            extras |= {"trace_points": path.astype(jnp.float32), "trace_len": n.astype(jnp.int32)}
        if self.erase_loops:
            path, n = erase_loops(path.astype(jnp.int32), n.astype(jnp.int32), shape=tuple(problems.shape))
        return PlanResult(path=path.astype(jnp.float32), path_len=n.astype(jnp.int32), visited=vis,
                          expansions=steps.astype(jnp.int32), extras=extras)

    def _single(self, problems, bs):
        opts = dict(max_steps=self.cap(problems.shape), movement=self.movement, ray_clip=float(self.config.model.ray_clip),
                    avoid_visited=self.avoid_visited, stuck_visits=self.stuck_visits)
        outs = []
        for lo in range(0, problems.batch_size, bs):
            idx = _padded(np.arange(lo, min(lo + bs, problems.batch_size)), bs)  # one compile serves the whole batch
            out = _rollout(self._graphdef, self._state, problems.occupancy[idx], problems.start[idx], problems.goal[idx], **opts)
            outs.append([o[: min(bs, problems.batch_size - lo)] for o in out])
        return [jnp.concatenate([o[i] for o in outs]) for i in range(len(outs[0]))]

    def _bagging(self, problems, bs):
        b = problems.batch_size
        rows = _padded(np.arange(b), -(-b // bs) * bs)  # problem of each row: chunks of bs, the last padded
        occ, start, goal = problems.occupancy[rows], problems.start[rows], problems.goal[rows]
        cap = self.cap(problems.shape)
        ends, sizes = self.stages(problems.shape, bs)
        opts = dict(clips=self._clips, max_steps=cap, movement=self.movement, avoid_visited=self.avoid_visited,
                    stuck_visits=self.stuck_visits)
        carry = _bag_init(self._graphdefs, self._states, start, goal, occ, max_steps=cap)
        run = np.arange(len(rows))
        for end, size in zip(ends, sizes):
            for lo in range(0, len(run), size):
                idx = jnp.asarray(_padded(run[lo : lo + size], size), jnp.int32)
                carry = _bag_stage(self._graphdefs, self._states, carry, occ, goal, idx, jnp.int32(end), **opts)
            run = np.flatnonzero(np.asarray(jnp.any(carry["stop"][:b] == 0, 1)))  # the problems still running
        return [o[:b] for o in _bag_finish(carry, goal, order=self._order)]


def _padded(idx, size):
    """``idx`` padded to ``size`` entries by repeating its first (a padded call's shape is the batch's)."""
    return np.concatenate([idx, np.repeat(idx[:1], size - len(idx))])


BaggingLSTMPlanner = LSTMPlanner  # the same class, made with a list of kernels


def _load(name: str, checkpoint, config, init_seed, movement):
    return load_model(name, checkpoint, config, init_seed, movement, train_hint="experiments/train_lstm_wpn_mpnet.py")


def _single(name: str, checkpoint, config, init_seed, movement, **options) -> LSTMPlanner:
    """The planner of one network ``name`` (shipped weights, a checkpoint or untrained)."""
    model, net = _load(name, checkpoint, config, init_seed, movement)
    return LSTMPlanner(name, model, net, **options)


@register("online_lstm", family="learned", backend="jax", dims=(2,))
def make_online_lstm(checkpoint=None, config=None, init_seed=None, max_steps=None, batch_size=1024, movement=None,
                     avoid_visited=True, stuck_visits=5, trace=False):
    """PathBench's Online LSTM: a 2-layer LSTM over local features, one move per step."""
    return _single("online_lstm", checkpoint, config, init_seed, movement, max_steps=max_steps, batch_size=batch_size,
                   avoid_visited=avoid_visited, stuck_visits=stuck_visits, trace=trace)


@register("cae_lstm", family="learned", backend="jax", dims=(2,))
def make_cae_lstm(checkpoint=None, config=None, init_seed=None, max_steps=None, batch_size=1024, movement=None,
                  avoid_visited=True, stuck_visits=5, trace=False):
    """PathBench's CAE-LSTM: the Online LSTM with a map autoencoder's code at every step."""
    return _single("cae_lstm", checkpoint, config, init_seed, movement, max_steps=max_steps, batch_size=batch_size,
                   avoid_visited=avoid_visited, stuck_visits=stuck_visits, trace=trace)


def _kernel_paths(folder: Path) -> list:
    spec = folder / "kernels.json"
    if not spec.is_file():
        raise FileNotFoundError(f"planner 'bagging_lstm': {str(spec)!r} (the list of kernel folders) not found")
    try:
        names = json.loads(spec.read_text())["kernels"]
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{spec}: expected {{\"kernels\": [folder, ...]}} ({e})") from None
    return [folder / k for k in names]


#: bagging's step cap per ``H + W`` and revisit limit (see the module docstring)
BAGGING_STEPS_FACTOR, BAGGING_STUCK_VISITS = 16.0, 10


def _kernel_name(checkpoint) -> str:
    """The model name saved with a kernel (``online_lstm`` or ``cae_lstm``)."""
    from pbjax.nets import model_dir

    spec = Path(model_dir(checkpoint)) / "config.json"
    try:
        name = json.loads(spec.read_text())["config"]["model"]["name"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"checkpoints: {str(spec)!r} is no saved model ({e})") from None
    if name not in ("online_lstm", "cae_lstm"):
        raise ValueError(f"checkpoints: {str(spec)!r} holds a {name!r} model; bagging kernels are online_lstm or cae_lstm")
    return name


@register("bagging_lstm", family="learned", backend="jax", dims=(2,))
def make_bagging_lstm(checkpoints=None, init_seeds=None, max_steps=None, max_steps_factor=BAGGING_STEPS_FACTOR, batch_size=1024,
                      movement=None, avoid_visited=True, stuck_visits=BAGGING_STUCK_VISITS, erase_loops=True, trace=False):
    """PathBench's Bagging LSTM: several LSTM kernels rolled out together; per problem the
    shortest path among those that reached the goal, else the one ending closest to it.

    Args:
      checkpoints: saved ``online_lstm`` / ``cae_lstm`` models (folders or training workdirs),
        or a folder with a ``kernels.json`` listing them; default the shipped kernels.
      init_seeds: untrained Online LSTM kernels from these seeds instead (tests).
      max_steps_factor: the step cap per ``H + W`` (default 16: a lost kernel keeps exploring).
      stuck_visits: stop a kernel when it enters a cell this many times (default 10).
      erase_loops: return the chosen rollout with its loops cut out (default; the trace is the
        rollout itself).
    """
    if init_seeds is not None:
        loaded = [_load("online_lstm", None, None, int(s), movement) for s in init_seeds]
    else:
        if checkpoints is None:
            checkpoints = shipped_weights("bagging_lstm")
        if isinstance(checkpoints, (str, Path)):
            checkpoints = _kernel_paths(Path(checkpoints))
        loaded = [_load(_kernel_name(c), c, None, None, movement) for c in checkpoints]
    return LSTMPlanner("bagging_lstm", [m for m, _ in loaded], [n for _, n in loaded], max_steps=max_steps,
                       max_steps_factor=max_steps_factor, batch_size=batch_size, avoid_visited=avoid_visited,
                       stuck_visits=stuck_visits, erase_loops=erase_loops, trace=trace)
