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

``bagging_lstm`` rolls several Online LSTM kernels (trained on other data or seeds) out
together, in the same compiled call (the kernels' parameters stacked and ``vmap``-ed), and
returns for each problem, among the kernels whose rollout reached the goal, the one with the
shortest path; when none reached it, the one whose last cell is closest to the goal (straight
line). Reaching the goal, path length and the distance to the goal are what the agent itself
observes (it knows where the goal is), so the choice uses no oracle.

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
from pbjax.planners.learned import load_model, shipped_weights
from pbjax.planners.registry import register
from pbjax.planners.trace import trace_option
from pbjax.types import PlanResult, Problems

__all__ = ["rollout", "select_kernel", "LSTMPlanner", "BaggingLSTMPlanner", "STOP_GOAL", "STOP_CAP", "STOP_STUCK", "STOP_REVISIT",
           "CELL_BUDGET"]

STOP_GOAL, STOP_CAP, STOP_STUCK, STOP_REVISIT = 1, 3, 4, 5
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


def _path_length(path, n):
    seg = jnp.linalg.norm(jnp.diff(path.astype(jnp.float32), axis=-2), axis=-1)
    valid = jnp.arange(seg.shape[-1]) < (n[..., None] - 1)
    return jnp.sum(jnp.where(valid, seg, 0.0), -1)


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


@partial(jax.jit, static_argnames=("max_steps", "movement", "ray_clip", "avoid_visited", "stuck_visits", "stacked"))
def _rollout(graphdef, state, occ, start, goal, *, max_steps, movement, ray_clip, avoid_visited, stuck_visits, stacked):
    rays, legal = _tables(occ, movement, ray_clip)
    run = partial(_one_kernel, max_steps=max_steps, movement=movement, ray_clip=ray_clip, avoid_visited=avoid_visited,
                  stuck_visits=stuck_visits)
    if not stacked:
        return run(graphdef, state, occ, rays, legal, start, goal)
    path, n, vis, t, stop = jax.vmap(run, in_axes=(None, 0, None, None, None, None, None))(graphdef, state, occ, rays, legal, start, goal)
    rows = jnp.arange(occ.shape[0])
    last = jnp.take_along_axis(path, (n - 1)[..., None, None], axis=2)[:, :, 0]  # [K, B, 2]
    k = select_kernel(stop == STOP_GOAL, _path_length(path, n), jnp.linalg.norm((last - goal[None]).astype(jnp.float32), axis=-1))
    pick = lambda a: a[k, rows]  # noqa: E731
    return pick(path), pick(n), jnp.any(vis, 0), jnp.sum(t, 0), pick(stop), k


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
                    avoid_visited=bool(avoid_visited), stuck_visits=int(stuck_visits), stacked=False)


