"""The LSTM planners' networks (PathBench's Online LSTM and CAE-LSTM).

Both read, at every step of a rollout, the agent's local features
(:func:`pbjax.train.label.sequence_features`: obstacle ray distances, goal direction, distance
and angle, legal moves; normalised), pass them through a linear input layer, a stack of LSTM
cells and a two-layer head to one logit per move of the movement model. CAE-LSTM also feeds
every step the latent code of the whole map from a convolutional autoencoder
(:class:`pbjax.nets.cae.CAE`), trained first on its reconstruction loss and then kept frozen
(``freeze_encoder``, default) while the LSTM trains; the code is standardised per map
(:meth:`CAELSTM.context`).

The recurrence is written for a batch: :meth:`OnlineLSTM.step` advances every problem's state
by one step (what the planner's batched ``while_loop`` calls) and ``__call__`` scans it over a
padded sequence (what training calls).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import nnx

from pbjax.moves import as_movement
from pbjax.nets.cae import CAE
from pbjax.nets.config import ModelConfig, init_only
from pbjax.nets.registry import register_model

__all__ = ["OnlineLSTM", "OnlineLSTMConfig", "CAELSTM", "CAELSTMConfig", "n_step_features", "sequence_feature_vector"]


def sequence_feature_vector(rays, legal, pos, goal, shape, *, ray_clip: float = 16.0) -> jax.Array:
    """The LSTM planners' normalised feature vector from values already gathered at ``pos``.

    Args:
      rays: ``float[..., R]`` obstacle ray distances at the agent's cell (:func:`pbjax.grid.rays.ray_distances`).
      legal: ``bool[..., K]`` legal moves there.
      pos, goal: ``int[..., nd]`` agent and goal cells (broadcast against each other).
      shape: the map's spatial shape (static).
      ray_clip: rays and the near-goal distance are clipped at this many cells and divided by it.

    Returns:
      ``float32[..., F]``, in order: ``min(ray, clip) / clip`` (R); the goal's unit direction
      (nd; 0 at the goal); ``dist / sum(shape)`` and ``min(dist, clip) / clip`` (Euclidean
      distance to the goal); the goal angle over pi (2D ``atan2(d_row, d_col) / pi``; 3D
      azimuth and elevation); the legal-move flags (K). ``F`` =
      :func:`n_step_features`.
    """
    nd = len(shape)
    clip = float(ray_clip)
    diff = (jnp.asarray(goal) - jnp.asarray(pos)).astype(jnp.float32)
    dist = jnp.sqrt(jnp.sum(diff**2, -1, keepdims=True))
    unit = jnp.where(dist > 0, diff / jnp.maximum(dist, 1e-12), 0.0)
    if nd == 2:
        angle = jnp.arctan2(diff[..., 0], diff[..., 1])[..., None]
    else:
        angle = jnp.stack([jnp.arctan2(diff[..., 1], diff[..., 2]),
                           jnp.arctan2(diff[..., 0], jnp.sqrt(diff[..., 1] ** 2 + diff[..., 2] ** 2))], -1)
    r = jnp.minimum(jnp.asarray(rays, jnp.float32), clip) / clip
    unit, dist, angle = (jnp.broadcast_to(a, r.shape[:-1] + a.shape[-1:]) for a in (unit, dist, angle))
    return jnp.concatenate([r, unit, dist / float(sum(shape)), jnp.minimum(dist, clip) / clip, angle / jnp.pi,
                            jnp.asarray(legal, jnp.float32)], -1)


def n_step_features(nd: int, n_moves: int) -> int:
    """Length of :func:`pbjax.train.label.sequence_features`' vector: ``R`` rays (8 / 26),
    the goal's unit direction (``nd``), two distances, the angle(s) (1 in 2D, 2 in 3D) and the
    ``n_moves`` legal-move flags."""
    rays = 3**nd - 1
    return rays + nd + 2 + (1 if nd == 2 else 2) + n_moves


@dataclasses.dataclass(frozen=True)
class OnlineLSTMConfig(ModelConfig):
    """Online LSTM.

    Attributes:
      hidden: width of the input layer and of every LSTM cell.
      layers: number of stacked LSTM cells (PathBench: 2).
      head: width of the head's hidden layer.
      ray_clip: ray distances are clipped at this many cells and divided by it; goal
        distances get one feature clipped the same way (the other is scaled by ``H + W``).
    """

    name: ClassVar[str] = "online_lstm"
    task: ClassVar[str] = "sequence"
    hidden: int = 64
    layers: int = 2
    head: int = 64
    ray_clip: float = init_only(16.0)

    def validate(self):
        for f in ("hidden", "layers", "head"):
            if getattr(self, f) < 1:
                self.bad(f, "an integer >= 1")
        if not self.ray_clip > 0:
            self.bad("ray_clip", "a number > 0")


@dataclasses.dataclass(frozen=True)
class CAELSTMConfig(OnlineLSTMConfig):
    """CAE-LSTM: the Online LSTM's fields and the autoencoder's.

    Attributes:
      cae_size, cae_channels, cae_latent: the autoencoder (:class:`pbjax.nets.cae.CAEConfig`).
      freeze_encoder: no gradient reaches the encoder (it keeps its reconstruction-trained
        weights); False fine-tunes it with the LSTM.
    """

    name: ClassVar[str] = "cae_lstm"
    cae_size: int = 64
    cae_channels: tuple = (16, 32, 32, 32)
    cae_latent: int = 32
    freeze_encoder: bool = init_only(True)

    def validate(self):
        super().validate()
        from pbjax.nets.cae import CAEConfig

        CAEConfig(size=self.cae_size, channels=self.cae_channels, latent=self.cae_latent)


class _Cell(nnx.Module):
    """One LSTM cell: ``(h, c), x -> (h', c')`` with the four gates from one matmul each."""

    def __init__(self, n_in: int, n: int, *, rngs: nnx.Rngs):
        self.wx = nnx.Linear(n_in, 4 * n, rngs=rngs)
        self.wh = nnx.Linear(n, 4 * n, use_bias=False, rngs=rngs)
        # forget-gate bias 1: the state is kept by default at the start of training
        self.wx.bias[...] = self.wx.bias[...].at[n : 2 * n].set(1.0)

    def __call__(self, h, c, x):
        i, f, g, o = jnp.split(self.wx(x) + self.wh(h), 4, axis=-1)
        c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
        return jax.nn.sigmoid(o) * jnp.tanh(c), c


class OnlineLSTM(nnx.Module):
    """Per-step features -> linear + tanh -> ``layers`` LSTM cells -> ReLU MLP -> move logits.

    Args:
      n_features: per-step feature length (:func:`n_step_features`).
      n_moves: moves scored (``movement.moves(nd)``).
      n_context: length of a per-map vector appended to every step's features (CAE-LSTM's
        latent code; 0 here).
      hidden, layers, head: sizes (see :class:`OnlineLSTMConfig`).

    Call: ``model(x: float32[B, T, F], occupancy=None) -> float32[B, T, K]``; the state starts
    at zero. :meth:`step` advances a batch one step.
    """

    def __init__(self, *, n_features: int, n_moves: int, n_context: int = 0, hidden: int = 64, layers: int = 2, head: int = 64,
                 rngs: nnx.Rngs):
        self.n_features, self.n_moves, self.n_context = int(n_features), int(n_moves), int(n_context)
        self.hidden, self.layers = int(hidden), int(layers)
        self.inp = nnx.Linear(self.n_features + self.n_context, self.hidden, rngs=rngs)
        self.cells = nnx.List([_Cell(self.hidden, self.hidden, rngs=rngs) for _ in range(self.layers)])
        self.fc = nnx.Linear(self.hidden, int(head), rngs=rngs)
        self.out = nnx.Linear(int(head), self.n_moves, rngs=rngs)

    def initial_state(self, batch: int) -> jax.Array:
        """``float32[batch, layers, 2, hidden]``: zero ``h`` and ``c`` of every cell."""
        return jnp.zeros((batch, self.layers, 2, self.hidden), jnp.float32)

    def context(self, occupancy: jax.Array) -> jax.Array:
        """The per-map vector appended to every step: ``float32[B, 0]`` here."""
        return jnp.zeros((occupancy.shape[0], 0), jnp.float32)

    def step(self, state: jax.Array, x: jax.Array, context: jax.Array) -> tuple[jax.Array, jax.Array]:
        """One step for a batch: ``state [B, layers, 2, hidden]``, ``x [B, F]``, ``context
        [B, n_context]`` -> ``(state', logits float32[B, K])``."""
        a = jnp.tanh(self.inp(jnp.concatenate([x, context], -1)))
        new = []
        for j, cell in enumerate(self.cells):
            h, c = cell(state[:, j, 0], state[:, j, 1], a)
            new.append(jnp.stack([h, c], 1))
            a = h
        return jnp.stack(new, 1), self.out(jax.nn.relu(self.fc(a)))

    def __call__(self, x: jax.Array, occupancy: jax.Array | None = None) -> jax.Array:
        ctx = self.context(occupancy) if occupancy is not None else jnp.zeros((x.shape[0], 0), jnp.float32)

        def body(state, xt):
            state, logits = self.step(state, xt, ctx)
            return state, logits

        _, logits = jax.lax.scan(body, self.initial_state(x.shape[0]), jnp.swapaxes(x, 0, 1))
        return jnp.swapaxes(logits, 0, 1)


class CAELSTM(OnlineLSTM):
    """Online LSTM whose every step also reads the map's autoencoder code.

    Args:
      cae: the :class:`pbjax.nets.cae.CAE` whose :meth:`~pbjax.nets.cae.CAE.encode` gives the code.
      freeze_encoder: stop gradients at the code.

    Call: ``model(x: float32[B, T, F], occupancy: bool[B, H, W]) -> float32[B, T, K]``.
    """

    def __init__(self, *, cae: CAE, freeze_encoder: bool = True, **kw):
        super().__init__(n_context=cae.latent, **kw)
        self.cae = cae
        self.freeze_encoder = bool(freeze_encoder)

    def context(self, occupancy: jax.Array) -> jax.Array:
        """``float32[B, latent]`` code of the maps, standardised over its entries (zero mean,
        unit variance per map; the raw code's entries spread over tens, which swamped the
        [0, 1] step features), no gradient into the encoder when ``freeze_encoder``."""
        z = self.cae.encode(occupancy)
        z = (z - jnp.mean(z, -1, keepdims=True)) / (jnp.std(z, -1, keepdims=True) + 1e-6)
        return jax.lax.stop_gradient(z) if self.freeze_encoder else z


def _sizes(config, movement):
    mv = as_movement(movement).resolve(2)
    k = len(mv.moves(2))
    return dict(n_features=n_step_features(2, k), n_moves=k, hidden=config.hidden, layers=config.layers, head=config.head)


def build_online_lstm(config: OnlineLSTMConfig, movement, *, rngs: nnx.Rngs) -> OnlineLSTM:
    return OnlineLSTM(**_sizes(config, movement), rngs=rngs)


def build_cae_lstm(config: CAELSTMConfig, movement, *, rngs: nnx.Rngs) -> CAELSTM:
    cae = CAE(size=config.cae_size, channels=config.cae_channels, latent=config.cae_latent, rngs=rngs)
    return CAELSTM(cae=cae, freeze_encoder=config.freeze_encoder, **_sizes(config, movement), rngs=rngs)


register_model("online_lstm", build_online_lstm, OnlineLSTMConfig)
register_model("cae_lstm", build_cae_lstm, CAELSTMConfig)
