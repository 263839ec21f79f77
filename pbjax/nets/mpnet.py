"""MPNet (Qureshi et al., "Motion Planning Networks", 2019): a point-cloud encoder and a planner MLP.

- **Encoder** (``Enet``): the map's obstacle point cloud (:func:`pbjax.maps.pointcloud.to_point_cloud`,
  ``float[N, 2]`` in cell coordinates) to a latent code ``Z``. The paper's encoder is an MLP
  on the flattened cloud (trained first as a contractive autoencoder); a flattened cloud of
  randomly drawn points has no fixed order, so here each point goes through a shared MLP and
  the features are max-pooled (PointNet), which makes ``Z`` independent of the points' order.
  Trained end to end with the planner.
- **Planner** (``Pnet``): ``(Z, x, g) -> x_next``, an MLP with dropout on every hidden layer;
  dropout stays on at planning time (:meth:`MPNet.step` takes a PRNG key), which makes the
  proposals stochastic, as in the paper. It predicts the step ``x_next - x``.

- **Local window** (``patch > 0``, an extension of the paper's network): the planner also sees
  the ``patch`` x ``patch`` cells of the occupancy grid centred on the cell of ``x`` (cells
  off the map count as blocked), so it can step around the obstacles next to it, which a
  global code of a few dozen numbers cannot locate to the cell. ``patch = 0`` is the paper's
  planner input ``(Z, x, g)``.

Coordinates enter divided by ``scale`` (cells; 64 by default), a constant, so the network
sees the same geometry on any map size. Paths, inputs and outputs are in cell coordinates
(cell centres are integers, ``(row, col)``).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import nnx

from pbjax.nets.config import ModelConfig, init_only
from pbjax.nets.registry import register_model

__all__ = ["MPNet", "MPNetConfig"]


class MPNet(nnx.Module):
    """MPNet's encoder and planner for 2D maps.

    Args:
      latent: size of the code ``Z``.
      enc_hidden: widths of the shared per-point MLP (the last is max-pooled).
      hidden: widths of the planner MLP's hidden layers.
      dropout: dropout rate of the planner's hidden layers (training and planning).
      scale: coordinate scale in cells.
      patch: side of the local occupancy window (odd), 0 for none.
      rngs: ``nnx.Rngs`` for initialisation (keyword).
    """

    def __init__(self, *, latent: int = 64, enc_hidden=(64, 128), hidden=(256, 256, 128), dropout: float = 0.1,
                 scale: float = 64.0, patch: int = 0, rngs: nnx.Rngs):
        self.dropout = float(dropout)
        self.scale = float(scale)
        self.patch = int(patch)
        widths = (2, *enc_hidden)
        self.enc = nnx.List([nnx.Linear(a, b, rngs=rngs) for a, b in zip(widths[:-1], widths[1:])])
        self.enc_out = nnx.Linear(widths[-1], latent, rngs=rngs)
        widths = (latent + 6 + self.patch**2, *hidden)
        self.mlp = nnx.List([nnx.Linear(a, b, rngs=rngs) for a, b in zip(widths[:-1], widths[1:])])
        self.out = nnx.Linear(widths[-1], 2, kernel_init=nnx.initializers.zeros_init(), rngs=rngs)

    def encode(self, points: jax.Array) -> jax.Array:
        """``points: float[..., N, 2]`` (cell coordinates; NaN points, from maps without any
        obstacle, are ignored) -> ``Z: float32[..., latent]``."""
        ok = ~jnp.any(jnp.isnan(points), -1, keepdims=True)
        h = jnp.where(ok, points, 0.0) / self.scale
        for layer in self.enc:
            h = jax.nn.relu(layer(h))
        h = jnp.max(jnp.where(ok, h, 0.0), axis=-2)  # relu features are >= 0: 0 is a neutral fill
        return self.enc_out(h)

    def pad_map(self, occ: jax.Array) -> jax.Array:
        """``occ: bool[..., H, W]`` padded by ``patch // 2`` blocked cells, for :meth:`window`."""
        r = self.patch // 2
        return jnp.pad(occ, [(0, 0)] * (occ.ndim - 2) + [(r, r), (r, r)], constant_values=True)

    def window(self, padded: jax.Array, x: jax.Array) -> jax.Array:
        """The local window of one map (``padded``: :meth:`pad_map` of ``bool[H, W]``) at the
        point ``x: float[2]``: ``float32[patch * patch]``, 1 = blocked."""
        p = self.patch
        h, w = padded.shape[0] - p + 1, padded.shape[1] - p + 1
        c = jnp.floor(x + 0.5).astype(jnp.int32)
        c = jnp.clip(c, jnp.asarray([0, 0]), jnp.asarray([h - 1, w - 1]))
        return jax.lax.dynamic_slice(padded, (c[0], c[1]), (p, p)).astype(jnp.float32).reshape(-1)

    def step(self, z: jax.Array, x: jax.Array, goal: jax.Array, key: jax.Array | None, window: jax.Array | None = None) -> jax.Array:
        """The next point from ``x`` towards ``goal`` (``float[..., 2]`` cells) given ``Z``.

        ``key``: dropout key (one mask per call, drawn for the whole batch), or None for
        no dropout (the mean network). ``window``: the local window at ``x``
        (:meth:`window`, ``float[..., patch**2]``), required when ``patch > 0``."""
        s = self.scale
        parts = [z, x / s, goal / s, (goal - x) / s]
        if self.patch:
            if window is None:
                raise ValueError("window: this MPNet has patch > 0 and needs the local window at x")
            parts.append(window)
        h = jnp.concatenate(parts, -1)
        keys = [None] * len(self.mlp) if key is None else list(jax.random.split(key, len(self.mlp)))
        for layer, k in zip(self.mlp, keys):
            h = jax.nn.relu(layer(h))
            if k is not None and self.dropout > 0:
                keep = jax.random.bernoulli(k, 1.0 - self.dropout, h.shape)
                h = jnp.where(keep, h / (1.0 - self.dropout), 0.0)
        return x + s * self.out(h)

    def __call__(self, points, x, goal, key=None, occupancy=None):
        """``step(encode(points), x, goal, key)`` for one map per row: ``points: [B, N, 2]``,
        ``x, goal: [B, P, 2]`` -> ``[B, P, 2]``; ``occupancy: bool[B, H, W]`` when ``patch > 0``."""
        z = self.encode(points)
        win = None
        if self.patch:
            if occupancy is None:
                raise ValueError("occupancy: this MPNet has patch > 0 and needs the maps")
            win = jax.vmap(lambda o, xs: jax.vmap(lambda q: self.window(o, q))(xs))(self.pad_map(occupancy), x)
        return self.step(jnp.broadcast_to(z[:, None], (*x.shape[:-1], z.shape[-1])), x, goal, key, win)


