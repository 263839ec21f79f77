"""Gated Path Planning Network (Lee et al., ICML 2018) with a dense policy head.

The value-iteration recurrence of VIN is replaced by a convolutional LSTM: an embedding
``hid`` (3x3 conv of [free, goal] to ``hidden`` channels) gives the initial state ``h0, c0``
(3x3 convs); each of ``k`` iterations computes an input ``x = conv_F([h, free])`` (kernel
``F``, ``inputs`` channels: one in the paper) and updates ``h, c`` with an LSTM cell shared by
every cell. The policy head maps the final ``h`` to move logits at every cell: a 1x1 conv in
the paper, or a ``policy_kernel`` x ``policy_kernel`` conv that also reads the neighbours' ``h``.

Options beyond the paper (arguments of :class:`GPPN`):

- ``goal_every_step``: the recurrence conv re-reads the goal one-hot at every step (the
  paper's sees the goal only through ``h0, c0``).
- ``value_head``: the move logits are the greedy step on a learned cost to go ``d``, read
  linearly from each cell's ``[h, c]``: ``-(beta * |a| + d(s + a))`` for move ``a`` at cell
  ``s``, with ``|a|`` the move's cost under the movement model and ``beta`` learned. The
  legal-move mask (applied by the loss and the rollout) does the rest, as in a Bellman step.
- ``mask_blocked``: blocked cells hold a zero LSTM state at every step, so nothing passes
  through a wall; ``legal_reads`` also drops diagonal reads past a blocked corner.
- ``goal_step``: a legal move into the goal wins at every cell next to it.
- ``steps``: the policy after intermediate steps too, for deep supervision
  (:class:`GPPNConfig` ``deep_every``, ``deep_speed``).

The recurrence runs in channels-first (NCHW) layout, about 1.5x faster for fwd+bwd on the CPU
than NHWC; its cost is dominated by the per-cell ``4 hidden^2`` LSTM matmul, so on a CPU keep
``hidden`` small (16-32) and on a GPU use the paper's 150. :meth:`GPPN.infer` (what the
planner runs) computes the same logits without deep supervision in a channels-outermost
layout (``[C, B, H, W]``): one matmul per step gives the gates and the recurrence conv's
per-tap projections of ``h`` together, the map channels' share of that conv is computed once,
and every gate is a contiguous block for the elementwise LSTM update. On the CPU the recurrence
runs in a compiled kernel instead (``nets/_csrc/gppn_ffi.cc``, models with one input channel).

The shipped model, its training recipe and the ablations behind each option are in
``docs/learned-planners.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import nnx

from pbjax import _ffi
from pbjax.grid.cells import neighbours, shift
from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.nets.common import GOAL_LOGIT, grid_inputs, shifted_taps, take_goal_step
from pbjax.nets.config import ModelConfig, init_only
from pbjax.nets.registry import register_model

__all__ = ["GPPN", "GPPNConfig", "IMPLS", "compiled_available", "compiled_is_fast"]

IMPLS = ("auto", "compiled", "jax")


def compiled_available() -> bool:
    """Whether the compiled GPPN recurrence (``pbjax.nets._gppn_ffi``) is built and registered
    with JAX (registers it once; where it is not, warns once and :meth:`GPPN.infer` runs JAX)."""
    return _ffi.load("pbjax.nets._gppn_ffi", "pbjax.nets.gppn", "GPPN inference runs its JAX loop on the CPU (slower)",
                     what="GPPN recurrence")


@functools.lru_cache(maxsize=None)
def compiled_is_fast() -> bool:
    """Whether the compiled recurrence runs its AVX2+FMA copy on this CPU. Its generic copy
    (other CPUs) took about 3x the JAX loop's time, so ``infer(impl="auto")`` uses the
    compiled kernel only where this holds."""
    import importlib

    return compiled_available() and bool(importlib.import_module("pbjax.nets._gppn_ffi").fast())

DIAGONALS = ((-1, -1), (-1, 1), (1, -1), (1, 1))  # (row, col) steps


class GPPN(nnx.Module):
    """GPPN for 2D grids.

    Args:
      k: number of recurrence steps (>= 1).
      hidden: LSTM hidden channels per cell.
      kernel: odd side ``F`` of the recurrence convolution.
      inputs: channels of the recurrence convolution, the LSTM's input (>= 1; the paper: 1).
      policy_kernel: odd side of the policy head's convolution over the final ``h`` (the
        paper: 1, a per-cell linear map).
      forget_bias: initial bias of the LSTM's forget gate (1, a common choice: cells start
        out keeping their state; this class used 0 before). On 28x28 maps
        (``docs/learned-planners.md``) it raised 12-epoch per-cell accuracy 0.603 -> 0.680
        and rollout success 24.7 -> 45.9 %.
      goal_every_step: the recurrence conv also reads the goal one-hot at every step (the
        paper's reads only ``h``; this class adds the free map). Without it the goal reaches
        the recurrence only through ``h0, c0``, and a small LSTM may blur it over many steps.
      value_head: the move logits are ``-(beta * |a| + d(s + a))`` for a learned cost to go
        ``d``, read linearly from ``[h, c]`` (see the module docstring), instead of a conv of ``h``;
        ``policy_kernel`` must then be 1.
      mask_blocked: blocked cells hold a zero LSTM state at every step, so the recurrence
        carries nothing through a wall: with ``kernel`` 3, information moves only between
        cells one move apart. Otherwise a cell reads the state of the cells behind a thin
        wall, and has to learn to ignore it. On 28x28 maps (the ``value_f3`` ablation, 4
        epochs: ``experiments/gppn_ablation.py --variants value_f3_mask,value_f3 --epochs 4``)
        it raised per-cell accuracy from 0.743 to 0.809 and mean success from 48.0 to 63.1 %
        (house maps 25.9 to 46.1 %) for 1.06x the training time.
      goal_step: a legal move into the goal wins at every cell next to it
        (:func:`pbjax.nets.common.take_goal_step`): a rule of the movement model, no
        parameters. With ``value_head``, the goal's cost to go is set to ``-GOAL_LOGIT``
        instead, so those moves score ``GOAL_LOGIT - beta * |a|``.
      legal_reads: a cell reads a diagonal neighbour's state only where the diagonal move
        between them is legal under the movement model without corner cutting (both cells
        beside the diagonal free; with 4-connected moves, never). Needs ``kernel`` 3 (each
        tap one move) and ``mask_blocked`` (which already zeroes what a blocked neighbour
        gives), so every read follows a legal move. A plain conv reads a diagonal neighbour
        past a blocked corner, and a linear read cannot drop it only when the corner is
        blocked: most wrong moves of the 28x28 GPPN without it were ones that would be
        optimal if paths could cut corners (with it, fewer, but not many fewer:
        ``docs/learned-planners.md``).
        No parameters: a model trained without it may go on with it.
      movement: the movement model: its moves (4 or 8 in 2D) are the policy outputs, and with
        ``unit_cost`` the value head's step costs ``|a|`` are 1 for every move (counting moves)
        instead of the moves' Euclidean lengths.
      rngs: ``nnx.Rngs`` for initialisation (keyword).

    Call: ``model(occupancy: bool[B, H, W], goal: int[B, 2]) -> float32[B, H, W, K_moves]``.
    With ``steps`` (a tuple of step numbers in ``1..k``), the policy head also reads the
    state after each of those steps: ``model(occupancy, goal, steps=(8, 16)) ->
    float32[len(steps), B, H, W, K_moves]`` (for deep supervision; the final step is ``k``).
    """

    def __init__(self, *, k: int = 20, hidden: int = 150, kernel: int = 9, movement: MovementModel = MOVINGAI, inputs: int = 1,
                 policy_kernel: int = 1, forget_bias: float = 1.0, goal_every_step: bool = False, value_head: bool = False,
                 mask_blocked: bool = False, goal_step: bool = False, legal_reads: bool = False, rngs: nnx.Rngs):
        movement = as_movement(movement).resolve(2)
        if k < 1:
            raise ValueError(f"k: must be >= 1, got {k}")
        if inputs < 1:
            raise ValueError(f"inputs: must be >= 1, got {inputs}")
        if kernel < 1 or kernel % 2 == 0:
            raise ValueError(f"kernel: must be a positive odd size, got {kernel}")
        if policy_kernel < 1 or policy_kernel % 2 == 0:
            raise ValueError(f"policy_kernel: must be a positive odd size, got {policy_kernel}")
        if value_head and policy_kernel != 1:
            raise ValueError(f"value_head: replaces the policy head, so policy_kernel must be 1, got {policy_kernel}")
        if legal_reads and (kernel != 3 or not mask_blocked):
            raise ValueError(f"legal_reads: needs kernel 3 and mask_blocked, got kernel {kernel}, mask_blocked {mask_blocked}")
        self.k = int(k)
        self.legal_reads = bool(legal_reads)
        self.connectivity = movement.connectivity
        self.hidden = int(hidden)
        self.value_head = bool(value_head)
        self.goal_every_step = bool(goal_every_step)
        self.mask_blocked = bool(mask_blocked)
        self.n_actions = len(movement.moves(2))
        self.hid = nnx.Conv(2, hidden, (3, 3), rngs=rngs)
        self.h0 = nnx.Conv(hidden, hidden, (3, 3), rngs=rngs)
        self.c0 = nnx.Conv(hidden, hidden, (3, 3), rngs=rngs)
        init = nnx.initializers.lecun_normal(in_axis=1, out_axis=0)
        n_map = 2 if self.goal_every_step else 1  # [free] or [free, goal] beside h
        self.w_conv = nnx.Param(init(rngs.params(), (inputs, hidden + n_map, kernel, kernel)))  # OIHW
        self.b_conv = nnx.Param(jnp.zeros((inputs,)))
        self.w_x = nnx.Param(init(rngs.params(), (4 * hidden, inputs)))
        self.w_h = nnx.Param(init(rngs.params(), (4 * hidden, hidden)))
        self.b_gates = nnx.Param(jnp.zeros((4 * hidden,)).at[hidden : 2 * hidden].set(forget_bias))  # gates i, f, o, u
        self.moves = tuple(map(tuple, movement.moves(2).tolist()))
        self.goal_step = bool(goal_step)
        # 1x1: a Linear, as the checkpoints saved before policy_kernel existed
        if value_head:
            self.step_cost = tuple(float(x) for x in movement.costs(2))
            self.value = nnx.Linear(2 * hidden, 1, rngs=rngs)
            self.cost_scale = nnx.Param(jnp.ones(()))
        else:
            self.policy = (nnx.Linear(hidden, self.n_actions, rngs=rngs) if policy_kernel == 1 else
                           nnx.Conv(hidden, self.n_actions, (policy_kernel, policy_kernel), rngs=rngs))

    def _diagonal_reads(self, free: jax.Array, w_conv: jax.Array):
        """For ``free: [B, H, W]`` (1 free): ``legal: [B, 4, 1, H, W]``, 1 where the diagonal
        move to ``s + m`` (``m`` in :data:`DIAGONALS`) cuts no corner; the recurrence conv's
        weights on the hidden channels at those taps, ``[4, inputs, hidden]``; and the conv's
        weights with those taps zeroed (the plain conv then reads only the other cells)."""
        f = free[:, None]
        legal = [shift(f, (m[0], 0), 0.0, axis=-2) * shift(f, (0, m[1]), 0.0, axis=-2) if self.connectivity == 8 else jnp.zeros_like(f)
                 for m in DIAGONALS]
        w_diag = jnp.stack([w_conv[:, : self.hidden, 1 + m[0], 1 + m[1]] for m in DIAGONALS])
        for m in DIAGONALS:
            w_conv = w_conv.at[:, : self.hidden, 1 + m[0], 1 + m[1]].set(0.0)
        return jnp.stack(legal, 1), w_diag, w_conv

    def _head(self, h: jax.Array, c: jax.Array, goal: jax.Array) -> jax.Array:
        """Move logits ``[N, H, W, K]`` from the states ``h, c: [N, C, H, W]`` (goals ``[N, 2]``)."""
        if not self.value_head:
            out = self.policy(jnp.transpose(h, (0, 2, 3, 1)))
            return take_goal_step(out, goal, self.moves) if self.goal_step else out
        d = self.value(jnp.transpose(jnp.concatenate([h, c], 1), (0, 2, 3, 1)))[..., 0]  # [N, H, W] learned cost to go
        if self.goal_step:
            # the goal's cost to go far below any other, so a move into it wins: the same rule as
            # take_goal_step on the logits, on an array K times smaller (on the logits of every
            # deep-supervised step it doubled the 64x64 train step's memory, to 25 GB)
            n = jnp.arange(d.shape[0])
            d = d.at[n, goal[:, 0], goal[:, 1]].set(-GOAL_LOGIT)
        nb = neighbours(d, self.moves)  # off-map moves are illegal: masked later
        return -(self.cost_scale[...] * jnp.asarray(self.step_cost, jnp.float32) + nb)

    def infer(self, occupancy: jax.Array, goal: jax.Array, *, chunk: int = 4, impl: str = "auto", threads: int | None = None,
              skip_blocked: bool = True) -> jax.Array:
        """The logits of ``__call__`` (no ``steps``), equal up to float rounding, computed
        faster: for inference (``legal_reads`` models run ``__call__``).

        ``impl``: ``"auto"`` runs the recurrence in the compiled CPU kernel
        (``nets/_csrc/gppn_ffi.cc``, one input channel only) on CPUs with AVX2 and FMA
        (:func:`compiled_is_fast`) and in JAX elsewhere; ``"compiled"`` (CPU only) or
        ``"jax"`` pick one. The compiled kernel splits each chunk's
        maps over ``threads`` CPU threads (default: every CPU; results do not depend on it)
        and took about 0.7x the JAX loop's time per 64x64 map on the 2-core CPU
        (``benchmarks/learned.py``).

        The batch runs ``chunk`` maps at a time (``lax.map``; the last chunk padded with
        copies of the first map), so a step's state and gates stay small enough for the
        cache: on 64x64 maps with 16 hidden channels, 4 maps a chunk took 0.45-0.6x the time
        per map of one 30-map chunk.

        ``skip_blocked`` (the compiled kernel, ``mask_blocked`` models): skip the 16-cell tiles
        whose cells are all blocked, whose state stays zero (the same logits bit for bit;
        False computes them too, for ``benchmarks/gppn_walls.py``).

        The state is held channels-outermost, ``h, c: [hidden, B, H, W]``. The recurrence
        conv of ``[h, map]`` splits into the map channels' part (fixed: one conv before the
        loop, bias included) and the ``h`` part, which is ``sum_t P_t`` shifted by tap ``t``
        for the per-tap projections ``P_t = w_conv[:, :hidden, t] . h``. One matmul per step,
        ``[4 hidden + F^2 inputs, hidden] x [hidden, B H W]``, gives both the gates' ``w_h h``
        and the ``P_t``; each gate is then a contiguous block of rows and the update fuses
        into one elementwise pass. (A per-cell matmul in NHWC with ``hidden`` = 16 inputs is
        several times slower on the CPU, and the NCHW einsum of ``__call__`` slower still.)
        """
        if self.legal_reads:
            return self(occupancy, goal)
        if impl not in IMPLS:
            raise ValueError(f"impl: must be one of {IMPLS}, got {impl!r}")
        one_input = self.w_conv.shape[0] == 1
        if impl == "compiled" and not (one_input and compiled_available()):
            raise ValueError("impl='compiled': the compiled GPPN kernel " + ("is not available (see the warning)" if one_input else
                                                                             "takes models with inputs=1 only"))
        run = self._infer
        if impl == "compiled" or (impl == "auto" and one_input and compiled_is_fast()):
            threads = int(threads) if threads is not None else (os.cpu_count() or 1)
            if threads < 1:
                raise ValueError(f"threads: must be >= 1, got {threads}")
            compiled = functools.partial(self._infer_compiled, threads=threads, skip_blocked=bool(skip_blocked))
            if impl == "compiled" or _ffi.cpu_only():
                run = compiled
            else:
                run = lambda o, g: jax.lax.platform_dependent(o, g, cpu=compiled, default=self._infer)  # noqa: E731
            chunk = max(chunk, threads)
        bsz = occupancy.shape[0]
        if bsz > chunk:
            n_chunks = -(-bsz // chunk)
            pad = n_chunks * chunk - bsz
            occ = jnp.concatenate([occupancy, jnp.repeat(occupancy[:1], pad, 0)]) if pad else occupancy
            gl = jnp.concatenate([goal, jnp.repeat(goal[:1], pad, 0)]) if pad else goal
            out = jax.lax.map(lambda a: run(*a), (occ.reshape((n_chunks, chunk) + occ.shape[1:]), gl.reshape(n_chunks, chunk, 2)))
            return out.reshape((n_chunks * chunk,) + out.shape[2:])[:bsz]
        return run(occupancy, goal)

    def _recurrence_inputs(self, occupancy: jax.Array, goal: jax.Array):
        """What the recurrence of :meth:`infer` starts from, for one chunk: the initial
        ``h, c: [B, H, W, hidden]`` (zero on blocked cells under ``mask_blocked``), the map
        channels' fixed share of the recurrence conv with its bias ``[B, H, W, inputs]``, the
        state mask ``keep: [B, H, W]`` (None without ``mask_blocked``) and ``w_all``: the gates'
        weights on ``h`` over the conv's per-tap weights on ``h``, ``[4 hidden + F^2 inputs, hidden]``
        (row ``4 hidden + t * inputs + j``: tap ``t``, input ``j``)."""
        x = grid_inputs(occupancy, goal)
        hid = self.hid(x)
        h, c = self.h0(hid), self.c0(hid)
        n = self.hidden
        free = x if self.goal_every_step else x[..., :1]  # NHWC map channels the recurrence reads
        keep = free[..., 0] if self.mask_blocked else None
        if keep is not None:
            h, c = h * keep[..., None], c * keep[..., None]
        w_conv = self.w_conv[...]  # OIHW [inputs, n + n_map, F, F]
        n_in, f = w_conv.shape[0], w_conv.shape[-1]
        fixed = jax.lax.conv_general_dilated(free, jnp.transpose(w_conv[:, n:], (2, 3, 1, 0)), (1, 1), "SAME",
                                             dimension_numbers=("NHWC", "HWIO", "NHWC")) + self.b_conv[...]
        w_taps = jnp.transpose(w_conv[:, :n], (2, 3, 0, 1)).reshape(f * f * n_in, n)
        return h, c, fixed, keep, jnp.concatenate([self.w_h[...], w_taps], 0)

    def _infer_compiled(self, occupancy: jax.Array, goal: jax.Array, *, threads: int, skip_blocked: bool = True) -> jax.Array:
        """:meth:`infer` on one chunk, the recurrence in the compiled CPU kernel (one input channel)."""
        h, c, fixed, keep, w_all = self._recurrence_inputs(occupancy, goal)
        nchw = lambda a: jnp.transpose(a, (0, 3, 1, 2))  # noqa: E731
        keep = jnp.ones(occupancy.shape, jnp.float32) if keep is None else keep
        out = (jax.ShapeDtypeStruct(nchw(h).shape, jnp.float32),) * 2
        h, c = jax.ffi.ffi_call("pbjax_gppn", out, vmap_method="sequential")(
            nchw(h), nchw(c), fixed[..., 0], keep, w_all, self.w_x[...][:, 0], self.b_gates[...], k=self.k, threads=threads,
            skip_blocked=int(skip_blocked))
        return self._head(h, c, goal)

    def _infer(self, occupancy: jax.Array, goal: jax.Array) -> jax.Array:
        """:meth:`infer` on one chunk, in JAX."""
        h, c, fixed, keep, w_all = self._recurrence_inputs(occupancy, goal)
        cbhw = lambda a: jnp.transpose(a, (3, 0, 1, 2))  # noqa: E731
        h, c, fixed = cbhw(h), cbhw(c), cbhw(fixed)  # [hidden or inputs, B, H, W]
        keep = None if keep is None else keep[None]
        n = self.hidden
        n_in, f = self.w_conv.shape[0], self.w_conv.shape[-1]
        w_x, b = self.w_x[...], self.b_gates[...][:, None, None, None]

        def step(carry, _):
            h, c = carry
            proj = jnp.einsum("oi,ibhw->obhw", w_all, h)
            pt = proj[4 * n :].reshape((f * f, n_in) + h.shape[1:])
            inp = fixed
            for t in range(f * f):  # tap t of the correlation reads the projection at s + offset(t)
                inp = inp + shifted_taps(pt[t], f)[t]
            wx = w_x[:, 0, None, None, None] * inp[0] if n_in == 1 else jnp.einsum("oi,ibhw->obhw", w_x, inp)
            g = proj[: 4 * n] + wx + b
            i, fg, o, u = g[:n], g[n : 2 * n], g[2 * n : 3 * n], g[3 * n :]
            c = jax.nn.sigmoid(fg) * c + jax.nn.sigmoid(i) * jnp.tanh(u)
            if keep is not None:
                c = c * keep
            h = jax.nn.sigmoid(o) * jnp.tanh(c)
            return (h, c), None

        (h, c), _ = jax.lax.scan(step, (h, c), None, length=self.k)
        bchw = lambda a: jnp.transpose(a, (1, 0, 2, 3))  # noqa: E731
        return self._head(bchw(h), bchw(c), goal)

    def __call__(self, occupancy: jax.Array, goal: jax.Array, steps: tuple[int, ...] | None = None) -> jax.Array:
        if steps is not None and (not steps or any(not 1 <= int(t) <= self.k for t in steps)):
            raise ValueError(f"steps: expected step numbers in 1..{self.k}, got {steps}")
        x = grid_inputs(occupancy, goal)
        hid = self.hid(x)
        nchw = lambda a: jnp.transpose(a, (0, 3, 1, 2))  # noqa: E731
        h, c = nchw(self.h0(hid)), nchw(self.c0(hid))
        free = nchw(x if self.goal_every_step else x[..., :1])  # the map channels the recurrence reads
        keep_state = free[:, :1] if self.mask_blocked else None  # 1 on free cells, 0 on blocked ones
        if keep_state is not None:
            h, c = h * keep_state, c * keep_state
        w_conv, b_conv = self.w_conv[...], self.b_conv[...]
        if self.legal_reads:
            legal, w_diag, w_conv = self._diagonal_reads(free[:, 0], w_conv)
        w_x = self.w_x[...]  # [4h, inputs]
        w_h, b = self.w_h[...], self.b_gates[...][None, :, None, None]
        n = self.hidden

        def step(carry, _):
            h, c = carry
            inp = jax.lax.conv_general_dilated(
                jnp.concatenate([h, free], 1), w_conv, (1, 1), "SAME", dimension_numbers=("NCHW", "OIHW", "NCHW")
            ) + b_conv[None, :, None, None]
            if self.legal_reads:
                # the diagonal neighbours' share of the conv, where the move to them is legal:
                # projected at the neighbour (inputs channels, not hidden), then shifted
                p = jnp.einsum("dih,bhyx->bdiyx", w_diag, h)
                inp = inp + sum(legal[:, d] * shift(p[:, d], m, 0.0, axis=-2) for d, m in enumerate(DIAGONALS))
            g = jnp.einsum("oi,bihw->bohw", w_x, inp) + jnp.einsum("oi,bihw->bohw", w_h, h) + b
            i, f, o, u = (g[:, j * n : (j + 1) * n] for j in range(4))
            c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(u)
            if keep_state is not None:
                c = c * keep_state
            h = jax.nn.sigmoid(o) * jnp.tanh(c)
            keep = None if steps is None else (h, c) if self.value_head else (h, None)
            return (h, c), keep

        (h, c), kept = jax.lax.scan(step, (h, c), None, length=self.k)
        if steps is None:
            return self._head(h, c, goal)
        hs, cs = kept
        idx = jnp.asarray(steps) - 1
        flat = lambda a: None if a is None else a[idx].reshape((-1,) + a.shape[2:])  # noqa: E731  [S*B, C, H, W]
        out = self._head(flat(hs), flat(cs), jnp.tile(goal, (len(steps), 1)))
        return out.reshape((len(steps), h.shape[0]) + out.shape[1:])


@dataclasses.dataclass(frozen=True)
class GPPNConfig(ModelConfig):
    """A GPPN's config (the arguments of :class:`GPPN`) and its deep supervision.

    Attributes:
      k: recurrence steps.
      channels: LSTM hidden channels.
      kernel: odd side ``F`` of the recurrence convolution.
      lstm_inputs: recurrence-conv channels, the LSTM's input (the paper: 1).
      policy_kernel: odd side of the policy head's conv (the paper: 1, per cell).
      forget_bias: initial bias of the LSTM forget gate (1: cells start out keeping their state).
      goal_every_step: the recurrence conv also reads the goal at every step.
      value_head: move logits from a learned cost to go read from each cell's ``[h, c]``
        (``policy_kernel`` must be 1).
      mask_blocked: blocked cells hold a zero LSTM state at every step.
      goal_step: a legal move into the goal wins at every cell next to it. A GPPN's learned
        cost to go can put the goal above its neighbours: on 28x28 uniform maps whose goal has
        a single legal move into it, every path of such a model looped beside the goal.
      legal_reads: the recurrence reads a diagonal neighbour only through a legal move (no
        corner cut): needs ``kernel`` 3, ``mask_blocked`` and a movement model without corner
        cutting.
      deep_every: deep supervision: 0 off; n > 0 also scores the policy after every n-th
        recurrence step before ``k`` (the mean of those losses is added to the final one). At
        step ``s`` only the cells within cost ``deep_speed * s`` of the goal are scored, so the
        recurrence learns to settle cells outward from the goal, as a wavefront. The history's
        train loss then includes the intermediate terms; validation scores the final step.
      deep_speed: cost-to-goal added to the scored disc per step (> 0); it cannot usefully
        exceed the recurrence's reach, ``(kernel - 1) / 2`` cells per step.

    ``k``, ``forget_bias``, ``goal_step``, ``legal_reads`` and the deep supervision leave the
    parameters' shapes as they are, so a model trained with other values may go on with these.
    """

    name: ClassVar[str] = "gppn"
    k: int = init_only(40)
    channels: int = 150
    kernel: int = 3
    lstm_inputs: int = 1
    policy_kernel: int = 1
    forget_bias: float = init_only(1.0)
    goal_every_step: bool = False
    value_head: bool = False
    mask_blocked: bool = False
    goal_step: bool = init_only(False)
    legal_reads: bool = init_only(False)
    deep_every: int = init_only(0)
    deep_speed: float = init_only(2.0)

    def validate(self):
        for f in ("k", "channels", "lstm_inputs"):
            if getattr(self, f) < 1:
                self.bad(f, "an integer >= 1")
        for f in ("kernel", "policy_kernel"):
            if getattr(self, f) < 1 or getattr(self, f) % 2 == 0:
                self.bad(f, "a positive odd integer")
        if not math.isfinite(self.forget_bias):
            self.bad("forget_bias", "a finite number")
        if self.value_head and self.policy_kernel != 1:
            self.bad("value_head", "False, or True with policy_kernel 1 (it replaces the policy head)")
        if self.legal_reads and (self.kernel != 3 or not self.mask_blocked):
            self.bad("legal_reads", _LEGAL_READS)
        if not 0 <= self.deep_every < self.k:
            self.bad("deep_every", f"0 (off), or an integer in 1..k-1 (k={self.k})")
        if not (self.deep_speed > 0 and math.isfinite(self.deep_speed)):
            self.bad("deep_speed", "a finite number > 0")

    def deep_supervision(self) -> tuple[tuple[int, float], ...]:
        return tuple((s, self.deep_speed * s) for s in range(self.deep_every, self.k, self.deep_every)) if self.deep_every else ()

    def check_movement(self, movement):
        if self.legal_reads and movement.corner_cutting:
            self.bad("legal_reads", _LEGAL_READS)


_LEGAL_READS = "False, or True with kernel 3, mask_blocked True and movement.corner_cutting False"


def _build(cfg: GPPNConfig, movement: MovementModel, *, rngs: nnx.Rngs) -> GPPN:
    return GPPN(k=cfg.k, hidden=cfg.channels, kernel=cfg.kernel, movement=movement, inputs=cfg.lstm_inputs,
                policy_kernel=cfg.policy_kernel, forget_bias=cfg.forget_bias, goal_every_step=cfg.goal_every_step,
                value_head=cfg.value_head, mask_blocked=cfg.mask_blocked, goal_step=cfg.goal_step, legal_reads=cfg.legal_reads,
                rngs=rngs)


register_model("gppn", _build, GPPNConfig)