class LSTMPlanner:
    """A sequence network behind the planner interface.

    Args:
      name: planner name.
      models: one model, or a list of same-architecture models (bagging kernels).
      config: the :class:`pbjax.nets.NetworkConfig` of the (first) model.
      max_steps: fixed step cap; default ``ceil(config.max_steps_factor * (H + W))``.
      batch_size: most problems per compiled call (also bounded by :data:`CELL_BUDGET` cells).
      avoid_visited, stuck_visits: see :func:`rollout`.
      trace: record the rollout in extras.
    """

    def __init__(self, name, models, config, *, max_steps=None, batch_size: int = 1024, avoid_visited: bool = True,
                 stuck_visits: int = 5, trace: bool = False):
        from pbjax.nets import NetworkConfig

        if not isinstance(config, NetworkConfig):
            raise TypeError(f"config: expected a pbjax.nets.NetworkConfig, got {type(config).__name__}")
        if max_steps is not None and int(max_steps) < 1:
            raise ValueError(f"max_steps: must be >= 1, got {max_steps}")
        if int(batch_size) < 1:
            raise ValueError(f"batch_size: must be >= 1, got {batch_size}")
        if int(stuck_visits) < 2 or int(stuck_visits) > 255:
            raise ValueError(f"stuck_visits: must be in 2..255, got {stuck_visits}")
        self.name = name
        self.config = config
        self.movement = config.movement
        self.max_steps = None if max_steps is None else int(max_steps)
        self.batch_size = int(batch_size)
        self.avoid_visited = bool(avoid_visited)
        self.stuck_visits = int(stuck_visits)
        self.trace = bool(trace_option(trace))
        self.stacked = isinstance(models, (list, tuple))
        if self.stacked:
            if not models:
                raise ValueError("models: bagging needs at least one kernel")
            splits = [nnx.split(m) for m in models]
            self._graphdef = splits[0][0]
            self._state = jax.tree.map(lambda *a: jnp.stack(a), *[s for _, s in splits])
            self.n_kernels = len(models)
        else:
            self._graphdef, self._state = nnx.split(models)
            self.n_kernels = 1

    def cap(self, shape) -> int:
        """The step cap for maps of spatial ``shape``."""
        return self.max_steps if self.max_steps is not None else int(math.ceil(self.config.max_steps_factor * sum(shape)))

    def plan(self, key: jax.Array, problems: Problems) -> PlanResult:
        """Rolls the policy out for every problem (``key`` is unused: greedy)."""
        del key
        if problems.ndim != 2:
            raise ValueError(f"problems: planner {self.name!r} handles 2D maps only, got {problems.ndim}D")
        b = problems.batch_size
        bs = max(1, min(self.batch_size, b, CELL_BUDGET // max(1, math.prod(problems.shape))))
        opts = dict(max_steps=self.cap(problems.shape), movement=self.movement, ray_clip=float(self.config.model.ray_clip),
                    avoid_visited=self.avoid_visited, stuck_visits=self.stuck_visits, stacked=self.stacked)
        outs = []
        for lo in range(0, b, bs):
            chunk = problems[lo : lo + bs]
            occ, start, goal = chunk.occupancy, chunk.start, chunk.goal
            n = occ.shape[0]
            if n < bs:  # pad the last chunk so one compile serves the whole batch
                pad = lambda a: jnp.concatenate([a, jnp.repeat(a[:1], bs - n, 0)])  # noqa: E731
                occ, start, goal = pad(occ), pad(start), pad(goal)
            out = _rollout(self._graphdef, self._state, occ, start, goal, **opts)
            outs.append([o[:n] for o in out])
        cat = [jnp.concatenate([o[i] for o in outs]) for i in range(len(outs[0]))]
        path, n, vis, steps, stop = cat[:5]
        extras = {"stop": stop.astype(jnp.int32)}
        if self.stacked:
            extras["kernel"] = cat[5]
        if self.trace:
            extras |= {"trace_points": path.astype(jnp.float32), "trace_len": n.astype(jnp.int32)}
        return PlanResult(path=path.astype(jnp.float32), path_len=n.astype(jnp.int32), visited=vis,
                          expansions=steps.astype(jnp.int32), extras=extras)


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


@register("bagging_lstm", family="learned", backend="jax", dims=(2,))
def make_bagging_lstm(checkpoints=None, init_seeds=None, max_steps=None, batch_size=1024, movement=None, avoid_visited=True,
                      stuck_visits=5, trace=False):
    """PathBench's Bagging LSTM: several Online LSTM kernels rolled out together; per problem
    the shortest path among those that reached the goal, else the one ending closest to it.

    Args:
      checkpoints: saved ``online_lstm`` models (folders or training workdirs), or a folder with
        a ``kernels.json`` listing them; default the shipped kernels.
      init_seeds: untrained kernels from these seeds instead (tests).
    """
    if init_seeds is not None:
        loaded = [_load("online_lstm", None, None, int(s), movement) for s in init_seeds]
    else:
        if checkpoints is None:
            checkpoints = shipped_weights("bagging_lstm")
        if isinstance(checkpoints, (str, Path)):
            checkpoints = _kernel_paths(Path(checkpoints))
        loaded = [_load("online_lstm", c, None, None, movement) for c in checkpoints]
    nets = {json.dumps(n.model.architecture(), sort_keys=True) for _, n in loaded}
    if len(nets) > 1:
        raise ValueError(f"checkpoints: bagging kernels must share one architecture, got {sorted(nets)}")
    return LSTMPlanner("bagging_lstm", [m for m, _ in loaded], loaded[0][1], max_steps=max_steps, batch_size=batch_size,
                       avoid_visited=avoid_visited, stuck_visits=stuck_visits, trace=trace)
