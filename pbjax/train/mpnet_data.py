"""MPNet's training data and training recipe.

**Targets.** For each generated map, the optimal grid path (the batched A* of
``make("astar")``, exact under the MovingAI model) is reduced to its turning points, then
contracted by the planner's own lazy vertex contraction (:func:`pbjax.planners.mpnet.contract`,
eval's supercover rule): what is left is a short any-angle path whose vertices sit at the
obstacle corners the optimal path bends around. Segments longer than ``max_step`` cells are cut
into equal pieces, so every target is at most ``max_step`` away. Every grid cell of the path
as a target would teach one-cell steps (many network calls, each error compounding); the
turning points alone would ask for jumps across the whole map.

**Pairs.** MPNet's planner is asked for the next point from the end of one path towards the
end of the other, in both directions, so a sample is ``(x = w_t, g = w_j) -> w_{t+1}`` for
waypoints ``t < j`` of the path or of the reversed path (a part of an optimal path is
optimal); ``g`` is the path's last waypoint in half of the samples. ``pairs`` samples per map
(drawn with a numpy generator seeded from the key), held with a mask.

**Training.** Encoder and planner end to end (the paper trains the encoder first as a
contractive autoencoder of the point cloud; with the pooled encoder of
:mod:`pbjax.nets.mpnet` the joint loss trains it directly), mean squared error of the
predicted point (in units of the model's ``scale``), dropout on, a fresh point cloud of every
map at every step (its jitter and sampling are augmentation), Adam with a cosine schedule.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["mpnet_targets", "sample_pairs", "mpnet_dataset", "add_waypoint_samples", "WAYPOINT_KEYS", "train_mpnet", "train_shipped", "shipped_config", "CPU_PRESET", "GPU_PRESET", "SHIPPED_SEED"]

CPU_PRESET = dict(n_maps=2000, val_maps=150, pairs=64, epochs=10, batch_maps=32, lr=1e-3, max_step=6.0)
GPU_PRESET = dict(n_maps=20000, val_maps=500, pairs=32, epochs=40, batch_maps=64, lr=1e-3, max_step=6.0)


def _turning(cells: np.ndarray) -> np.ndarray:
    if len(cells) <= 2:
        return cells
    d = np.diff(cells, axis=0)
    turn = np.any(d[1:] != d[:-1], axis=1)
    return np.concatenate([cells[:1], cells[1:-1][turn], cells[-1:]])


def mpnet_targets(problems, *, max_step: float = 6.0, buffer: int = 128):
    """The waypoint sequences MPNet learns from (module docstring), one per problem.

    Args:
      problems: 2D :class:`pbjax.Problems` (solvable).
      max_step: longest step between consecutive waypoints, in cells (> 0).
      buffer: points the contraction holds (turning points beyond it: the problem is skipped).

    Returns:
      a list of ``float32[m, 2]`` arrays (start ... goal), ``None`` for a problem without a path.
    """
    from pbjax.grid.supercover import crossing_cap, segment_tables
    from pbjax.planners import make
    from pbjax.planners.mpnet import contract

    if not max_step > 0:
        raise ValueError(f"max_step: expected a number of cells > 0, got {max_step!r}")
    if problems.ndim != 2:
        raise ValueError(f"problems: MPNet targets are 2D, got {problems.ndim}D maps")
    res = make("astar").plan(jax.random.key(0), problems)
    paths, lens = np.asarray(res.path), np.asarray(res.path_len)
    B = problems.batch_size
    turns = [None if lens[i] == 0 else _turning(paths[i, : lens[i]].astype(np.float32)) for i in range(B)]
    buf = np.zeros((B, buffer, 2), np.float32)
    n = np.zeros(B, np.int32)
    for i, t in enumerate(turns):
        if t is not None and len(t) <= buffer:
            buf[i, : len(t)], buf[i, len(t) :], n[i] = t, t[-1], len(t)
        else:
            buf[i], n[i] = np.asarray(problems.start[i], np.float32), 1
    cap = crossing_cap(math.hypot(*problems.shape))
    fn = jax.jit(jax.vmap(lambda o, p, m: contract(segment_tables(o), p, m, cap=cap)))
    out = []
    occ = problems.occupancy
    for lo in range(0, B, 256):
        sl = slice(lo, lo + 256)
        p, m = jax.device_get(fn(occ[sl], jnp.asarray(buf[sl]), jnp.asarray(n[sl])))
        for j in range(len(m)):
            i = lo + j
            if turns[i] is None or len(turns[i]) > buffer:
                out.append(None)
                continue
            w = p[j, : m[j]]
            pts = [w[0]]
            for a, b in zip(w[:-1], w[1:]):
                k = max(1, int(math.ceil(np.linalg.norm(b - a) / max_step - 1e-6)))
                pts.extend(a + (b - a) * (s / k) for s in range(1, k + 1))
            out.append(np.asarray(pts, np.float32))
    return out


def sample_pairs(targets, pairs: int, rng: np.random.Generator):
    """``pairs`` training samples per waypoint sequence (:func:`mpnet_targets`): a random
    direction (the sequence or its reverse), a point ``x`` on it, a later point ``g`` (the end
    half the time) and ``y`` the point after ``x``. Returns ``x, g, y float32[N, pairs, 2]``
    and ``mask bool[N, pairs]`` (False for a problem without a sequence)."""
    x = np.zeros((len(targets), pairs, 2), np.float32)
    g, y = x.copy(), x.copy()
    mask = np.zeros((len(targets), pairs), bool)
    for i, w in enumerate(targets):
        if w is None or len(w) < 2:
            continue
        m = len(w)
        for s in range(pairs):
            ww = w if rng.random() < 0.5 else w[::-1]
            t = int(rng.integers(0, m - 1))
            j = m - 1 if rng.random() < 0.5 else int(rng.integers(t + 1, m))
            x[i, s], g[i, s], y[i, s] = ww[t], ww[j], ww[t + 1]
        mask[i] = True
    return x, g, y, mask


def mpnet_dataset(key, n_maps: int, *, families=("uniform", "block", "house"), shape=(64, 64), pairs: int = 32,
                  max_step: float = 6.0):
    """Maps and ``(x, g) -> y`` samples for MPNet (module docstring).

    ``n_maps`` maps per family, generated from ``key`` (a PRNG key). Returns a dict of numpy
    arrays: ``occupancy bool[N, H, W]``, ``x, g, y float32[N, pairs, 2]``, ``mask bool[N, pairs]``,
    and ``family`` (``int32[N]``, the index in ``families``).
    """
    from pbjax.maps import generate

    if int(n_maps) < 1:
        raise ValueError(f"n_maps: expected >= 1, got {n_maps!r}")
    if int(pairs) < 1:
        raise ValueError(f"pairs: expected >= 1, got {pairs!r}")
    seed = int(jax.random.randint(jax.random.fold_in(key, 99), (), 0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    occs, xs, gs, ys, masks, fam = [], [], [], [], [], []
    for f, family in enumerate(families):
        p = generate(family, jax.random.fold_in(key, f), int(n_maps), shape=tuple(shape), min_distance=0.25 * min(shape))
        targets = mpnet_targets(p, max_step=max_step)
        occs.append(np.asarray(p.occupancy))
        x, g, y, mask = sample_pairs(targets, pairs, rng)
        xs.append(x), gs.append(g), ys.append(y), masks.append(mask), fam.append(np.full(len(targets), f, np.int32))
    return dict(occupancy=np.concatenate(occs), x=np.concatenate(xs), g=np.concatenate(gs), y=np.concatenate(ys),
                mask=np.concatenate(masks), family=np.concatenate(fam))


#: The arrays :func:`add_waypoint_samples` adds to a :class:`pbjax.train.Dataset` (MPNet's
#: training task, :class:`pbjax.train.tasks.WaypointTask`).
WAYPOINT_KEYS = ("mp_x", "mp_g", "mp_y", "mp_mask")


def add_waypoint_samples(ds, *, pairs: int = CPU_PRESET["pairs"], max_step: float = CPU_PRESET["max_step"], seed: int = 0):
    """``ds`` with MPNet's samples of each map's own problem (:func:`mpnet_targets` of its
    start and goal, :func:`sample_pairs` drawn with ``numpy``'s generator of ``seed``):
    ``mp_x, mp_g, mp_y float32[N, pairs, 2]``, ``mp_mask bool[N, pairs]``."""
    from pbjax.train.data import Dataset

    targets = mpnet_targets(ds.problems(), max_step=max_step)
    x, g, y, mask = sample_pairs(targets, int(pairs), np.random.default_rng(int(seed)))
    return Dataset({**ds.arrays, "mp_x": x, "mp_g": g, "mp_y": y, "mp_mask": mask}, dict(ds.meta), ds.movement)


SHIPPED_SEED = 2026  #: the key of the shipped model's run: ``jax.random.key(SHIPPED_SEED)``


def shipped_config():
    """The shipped model's network: the defaults with an 11 x 11 local window."""
    from pbjax.nets.mpnet import MPNetConfig

    return MPNetConfig(patch=11)


def train_shipped(out_dir, *, preset: str = "cpu", ship: bool = False, log=print) -> dict:
    """Trains the shipped model's recipe (``train_mpnet`` with :func:`shipped_config`, key
    :data:`SHIPPED_SEED`, ``preset``) into ``out_dir``; returns the history. ``ship``: then
    replaces ``pbjax/nets/weights/mpnet/`` (what ``make("mpnet")`` loads) with it."""
    import shutil

    from pbjax.planners.learned import ship_weights

    _, hist = train_mpnet(jax.random.key(SHIPPED_SEED), out_dir, config=shipped_config(), preset=preset, log=log)
    if ship:
        dest = ship_weights("mpnet", lambda d: shutil.copytree(Path(out_dir), d))
        log(f"mpnet: shipped {str(dest)!r}")
    return hist


def _loss_fn(model, pts, x, g, y, mask, key, occ):
    pred = model(pts, x, g, key, occ if model.patch else None)
    err = jnp.sum(((pred - y) / model.scale) ** 2, -1)
    return jnp.sum(jnp.where(mask, err, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def train_mpnet(key, out_dir=None, *, config=None, data=None, val=None, n_maps=None, val_maps=None, pairs=None, epochs=None,
                batch_maps=None, lr=None, max_step=None, preset: str = "cpu", log=print):
    """Trains MPNet (module docstring); returns ``(model, history)``.

    Args:
      key: PRNG key (data, initialisation, point clouds, dropout, batch order).
      out_dir: where to save the model with the lowest validation loss
        (:func:`pbjax.nets.save_network`; ``make("mpnet", checkpoint=out_dir)`` loads it) and
        ``history.json``; None saves nothing.
      config: :class:`pbjax.nets.mpnet.MPNetConfig` (default: its defaults).
      data, val: datasets of :func:`mpnet_dataset` (default: generated from ``key``, ``n_maps`` /
        ``val_maps`` maps per family).
      preset: ``"cpu"`` or ``"gpu"`` (:data:`CPU_PRESET`, :data:`GPU_PRESET`); explicit arguments win.

    ``history``: per epoch ``train_loss``, ``val_loss``, ``seconds``; ``total_seconds`` covers the
    data and the training.
    """
    import optax
    from flax import nnx

    from pbjax.maps.pointcloud import to_point_cloud
    from pbjax.nets import build, save_network
    from pbjax.nets.mpnet import MPNetConfig

    presets = {"cpu": CPU_PRESET, "gpu": GPU_PRESET}
    if preset not in presets:
        raise ValueError(f"preset: expected one of {sorted(presets)}, got {preset!r}")
    o = dict(presets[preset])
    for k, v in dict(n_maps=n_maps, val_maps=val_maps, pairs=pairs, epochs=epochs, batch_maps=batch_maps, lr=lr,
                     max_step=max_step).items():
        if v is not None:
            o[k] = v
    for k in ("n_maps", "val_maps", "pairs", "epochs", "batch_maps"):
        if int(o[k]) < 1:
            raise ValueError(f"{k}: expected an int >= 1, got {o[k]!r}")
    cfg = MPNetConfig() if config is None else config
    if not isinstance(cfg, MPNetConfig):
        raise TypeError(f"config: expected a pbjax.nets.mpnet.MPNetConfig, got {cfg!r}")
    t0 = time.perf_counter()
    k_data, k_val, k_init, k_train = jax.random.split(key, 4)
    if data is None:
        data = mpnet_dataset(k_data, o["n_maps"], pairs=o["pairs"], max_step=o["max_step"])
    if val is None:
        val = mpnet_dataset(k_val, o["val_maps"], pairs=o["pairs"], max_step=o["max_step"])
    log(f"mpnet data: {len(data['x'])} train maps, {len(val['x'])} val maps ({time.perf_counter() - t0:.0f} s)")
    model = build(cfg, k_init)
    n = len(data["x"])
    bm = min(int(o["batch_maps"]), n)
    steps_per_epoch = n // bm
    sched = optax.cosine_decay_schedule(float(o["lr"]), steps_per_epoch * int(o["epochs"]), alpha=0.05)
    opt = nnx.Optimizer(model, optax.adam(sched), wrt=nnx.Param)
    npts = cfg.n_points

    @nnx.jit
    def train_step(model, opt, occ, x, g, y, mask, key):
        kp, kd = jax.random.split(key)
        pts = to_point_cloud(kp, occ, npts)
        loss, grads = nnx.value_and_grad(_loss_fn)(model, pts, x, g, y, mask, kd, occ)
        opt.update(model, grads)
        return loss

    @nnx.jit
    def eval_loss(model, occ, x, g, y, mask, key):
        return _loss_fn(model, to_point_cloud(key, occ, npts), x, g, y, mask, None, occ)

    def val_loss():
        tot, cnt = 0.0, 0
        for lo in range(0, len(val["x"]) - bm + 1, bm):
            sl = slice(lo, lo + bm)
            tot += float(eval_loss(model, val["occupancy"][sl], val["x"][sl], val["g"][sl], val["y"][sl], val["mask"][sl],
                                   jax.random.key(lo)))
            cnt += 1
        return tot / max(cnt, 1)

    hist = {"train_loss": [], "val_loss": [], "seconds": [], "options": o, "config": cfg.to_dict()}
    best = math.inf
    seed = int(jax.random.randint(k_train, (), 0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    for ep in range(int(o["epochs"])):
        te = time.perf_counter()
        perm = rng.permutation(n)
        losses = []
        for s in range(steps_per_epoch):
            idx = np.sort(perm[s * bm : (s + 1) * bm])
            losses.append(train_step(model, opt, data["occupancy"][idx], data["x"][idx], data["g"][idx], data["y"][idx],
                                     data["mask"][idx], jax.random.fold_in(k_train, ep * steps_per_epoch + s)))
        tl = float(np.mean(jax.device_get(losses)))
        vl = val_loss()
        hist["train_loss"].append(tl), hist["val_loss"].append(vl), hist["seconds"].append(time.perf_counter() - te)
        log(f"mpnet epoch {ep + 1}/{o['epochs']}: train {tl:.5f} val {vl:.5f} ({hist['seconds'][-1]:.0f} s)")
        if out_dir is not None and vl < best:
            best = vl
            state = nnx.to_pure_dict(nnx.state(model, nnx.Param))
            save_network(Path(out_dir), state, {"model": cfg.to_dict()}, extra={"val_loss": vl, "epoch": ep + 1})
    hist["total_seconds"] = time.perf_counter() - t0
    if out_dir is not None:
        (Path(out_dir) / "history.json").write_text(json.dumps(hist, indent=1))
    return model, hist
