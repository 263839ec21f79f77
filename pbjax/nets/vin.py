"""Value Iteration Network (Tamar et al., NeurIPS 2016) with a dense per-cell policy head.

``h``: 3x3 conv of the [free, goal] input to ``h_channels`` (150); ``r``: 1x1 conv to one reward
channel; ``q``: ``kernel`` x ``kernel`` (3x3) conv of ``[r, v]`` to ``q_channels`` (10);
``v = max_q``; ``k`` iterations. The policy is a per-cell linear map of the final ``q`` to the
moves of the movement model, so one forward pass gives the policy at every cell (the
original attends to the agent's cell only; dense labels train every cell at once).

The recurrence ``q = W_r * r + W_v * v`` has ``W_r * r`` computed once outside the loop and
runs in channels-first (NCHW) layout, about 2x faster for fwd+bwd on the CPU than the
textbook NHWC ``Conv([r, v])`` per iteration. :meth:`VIN.infer` (what the planner runs) computes
the same logits without gradients: each iteration is written as ``F * F`` shifted slices of
``v`` times the scalar weights of every ``q`` channel, which XLA fuses with the channel max
into one pass over the map (the 1-channel convolution per iteration was most of the time).

The map is surrounded by a ring of blocked cells before ``h`` (as wide as the ``q`` kernel's
radius): a zero-padded ``q`` conv would read ``r = v = 0`` off the map, as good as the goal's
value, and make the borders attractors.

The shipped model, its training recipe and the experiments behind these choices are in
``docs/learned-planners.md``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import nnx

from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.nets.common import grid_inputs, shifted_taps, take_goal_step
from pbjax.nets.config import ModelConfig, init_only
from pbjax.nets.registry import register_model

__all__ = ["VIN", "VINConfig", "INITS"]

INITS = ("bellman", "shift", "random")


def _conv_nchw(x: jax.Array, w: jax.Array) -> jax.Array:
    """SAME cross-correlation, ``x: [B, 1, H, W]``, ``w: [C, 1, F, F]`` -> ``[B, C, H, W]``."""
    return jax.lax.conv_general_dilated(x, w, (1, 1), "SAME", dimension_numbers=("NCHW", "OIHW", "NCHW"))


class VIN(nnx.Module):
    """VIN for 2D grids.

    Args:
      k: number of value-iteration steps (>= 1).
      h_channels: channels of the first conv ``h``.
      q_channels: channels of ``q`` (the "actions" of the value iteration).
      kernel: odd side of the ``q`` convolution.
      movement: the movement model whose moves (4 or 8 in 2D) the policy scores.
      w_init: standard deviation of the random part of the initial ``q`` kernels.
      init: ``"shift"`` starts the ``q`` kernels on ``v`` and the policy head at the value
        iteration structure (q channel a = v at the neighbour of move a, plus a "stay"
        channel; policy a = q_a) plus noise; ``"bellman"`` (default) also starts the rewards
        there: blocked cells cost ``wall_cost`` and q channel a adds the reward of the cell
        move a enters; ``"random"`` is the textbook random start. After 4 epochs on 32x32
        maps (k=64, 32 channels): per-cell accuracy 0.905 and mean success 86.1 % with
        ``"bellman"`` against 0.790 and 63.6 % with ``"shift"`` (house maps 63.7 against
        23.8 %). A first form of this start, which also set r's weight on the other h
        channels, gave 0.912 with walls at 20 and 0.898 / 0.877 / 0.731 at 8 / 50 / 150.
      wall_cost: ``"bellman"``'s initial cost of a blocked cell (a free step costs about 1).
      reward_scale: fixed factor on ``r``. Walls must cost far more than steps; with Adam the
        reward's range grows by about the learning rate per step, so a factor of 30 reaches
        it some hundred steps sooner (per-cell accuracy 0.77 against 0.71 after 360 steps
        on 32x32 maps; 10: 0.75).
      goal_step: a legal move into the goal wins at every cell next to it
        (:func:`pbjax.nets.common.take_goal_step`): a rule of the movement model, no parameters.
      rngs: ``nnx.Rngs`` for initialisation (keyword).

    Call: ``model(occupancy: bool[B, H, W], goal: int[B, 2]) -> float32[B, H, W, K_moves]``
    logits over ``movement.moves(2)``.
    """

    def __init__(self, *, k: int = 40, h_channels: int = 150, q_channels: int = 10, kernel: int = 3,
                 movement: MovementModel = MOVINGAI, w_init: float = 0.1, init: str = "bellman", reward_scale: float = 30.0,
                 wall_cost: float = 20.0, goal_step: bool = False, rngs: nnx.Rngs):
        if init not in INITS:
            raise ValueError(f"init: must be one of {', '.join(map(repr, INITS))}, got {init!r}")
        if not (wall_cost >= 0 and math.isfinite(wall_cost)):
            raise ValueError(f"wall_cost: must be a finite number >= 0, got {wall_cost}")
        if k < 1:
            raise ValueError(f"k: must be >= 1, got {k}")
        if kernel < 1 or kernel % 2 == 0:
            raise ValueError(f"kernel: must be a positive odd size, got {kernel}")
        self.k = int(k)
        self.reward_scale = float(reward_scale)
        mv = as_movement(movement).moves(2)
        self.moves = tuple(map(tuple, mv.tolist()))
        self.goal_step = bool(goal_step)
        self.n_actions = len(mv)
        self.h = nnx.Conv(2, h_channels, (3, 3), rngs=rngs)
        self.r = nnx.Conv(h_channels, 1, (1, 1), use_bias=False, rngs=rngs)
        normal = nnx.initializers.normal(w_init)
        w_r = normal(rngs.params(), (kernel, kernel, q_channels))
        w_v = normal(rngs.params(), (kernel, kernel, q_channels))
        self.policy = nnx.Linear(q_channels, self.n_actions, rngs=rngs)
        if init in ("shift", "bellman"):
            # Start at the structure of value iteration: q channel a reads v at the neighbour
            # of move a with weight 1 (one more channel "stays"), and the policy reads q_a
            # for move a. Values then propagate from the goal without decay over k steps and
            # training only has to learn the reward. With small random w_v (the textbook
            # start) the signal shrinks geometrically with k: a 64x64 VIN with k=100 reached
            # a per-cell accuracy of 0.30 after 66 steps, against 0.46 from this start.
            c = kernel // 2
            if q_channels < self.n_actions + 1 or kernel < 3:
                raise ValueError(f"init={init!r} needs q_channels >= {self.n_actions + 1} and kernel >= 3")
            # exact shifts (noise here would grow v like (1 + noise)^k); extra channels small
            w_v = jnp.zeros_like(w_v).at[..., self.n_actions + 1 :].set(0.01 * w_v[..., self.n_actions + 1 :])
            for a, (dy, dx) in enumerate(mv):
                w_v = w_v.at[c + dy, c + dx, a].set(1.0)
            w_v = w_v.at[c, c, self.n_actions].set(1.0)
            self.policy.kernel[...] = self.policy.kernel[...] * w_init + jnp.eye(q_channels, self.n_actions)
        if init == "bellman":
            # The rewards start where the Bellman update needs them: h channel 0 is free - 1
            # (0 on free cells, -1 on blocked ones), r reads it as a cost of wall_cost per
            # blocked cell, and q channel a adds the reward of the cell that move a enters.
            # From random rewards, walls stayed cheap (r -1.7 on blocked cells against -0.6
            # on free ones after 4 epochs on 32x32 maps) and values leaked through them into
            # the next room; cells beside walls took the cost instead.
            hk = self.h.kernel[...].at[..., 0].set(0.0).at[1, 1, 0, 0].set(1.0)
            self.h.kernel[...] = hk
            self.h.bias[...] = self.h.bias[...].at[0].set(-1.0)
            self.r.kernel[...] = self.r.kernel[...].at[0, 0, 0, 0].set(wall_cost / self.reward_scale)
            for a, (dy, dx) in enumerate(mv):
                w_r = w_r.at[c + dy, c + dx, a].add(1.0)
        self.w_r = nnx.Param(w_r)
        self.w_v = nnx.Param(w_v)

    def values(self, occupancy: jax.Array, goal: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The final ``q: float32[B, H, W, q_channels]`` and ``v: float32[B, H, W]``."""
        # Run on the map inside a ring of blocked cells as wide as the q kernel's radius: a
        # zero-padded q conv would read r = v = 0 outside the map, which looks like the goal
        # (or better), so border cells would head off the map (see the class docstring).
        p = self.w_v.shape[0] // 2
        if p:
            occupancy = jnp.pad(occupancy, ((0, 0), (p, p), (p, p)), constant_values=True)
            goal = goal + p
        x = grid_inputs(occupancy, goal)
        r = self.reward_scale * self.r(self.h(x))[:, None, :, :, 0]  # [B, 1, H, W]
        w_r = jnp.transpose(self.w_r[...], (2, 0, 1))[:, None]  # OIHW [C, 1, F, F]
        w_v = jnp.transpose(self.w_v[...], (2, 0, 1))[:, None]
        qr = _conv_nchw(r, w_r)  # [B, C, H, W]

        def step(v, _):
            return jnp.max(qr + _conv_nchw(v, w_v), 1, keepdims=True), None

        v0 = jnp.max(qr, 1, keepdims=True)
        v, _ = jax.lax.scan(step, v0, None, length=self.k - 1)
        q = jnp.transpose(qr + _conv_nchw(v, w_v), (0, 2, 3, 1))
        if p:
            q = q[:, p:-p, p:-p]
        return q, jnp.max(q, -1)

    def __call__(self, occupancy: jax.Array, goal: jax.Array) -> jax.Array:
        q, _ = self.values(occupancy, goal)
        out = self.policy(q)
        return take_goal_step(out, goal, self.moves) if self.goal_step else out

    def _reward(self, x: jax.Array) -> jax.Array:
        """``reward_scale * r(h(x))[..., 0]`` for ``x: [B, H, W, 2]``, with ``h`` and ``r`` folded into
        one 3x3 correlation of the two input channels (both are linear, so ``r``'s weights times
        ``h``'s kernel and bias are the same map), written as shifted slices: 18 products per
        cell instead of ``h``'s ``18 * h_channels`` and ``r``'s ``h_channels``."""
        w_r = self.r.kernel[...][0, 0, :, 0]  # [h_channels]
        w = self.h.kernel[...] @ w_r  # [3, 3, 2]
        fh = w.shape[0]
        taps = [shifted_taps(x[..., i], fh) for i in range(x.shape[-1])]
        out = self.h.bias[...] @ w_r + sum(w.reshape(fh * fh, -1)[t, i] * taps[i][t] for i in range(x.shape[-1]) for t in range(fh * fh))
        return self.reward_scale * out

    def infer(self, occupancy: jax.Array, goal: jax.Array) -> jax.Array:
        """The logits of ``__call__``, equal up to float rounding, computed faster: for inference.

        Each iteration reads the ``F * F`` shifted windows of ``v`` (:func:`shifted_taps`)
        and forms every ``q`` channel as ``qr_c + sum_t w_v[t, c] * v_t``, then their max,
        all elementwise, so XLA runs an iteration as one fused pass over the map instead of a
        1-channel convolution and a reduction over a materialised ``q``. (The shipped VIN's
        ``v`` is still changing at every cell after its ``k`` iterations, so stopping at a
        fixed point would save nothing there.)
        """
        p = self.w_v.shape[0] // 2
        f = 2 * p + 1
        if p:
            occupancy = jnp.pad(occupancy, ((0, 0), (p, p), (p, p)), constant_values=True)
        gp = goal + p
        r = self._reward(grid_inputs(occupancy, gp))  # [B, H, W]
        w_r = self.w_r[...].reshape(f * f, -1)  # [taps, C]
        w_v = self.w_v[...].reshape(f * f, -1)
        n_q = w_v.shape[1]

        def corr(taps, w, c):
            return sum(w[t, c] * a for t, a in enumerate(taps))

        tr = shifted_taps(r, f)
        qr = jnp.stack([corr(tr, w_r, c) for c in range(n_q)])  # [C, B, H, W], fixed over the iterations

        def q_of(v):
            tv = shifted_taps(v, f)
            return [qr[c] + corr(tv, w_v, c) for c in range(n_q)]

        def vmax(qs):
            out = qs[0]
            for q in qs[1:]:
                out = jnp.maximum(out, q)
            return out

        v, _ = jax.lax.scan(lambda v, _: (vmax(q_of(v)), None), jnp.max(qr, 0), None, length=self.k - 1)
        q = jnp.stack(q_of(v), -1)
        if p:
            q = q[:, p:-p, p:-p]
        out = self.policy(q)
        return take_goal_step(out, goal, self.moves) if self.goal_step else out


