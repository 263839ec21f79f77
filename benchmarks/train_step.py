"""Speed of one training step (forward + backward + optax update) of VIN and GPPN.

Prints, per model configuration, the compile time (first call) and the median over
``--repeats`` timed steps (after ``block_until_ready``) in ms per map, at ``--shape`` with
``--batch`` maps per step. The same-run baseline is a plain flax VIN at the same size, whose
value-iteration conv is an NHWC ``nnx.Conv`` over the concatenated ``[r, v]`` channels (the
textbook implementation) instead of pbjax's NCHW kernel with ``W_r * r`` hoisted out of the
loop.

Example::

    python benchmarks/train_step.py                                # 64x64, VIN K=40 150 ch vs smaller
    python benchmarks/train_step.py --shape 28x28 --batch 16 --repeats 3
    python benchmarks/train_step.py --shape 28x28 --batch 16 --no-baseline  # GPPN with 1 vs 4 LSTM inputs
"""

from __future__ import annotations

import argparse
import statistics

import jax
import jax.numpy as jnp
from flax import nnx

from pbjax.moves import moves
from pbjax.nets import GPPNConfig, VINConfig, grid_inputs
from pbjax.timing import timed
from pbjax.train import TrainConfig
from pbjax.train.fit import _compile_key, _functions


class PlainVIN(nnx.Module):
    """The textbook flax VIN (baseline): q = Conv([r, v]) inside the loop."""

    def __init__(self, *, k, h_channels, q_channels=10, connectivity=8, rngs):
        self.k = k
        self.h = nnx.Conv(2, h_channels, (3, 3), rngs=rngs)
        self.r = nnx.Conv(h_channels, 1, (1, 1), use_bias=False, rngs=rngs)
        self.q = nnx.Conv(2, q_channels, (3, 3), use_bias=False, rngs=rngs)
        self.policy = nnx.Linear(q_channels, len(moves(2, connectivity)), rngs=rngs)

    def __call__(self, occ, goal):
        r = self.r(self.h(grid_inputs(occ, goal)))
        v = jnp.zeros_like(r)
        for _ in range(self.k):
            q = self.q(jnp.concatenate([r, v], -1))
            v = jnp.max(q, -1, keepdims=True)
        return self.policy(self.q(jnp.concatenate([r, v], -1)))


