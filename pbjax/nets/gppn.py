"""Gated Path Planning Network (Lee et al., ICML 2018) with a dense policy head.

The value-iteration recurrence of VIN is replaced by a convolutional LSTM: an embedding
``hid`` (3x3 conv of [free, goal] to ``hidden`` channels) gives the initial state ``h0, c0``
(3x3 convs); each of ``k`` iterations computes an input ``x = conv_F([h, free])`` (kernel
``F``, ``inputs`` channels: one in the paper) and updates ``h, c`` with an LSTM cell shared by
every cell. The policy head maps the final ``h`` to move logits: per cell (a 1x1 conv) in the
paper, or a ``policy_kernel`` x ``policy_kernel`` conv that also reads the neighbours' ``h``.

With one input channel, everything a cell learns of its neighbours in a step passes through
one number, so a small LSTM must decode from its sequence which neighbour leads to the goal.
More input channels widen that bottleneck; the recurrence conv then costs ``inputs`` times as
much. On 28x28 maps of the three families with 16 hidden channels, F=5, k=16 (1800 training
maps, batch 16, 2-core CPU), a step with 4 inputs cost 2.0x one with 1 input
(``benchmarks/train_step.py``), and reached per-cell accuracy 0.784 after 9 epochs (364 s),
where 1 input reached 0.779 after 50 epochs (1253 s). After 24 epochs 4 inputs reached 0.816,
but held-out rollout success did not rise with it (58.6 / 82.3 / 24.2 % against 60.6 / 85.7 /
27.5 % on uniform / block / house), so per-cell accuracy is not the whole story.

A 3x3 policy head lets the move scores at a cell compare the states of the cells the moves
lead to, as VIN's policy compares the values of its neighbours; with a 1x1 head each cell's
own 16 channels must spell out the direction. On the same 28x28 maps (F=5, k=16, 1 input,
12 epochs, 245 s either way) it raised per-cell accuracy from 0.603 to 0.728 and rollout
success on 200 validation maps per family from 24.7 to 44.3 % (mean of uniform / block /
house). With both the 3x3 head and ``forget_bias=1`` (50 epochs, 1025 s), held-out success
rose from 60.6 / 85.7 / 27.5 % to 69.5 / 92.6 / 36.7 %; on 64x64 maps (the shipped config then) the
mean rose from 25.3 to 34.1 % at the same training time.

Neither more iterations nor a wider recurrence kernel paid for its cost (28x28, 3x3 head,
forget bias 1): k=32 instead of 16 doubled the step and left 12-epoch success where it was
(54.1 against 55.0 %, per-cell accuracy 0.754 against 0.793: ``experiments/gppn_ablation.py
--variants both,k32``); F=11 instead of 5 trained for the same 1100 s reached per-cell accuracy
0.844 against 0.867 and success 65.3 / 91.7 / 31.1 % against 69.5 / 92.6 / 36.7 %.

``goal_every_step`` re-reads the goal one-hot in the recurrence conv at every step; the
paper's recurrence sees the goal only through ``h0, c0``. With k=24, F=7 and 4 inputs (the
64x64 config's first stage, 32x32 maps) that GPPN picked a wrong move at 16 % of the cells next
to the goal and at 46 % of those diagonal to it (per-cell accuracy elsewhere near 0.95); the
28x28 one (k=16, F=5, 1 input) at 2 %. With the goal re-read, the same stage (same data, 8
epochs) was wrong at 4 % and 9 % of them, per-cell accuracy rose from 0.754 to 0.765 and
rollout success on its test split from 53.7 / 75.4 / 14.5 % to 53.7 / 86.9 / 20.2 %, for 1.02x
the step time (``benchmarks/train_step.py --shape 32x32 --batch 16``). With it, k=32 instead
of 24 did not help (same stage: 0.767, 52.3 / 83.2 / 16.1 %, 1.2x the time). After the 64x64
stage, held-out success stayed where it was (29.3 / 64.2 / 12.1 % against 30.8 / 62.8 / 12.8 %)
and optimal paths rose from 6.4 / 26.8 / 5.2 % to 6.7 / 40.3 / 7.3 %.

The learned recurrence is not a wavefront from the goal. Run for fewer steps at test time,
the stage-1 model above is wrong at most cells next to the goal (accuracy 0.10 at k=8 against
0.94 at k=24, on 32x32 maps): those cells are settled last, by dynamics over the whole map. On
64x64 maps the same weights get 0.70 there at k=24. VIN's max over moves propagates outward
from the goal by construction; a GPPN has to learn it.

Deep supervision (``TrainConfig.deep_every``, ``deep_speed``; ``steps`` below) teaches it: the
policy after every n-th step is scored too, at the cells within cost ``deep_speed * step`` of
the goal. The same stage trained so (every 2nd step, speed 2: 8 epochs, 1017 s against 1101 s)
reached per-cell accuracy 0.803 against 0.765 and rollout success 60.6 / 92.1 / 19.2 % against
53.7 / 86.9 / 20.2 %; run on 64x64 maps it never trained on (k=24, 100 maps per family), it got
the goal's neighbours right at 0.98 against 0.70, and 48.3 % of rollouts against 27.7 %. It
still does not settle beyond the k it trained at (at k=48: 36.7 %), so the 64x64 stage trains
at the k it runs at: from those weights, one epoch at k=48 (1233 s, the time of the two epochs
at k=24 it replaces) reached held-out success 39.9 / 87.8 / 18.5 % against 29.3 / 64.2 /
12.1 %, optimal paths 32.2 % against 18.1 % on average, and per-cell accuracy 0.783 against
0.698. Scoring every 2nd step cost 1.06x a step (32x32, F=7, 4 inputs) and up to 1.25x with
F=5 and 1 input, where the policy head is a larger share of the step.

``value_head`` replaces the policy head by the greedy step on a learned cost to go: a linear
read of each cell's ``[h, c]`` gives ``d``, and the logit of move ``a`` at cell ``s`` is
``-(beta * |a| + d(s + a))``, with ``|a|`` the move's Euclidean length and ``beta`` learned.
The movement model's legal-move mask (applied by the loss and the rollout) does the rest, as
in the Bellman step. While ``beta >= 0`` (the trained models have 2.2), every move from a cell
``s`` that has a legal move with ``beta * |a| + d(s + a) < d(s)`` lowers ``d``, so a rollout
can only loop through a cell where ``d`` has a local minimum; a conv head's choices at
neighbouring cells need not agree, and most failed rollouts ended in loops. On the 28x28 maps
(F=5, k=16, 1 input, goal re-read, deep supervision, 12 epochs: ``experiments/gppn_ablation.py
--variants deep,value``) it raised per-cell accuracy from 0.813 to 0.854 and rollout success
from 56.0 / 89.0 / 32.1 % to 78.7 / 96.3 / 40.4 %, at the same step time. The read must include
the LSTM's cell state ``c``: from ``h`` alone (bounded by tanh) the same run reached 0.733 and
47.7 / 72.3 / 31.1 %. ``c`` is unbounded and, with the forget gate near 1, can count the steps
since the wavefront passed a cell, a distance.

With the value head, a 3x3 recurrence kernel at twice the steps beat F=5 (same 28x28 run, k=32
against 16, deep supervision at 1 cell per step, the reach of F=3): per-cell accuracy 0.884,
success 80.6 / 97.9 / 67.4 % against 78.7 / 96.3 / 40.4 %, in 560 s against 323 s. A wider
kernel lets a cell read cells behind a wall, which a step must then learn to ignore; F=3
reads only the cells one move away, as the movement model does, and house maps (rooms, doors)
gained most.

The recurrence does not settle to a fixed point: most channels of ``c`` keep counting, by
about 1 per step, at every cell the goal's influence has reached, and the cost to go is read
from those counts. Run for more steps than it trained for, the counts drift apart and every
cell gets worse, the goal's neighbours too. The masked GPPN of an earlier 64x64 recipe's first stage
(32x32 maps, k=48) rolled out on 32x32 maps at k=48 / 64 / 96 succeeded on 80.3 / 74.0 /
49.0 % of them (mean of the families, 100 maps each); trained on at k=96, it got 89.3 / 76.0 /
44.7 % at k=96 / 128 / 192, and its per-cell accuracy at k=192 fell to 0.87-0.89 at every
cost to goal. So the shipped recipe raises k in stages (32, 64, 96 on 28x28 maps, then 160 on
64x64 maps) and runs at the k it trained last. An LSTM cell without a forget gate (``c`` never decays, so a count could not
leak) learned far worse: 28x28, 4 epochs, per-cell accuracy 0.648 and mean success 36.8 %
against 0.809 and 63.1 % (not kept). Training at these k is also fragile: a 32x32 stage at k=96
that reached validation accuracy 0.974 after one epoch fell to 0.544 in its second, with the
train loss going from 0.3 to 9 within 10 steps, while no parameter moved by more than 0.02.
The best epoch by validation is what a stage keeps.
``legal_reads`` drops, at every step, what a cell reads from a diagonal neighbour past a
blocked corner, so the recurrence follows the movement model exactly. On the 28x28 recipe (all
four stages with it) it raised uniform maps' optimal rate from every cell from 92.3 to 93.7 %
and cut their wrong cells from 893 to 848 of 61631: most remaining errors pick a move less
than 0.6 worse than the best, a cost to go not precise enough, not a read through a corner.
Counting moves instead (``unit_cost``, the GPPN paper's measure) removes those near-ties.
The recurrence runs in channels-first (NCHW) layout, about 1.5x faster for fwd+bwd on the CPU
than NHWC; its cost is dominated by the per-cell ``4 hidden^2`` LSTM matmul, so on a CPU keep
``hidden`` small (16-32) and on a GPU use the paper's 150.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx

from pbjax.moves import move_costs, moves
from pbjax.nets.common import GOAL_LOGIT, grid_inputs, neighbours, shift_cells, take_goal_step

__all__ = ["GPPN"]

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
        out keeping their state; this class used 0 before). On the 28x28 maps of the
        docstring it raised 12-epoch per-cell accuracy 0.603 -> 0.680 and rollout success
        24.7 -> 45.9 %.
      goal_every_step: the recurrence conv also reads the goal one-hot at every step (the
        paper's reads only ``h``; this class adds the free map). Without it the goal reaches
        the recurrence only through ``h0, c0``, and a small LSTM may blur it over many steps.
      value_head: the move logits are ``-(beta * |a| + d(s + a))`` for a learned cost to go
        ``d``, read linearly from ``[h, c]`` (see above), instead of a conv of ``h``;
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
        beside the diagonal free; with ``connectivity`` 4, never). Needs ``kernel`` 3 (each
        tap one move) and ``mask_blocked`` (which already zeroes what a blocked neighbour
        gives), so every read follows a legal move. A plain conv reads a diagonal neighbour
        past a blocked corner, and a linear read cannot drop it only when the corner is
        blocked: most wrong moves of the 28x28 GPPN without it were ones that would be
        optimal if paths could cut corners (with it, fewer, but not many fewer: see above).
        No parameters: a model trained without it may go on with it.
      unit_cost: the value head's step costs ``|a|`` are 1 for every move (the movement model
        that counts moves) instead of the moves' Euclidean lengths.
      connectivity: 4 or 8, the number of policy outputs.
      rngs: ``nnx.Rngs`` for initialisation (keyword).

    Call: ``model(occupancy: bool[B, H, W], goal: int[B, 2]) -> float32[B, H, W, K_moves]``.
    With ``steps`` (a tuple of step numbers in ``1..k``), the policy head also reads the
    state after each of those steps: ``model(occupancy, goal, steps=(8, 16)) ->
    float32[len(steps), B, H, W, K_moves]`` (for deep supervision; the final step is ``k``).
    """

    def __init__(self, *, k: int = 20, hidden: int = 150, kernel: int = 9, connectivity: int = 8, inputs: int = 1,
                 policy_kernel: int = 1, forget_bias: float = 1.0, goal_every_step: bool = False, value_head: bool = False,
                 mask_blocked: bool = False, goal_step: bool = False, legal_reads: bool = False, unit_cost: bool = False,
                 rngs: nnx.Rngs):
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
        self.connectivity = int(connectivity)
        self.hidden = int(hidden)
        self.value_head = bool(value_head)
        self.goal_every_step = bool(goal_every_step)
        self.mask_blocked = bool(mask_blocked)
        self.n_actions = len(moves(2, connectivity))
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
        self.moves = tuple(map(tuple, moves(2, connectivity).tolist()))
        self.goal_step = bool(goal_step)
        # 1x1: a Linear, as the checkpoints saved before policy_kernel existed
        if value_head:
            self.step_cost = (1.0,) * self.n_actions if unit_cost else tuple(float(x) for x in move_costs(2, connectivity))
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
        legal = [shift_cells(f, (m[0], 0)) * shift_cells(f, (0, m[1])) if self.connectivity == 8 else jnp.zeros_like(f) for m in DIAGONALS]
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
                inp = inp + sum(legal[:, d] * shift_cells(p[:, d], m) for d, m in enumerate(DIAGONALS))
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
