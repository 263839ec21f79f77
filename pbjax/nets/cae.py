"""A convolutional autoencoder of whole maps (the encoder of CAE-LSTM).

The map is first brought to a fixed ``size x size`` grid (:func:`fixed_size`): an
area-weighted (antialiased linear) resize of the blocked indicator, so a 512x512 street map
becomes the 64x64 fraction of blocked area in each cell block and the same encoder serves
every map size. The encoder is ``depth`` stride-2 3x3 convolutions (leaky ReLU) down to a
``size / 2**depth`` square, flattened into a ``latent``-wide linear bottleneck; the decoder
mirrors it with a linear layer and stride-2 transposed convolutions back to one logit per
cell. There are no skip connections, so everything the decoder sees passes through the
``latent`` numbers.

Trained on its own reconstruction loss (binary cross-entropy of the resized map;
:mod:`pbjax.train.tasks`, task ``"reconstruction"``).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import nnx

from pbjax.nets.config import ModelConfig
from pbjax.nets.registry import register_model

__all__ = ["CAE", "CAEConfig", "fixed_size"]


def fixed_size(occupancy: jax.Array, size: int) -> jax.Array:
    """``float32[B, size, size]``: the blocked fraction of ``occupancy: bool[B, H, W]``
    resized to ``size x size`` (antialiased linear resize, area-weighted when shrinking;
    a ``size x size`` map is returned as 0/1 floats unchanged)."""
    occ = jnp.asarray(occupancy).astype(jnp.float32)
    if occ.ndim != 3:
        raise ValueError(f"occupancy: expected bool[B, H, W], got shape {tuple(occ.shape)}")
    if occ.shape[1:] == (size, size):
        return occ
    return jax.image.resize(occ, (occ.shape[0], size, size), "linear", antialias=True)


@dataclasses.dataclass(frozen=True)
class CAEConfig(ModelConfig):
    """The autoencoder.

    Attributes:
      size: side of the fixed-size map the encoder reads (a multiple of ``2**depth``).
      channels: channels of the encoder's convolutions, one per stride-2 level (``depth`` =
        their number); the decoder uses them in reverse.
      latent: width of the bottleneck.
    """

    name: ClassVar[str] = "cae"
    task: ClassVar[str] = "reconstruction"
    size: int = 64
    channels: tuple = (16, 32, 32, 32)
    latent: int = 32

    def validate(self):
        if not self.channels or any(not isinstance(c, int) or c < 1 for c in self.channels):
            self.bad("channels", "a non-empty list of positive integers")
        if self.size < 2 ** len(self.channels) or self.size % (2 ** len(self.channels)):
            self.bad("size", f"a multiple of 2**len(channels) = {2 ** len(self.channels)}")
        if self.latent < 1:
            self.bad("latent", "an integer >= 1")


class CAE(nnx.Module):
    """Convolutional autoencoder with a linear bottleneck and no skip connections.

    Call: ``model(occupancy: bool[B, H, W]) -> float32[B, size, size]`` reconstruction logits
    of :func:`fixed_size` ``(occupancy)``; :meth:`encode` gives the latent code.
    """

    def __init__(self, *, size: int = 64, channels=(16, 32, 32, 32), latent: int = 32, rngs: nnx.Rngs):
        self.size = int(size)
        self.channels = tuple(int(c) for c in channels)
        self.latent = int(latent)
        self.bottom = self.size // 2 ** len(self.channels)
        ins = (1,) + self.channels[:-1]
        self.enc = nnx.List([nnx.Conv(i, o, (3, 3), strides=(2, 2), rngs=rngs) for i, o in zip(ins, self.channels)])
        flat = self.bottom * self.bottom * self.channels[-1]
        self.to_latent = nnx.Linear(flat, self.latent, rngs=rngs)
        self.from_latent = nnx.Linear(self.latent, flat, rngs=rngs)
        rev = self.channels[::-1]
        outs = rev[1:] + (1,)
        self.dec = nnx.List([nnx.ConvTranspose(i, o, (2, 2), strides=(2, 2), rngs=rngs) for i, o in zip(rev, outs)])

    def encode(self, occupancy: jax.Array) -> jax.Array:
        """``float32[B, latent]`` code of the maps (``bool[B, H, W]``, any size)."""
        x = (fixed_size(occupancy, self.size) * 2.0 - 1.0)[..., None]
        for conv in self.enc:
            x = jax.nn.leaky_relu(conv(x), 0.1)
        return self.to_latent(x.reshape(x.shape[0], -1))

    def decode(self, z: jax.Array) -> jax.Array:
        """``float32[B, size, size]`` reconstruction logits of codes ``z: [B, latent]``."""
        x = jax.nn.leaky_relu(self.from_latent(z), 0.1).reshape(z.shape[0], self.bottom, self.bottom, self.channels[-1])
        for i, deconv in enumerate(self.dec):
            x = deconv(x)
            if i < len(self.dec) - 1:
                x = jax.nn.leaky_relu(x, 0.1)
        return x[..., 0]

    def __call__(self, occupancy: jax.Array, goal: jax.Array | None = None) -> jax.Array:
        del goal
        return self.decode(self.encode(occupancy))


def build_cae(config: CAEConfig, movement, *, rngs: nnx.Rngs) -> CAE:
    del movement
    return CAE(size=config.size, channels=config.channels, latent=config.latent, rngs=rngs)


register_model("cae", build_cae, CAEConfig)