@dataclasses.dataclass(frozen=True)
class MPNetConfig(ModelConfig):
    """MPNet's config (the :class:`MPNet` arguments).

    ``n_points``: obstacle points sampled per map (the encoder pools them, so any number
    works with the same parameters). ``patch``: the local window's side (0: the paper's
    input).
    """

    name: ClassVar[str] = "mpnet"
    task: ClassVar[str] = "waypoints"  # pbjax.train.tasks.WaypointTask
    latent: int = 64
    enc_hidden: tuple = (64, 128)
    hidden: tuple = (256, 256, 128)
    dropout: float = init_only(0.1)
    scale: float = init_only(64.0)
    n_points: int = init_only(1024)
    patch: int = 0

    def validate(self):
        if self.latent < 1:
            self.bad("latent", "an int >= 1")
        for f in ("enc_hidden", "hidden"):
            v = getattr(self, f)
            if not v or not all(isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in v):
                self.bad(f, "a non-empty tuple of ints >= 1")
        if not 0.0 <= self.dropout < 1.0:
            self.bad("dropout", "a rate in [0, 1)")
        if not self.scale > 0:
            self.bad("scale", "a number > 0")
        if self.n_points < 1:
            self.bad("n_points", "an int >= 1")
        if self.patch < 0 or (self.patch and self.patch % 2 == 0):
            self.bad("patch", "0 or an odd int >= 1")


def _build(config: MPNetConfig, movement, *, rngs):
    del movement  # MPNet's paths are continuous: it scores no grid moves
    return MPNet(latent=config.latent, enc_hidden=tuple(config.enc_hidden), hidden=tuple(config.hidden), dropout=config.dropout,
                 scale=config.scale, patch=config.patch, rngs=rngs)


register_model("mpnet", _build, MPNetConfig)