def _batch(key, b, shape, k_moves):
    occ = jax.random.uniform(key, (b,) + shape) < 0.2
    goal = jnp.tile(jnp.asarray([[shape[0] // 2, shape[1] // 2]]), (b, 1))
    occ = occ.at[jnp.arange(b), goal[:, 0], goal[:, 1]].set(False)
    labels = jax.random.uniform(jax.random.fold_in(key, 1), (b,) + shape + (k_moves,)) < 0.3
    # cost_to_go (read only by deep supervision): the Chebyshev distance to the goal, so each
    # deep-supervised step scores a disc of the map that grows with the step, as on real maps
    ii, jj = jnp.meshgrid(jnp.arange(shape[0]), jnp.arange(shape[1]), indexing="ij")
    cost = jnp.maximum(jnp.abs(ii - shape[0] // 2), jnp.abs(jj - shape[1] // 2)).astype(jnp.float32)
    return {"occupancy": occ, "goal": goal.astype(jnp.int32), "labels": labels & ~occ[..., None],
            "cost_to_go": jnp.broadcast_to(cost, (b,) + shape)}


def _time(step, params, opt_state, batch, repeats):
    (p, o, m), compile_s = timed(step, params, opt_state, batch)
    ts = []
    for _ in range(repeats):
        (p, o, m), seconds = timed(step, p, o, batch)
        ts.append(seconds)
    return compile_s, statistics.median(ts)


def _plain_step(cfg, key):
    from pbjax.train.fit import make_train_step, pure_apply
    from pbjax.train.optim import make_optimizer

    m = cfg.model
    model = PlainVIN(k=m.k, h_channels=m.channels, q_channels=m.q_channels, rngs=nnx.Rngs(params=jax.random.key(0, impl="rbg")))
    apply, params = pure_apply(model)
    tx = make_optimizer(cfg.optim)
    return make_train_step(apply, tx, cfg), params, tx.init(params)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--shape", default="64x64")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--full-gppn", action="store_true", help="also time GPPN with 150 hidden channels (slow on a CPU)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the plain-flax VIN baseline")
    ap.add_argument("--only", default="", help="time only the configs whose name contains this text")
    a = ap.parse_args(argv)
    shape = tuple(int(x) for x in a.shape.split("x"))
    configs = [
        ("vin K=40 150ch", TrainConfig(model=VINConfig(k=40, channels=150))),
        ("vin K=40 32ch", TrainConfig(model=VINConfig(k=40, channels=32))),
        ("vin K=20 32ch", TrainConfig(model=VINConfig(k=20, channels=32))),
        ("gppn K=20 32h F=5", TrainConfig(model=GPPNConfig(k=20, channels=32, kernel=5))),
        ("gppn K=16 16h F=5", TrainConfig(model=GPPNConfig(k=16, channels=16, kernel=5))),
        ("gppn K=16 16h F=5 4in", TrainConfig(model=GPPNConfig(k=16, channels=16, kernel=5, lstm_inputs=4))),
        ("gppn K=24 16h F=7 4in", TrainConfig(model=GPPNConfig(k=24, channels=16, kernel=7, lstm_inputs=4))),
        ("gppn K=24 F=7 4in goal", TrainConfig(model=GPPNConfig(k=24, channels=16, kernel=7, lstm_inputs=4, goal_every_step=True))),
        ("gppn ... goal head3", TrainConfig(model=GPPNConfig(k=24, channels=16, kernel=7, lstm_inputs=4, goal_every_step=True,
                                            policy_kernel=3))),
        ("gppn ... head3 deep4", TrainConfig(model=GPPNConfig(k=24, channels=16, kernel=7, lstm_inputs=4, goal_every_step=True,
                                             policy_kernel=3, deep_every=4))),
        ("gppn ... head3 deep2", TrainConfig(model=GPPNConfig(k=24, channels=16, kernel=7, lstm_inputs=4, goal_every_step=True,
                                             policy_kernel=3, deep_every=2))),
        ("gppn ... value deep2", TrainConfig(model=GPPNConfig(k=24, channels=16, kernel=7, lstm_inputs=4, goal_every_step=True,
                                             value_head=True, deep_every=2))),
        ("gppn K=48 F=3 value deep2", TrainConfig(model=GPPNConfig(k=48, channels=16, kernel=3, lstm_inputs=4, goal_every_step=True,
                                                  value_head=True, deep_every=2, deep_speed=1.0))),
    ]
    if a.only:
        configs = [c for c in configs if a.only in c[0]]
    if a.full_gppn:
        configs.append(("gppn K=20 150h F=9", TrainConfig(model=GPPNConfig(k=20, channels=150, kernel=9))))
    batch = _batch(jax.random.key(0), a.batch, shape, 8)
    print(f"device {jax.devices()[0].device_kind}; shape {shape}; batch {a.batch}; median of {a.repeats} steps")
    print(f"{'config':<26} {'compile s':>9} {'ms/step':>9} {'ms/map':>8}")
    rows = []
    if not a.no_baseline:
        step, params, opt_state = _plain_step(configs[0][1], jax.random.key(0))
        c, t = _time(step, params, opt_state, batch, a.repeats)
        rows.append(("plain flax vin K=40 150ch", c, t))
        print(f"{rows[-1][0]:<26} {c:>9.1f} {t * 1e3:>9.1f} {t * 1e3 / a.batch:>8.2f}", flush=True)
    for name, cfg in configs:
        apply, init, tx, step, _ = _functions(_compile_key(cfg))
        params = init(jax.random.key(0))
        c, t = _time(step, params, tx.init(params), batch, a.repeats)
        rows.append((name, c, t))
        print(f"{name:<26} {c:>9.1f} {t * 1e3:>9.1f} {t * 1e3 / a.batch:>8.2f}", flush=True)
    if not a.no_baseline and len(rows) > 1 and rows[1][0] == "vin K=40 150ch":
        print(f"speed-up of pbjax vin K=40 150ch over the plain flax baseline: {rows[0][2] / rows[1][2]:.2f}x")


if __name__ == "__main__":
    main()
