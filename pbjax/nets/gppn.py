"""Gated Path Planning Network (Lee et al., ICML 2018) with a per-cell policy head.

The value-iteration recurrence of VIN is replaced by a convolutional LSTM: an embedding
``hid`` (3x3 conv of [free, goal] to ``hidden`` channels) gives the initial state ``h0, c0``
(3x3 convs); each of ``k`` iterations computes an input ``x = conv_F([h, free])`` (one
channel, kernel ``F``) and updates ``h, c`` with an LSTM cell shared by every cell. The
policy is a per-cell linear map of the final ``h`` to the moves.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx

from pbjax.moves import moves
from pbjax.nets.common import grid_inputs

__all__ = ["GPPN"]


class GPPN(nnx.Module):
    """GPPN for 2D grids.

    Args:
      k: number of recurrence steps (>= 1).
      hidden: LSTM hidden channels per cell.
      kernel: odd side ``F`` of the recurrence convolution.
      connectivity: 4 or 8, the number of policy outputs.
      rngs: ``nnx.Rngs`` for initialisation (keyword).

    Call: ``model(occupancy: bool[B, H, W], goal: int[B, 2]) -> float32[B, H, W, K_moves]``.
    """

    def __init__(self, *, k: int = 20, hidden: int = 150, kernel: int = 9, connectivity: int = 8, rngs: nnx.Rngs):
        if k < 1:
            raise ValueError(f"k: must be >= 1, got {k}")
        if kernel < 1 or kernel % 2 == 0:
            raise ValueError(f"kernel: must be a positive odd size, got {kernel}")
        self.k = int(k)
        self.hidden = int(hidden)
        self.n_actions = len(moves(2, connectivity))
        self.hid = nnx.Conv(2, hidden, (3, 3), rngs=rngs)
        self.h0 = nnx.Conv(hidden, hidden, (3, 3), rngs=rngs)
        self.c0 = nnx.Conv(hidden, hidden, (3, 3), rngs=rngs)
        self.conv = nnx.Conv(hidden + 1, 1, (kernel, kernel), rngs=rngs)
        self.gates_x = nnx.Linear(1, 4 * hidden, rngs=rngs)
        self.gates_h = nnx.Linear(hidden, 4 * hidden, use_bias=False, rngs=rngs)
        self.policy = nnx.Linear(hidden, self.n_actions, rngs=rngs)

    def __call__(self, occupancy: jax.Array, goal: jax.Array) -> jax.Array:
        x = grid_inputs(occupancy, goal)
        free = x[..., :1]
        hid = self.hid(x)
        h, c = self.h0(hid), self.c0(hid)
        n = self.hidden

        def step(carry, _):
            h, c = carry
            inp = self.conv(jnp.concatenate([h, free], -1))
            g = self.gates_x(inp) + self.gates_h(h)
            i, f, o, u = (g[..., j * n : (j + 1) * n] for j in range(4))
            c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(u)
            h = jax.nn.sigmoid(o) * jnp.tanh(c)
            return (h, c), None

        (h, c), _ = jax.lax.scan(step, (h, c), None, length=self.k)
        return self.policy(h)