@dataclasses.dataclass(frozen=True)
class VINConfig(ModelConfig):
    """A VIN's config (the arguments of :class:`VIN`).

    Attributes:
      k: value-iteration steps.
      channels: ``h`` channels.
      q_channels: ``q`` channels.
      kernel: odd side of the ``q`` convolution.
      vin_init: the initialisation, one of :data:`INITS` (``"bellman"``: the value iteration
        structure including the rewards, walls cost ``wall_cost``; ``"shift"``: the structure
        without the rewards; ``"random"``: the textbook start; see :class:`VIN`).
      goal_step: a legal move into the goal wins at every cell next to it (always optimal
        under the movement model; :func:`pbjax.nets.common.take_goal_step`).

    ``k``, ``vin_init`` and ``goal_step`` leave the parameters' shapes as they are, so a model
    trained with other values may go on with these (``init_from``).
    """

    name: ClassVar[str] = "vin"
    k: int = init_only(40)
    channels: int = 150
    q_channels: int = 10
    kernel: int = 3
    vin_init: str = init_only("bellman")
    goal_step: bool = init_only(False)

    def validate(self):
        for f in ("k", "channels", "q_channels"):
            if getattr(self, f) < 1:
                self.bad(f, "an integer >= 1")
        if self.kernel < 1 or self.kernel % 2 == 0:
            self.bad("kernel", "a positive odd integer")
        if self.vin_init not in INITS:
            self.bad("vin_init", f"one of {', '.join(map(repr, INITS))}")


def _build(cfg: VINConfig, movement: MovementModel, *, rngs: nnx.Rngs) -> VIN:
    return VIN(k=cfg.k, h_channels=cfg.channels, q_channels=cfg.q_channels, kernel=cfg.kernel, movement=movement, init=cfg.vin_init,
               goal_step=cfg.goal_step, rngs=rngs)


register_model("vin", _build, VINConfig)
