"""WPN-view with a learned prior over unseen cells: does predicting the unseen map lower its deviation?

    python experiments/wpn_view_learned_prior.py --train-n 300 --n 100 --lambdas 1,3,10

The shipped ``wpn_view`` replans on the map as seen, unseen cells counting as free
(docs/learned-planners.md §6); a uniform cost on unseen cells (``wpn_view_unseen_cost.py``)
trades the house maps' detours for the uniform maps' short cuts. Here the cost of an unseen
cell comes from a network that has learned what the map families look like behind what the
rays showed:

1. **Views.** ``wpn_view`` (``trace=True``) plans ``--train-n`` generated 64x64 maps per
   family under the training seed (never the evaluation's); every replanning round records
   each of its problems' partial map (cells seen free, cells seen blocked, cells unseen) and
   the true map: the partial maps the planner replans on.
2. **Prior.** A small fully convolutional network (dilated 3x3 convolutions, receptive field
   65 cells) reads a partial map and gives each cell a probability of being blocked; trained
   with optax Adam on the binary cross-entropy over unseen cells, each batch turned by one
   of the square's eight symmetries, drawn at random. The held-out views' loss is printed beside that
   of the best constant (the unseen cells' blocked fraction in the training views).
3. **Replanning.** The replanning rounds search (``wpn_view_unseen_cost.dijkstra``) with a
   step into an unseen cell costing its length times ``1 + lam * f(p)``, ``p`` the prior's
   probability that the cell is blocked and ``f`` one of ``--forms``: ``linear`` (``f = p``),
   ``odds`` (``p / (1 - p)``: a cell the prior is sure of is as good as a wall) or
   ``threshold`` (1 where ``p > 0.5``, else 0: only the cells the prior calls blocked cost
   more), for each ``lam`` of ``--lambdas``, on ``--n`` held-out maps per family (seed ``--seed``, the
   unseen-cost experiment's maps); each prints success, mean and median deviation beside the
   shipped planner.

An experiment, not a planner: the searches run in Python, one problem at a time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from wpn_view_unseen_cost import held_out, report, with_unseen_cost  # noqa: E402

FAMILIES = ("uniform", "block", "house")
#: f(p) of the unseen-cell factor 1 + lam f(p), p the prior's blocked probability
FORMS = {
    "linear": lambda p: p,
    "odds": lambda p: p / np.maximum(1.0 - p, 1e-6),
    "threshold": lambda p: (p > 0.5).astype(np.float64),
}


def partial_input(blocked: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """``float32[n, H, W, 3]``: one-hot (seen free, seen blocked, unseen) of partial maps."""
    free = seen & ~blocked
    return np.stack([free, blocked, ~(seen | blocked)], -1).astype(np.float32)


def record_views(problems, planner):
    """Runs ``planner`` on ``problems`` with every replanning round's partial maps recorded:
    ``(inputs float32[N, H, W, 3], truth bool[N, H, W])``."""
    import jax

    maps = np.asarray(problems.maps)
    rows = np.arange(problems.batch_size) if problems.map_index is None else np.asarray(problems.map_index)
    xs, ys = [], []

    def record(act, blocked, seen):
        xs.append(partial_input(blocked, seen))
        ys.append(maps[rows[act]])
        return np.ones(blocked.shape)

    with_unseen_cost(planner, record)
    planner.plan(jax.random.key(0), problems)
    return np.concatenate(xs), np.concatenate(ys)


def make_dilated(inputs: int, channels: int, dilations, seed: int, out=None):
    """Dilated 3x3 convolutions (ReLU, ``channels`` each, one per dilation) and a 1x1 head:
    ``model(x float32[n, H, W, inputs]) -> float32[n, H, W]``, through ``out`` where given."""
    from flax import nnx

    class Dilated(nnx.Module):
        def __init__(self, rngs):
            ins = (inputs,) + (channels,) * (len(dilations) - 1)
            self.convs = nnx.List([nnx.Conv(i, channels, (3, 3), kernel_dilation=d, padding="SAME", rngs=rngs)
                                   for i, d in zip(ins, dilations)])
            self.head = nnx.Conv(channels, 1, (1, 1), rngs=rngs)

        def __call__(self, x):
            for conv in self.convs:
                x = nnx.relu(conv(x))
            y = self.head(x)[..., 0]
            return y if out is None else out(y)

    return Dilated(nnx.Rngs(seed))


def make_prior(channels: int, seed: int):
    """The prior network: ``model(x float32[n, H, W, 3]) -> float32[n, H, W]`` blocked logits
    (receptive field 65 cells)."""
    return make_dilated(3, channels, (1, 2, 4, 8, 16, 1), seed)


def masked_bce(logits, x, y):
    """Mean binary cross-entropy over the unseen cells (channel 2 of ``x``)."""
    import jax.numpy as jnp
    import optax

    m = x[..., 2]
    return (optax.sigmoid_binary_cross_entropy(logits, y.astype(jnp.float32)) * m).sum() / jnp.maximum(m.sum(), 1.0)


def fit_views(model, loss, arrays, *, steps: int, batch: int, seed: int) -> float:
    """Fits ``model`` (flax nnx) by optax Adam (learning rate 2e-3, cosine decay over ``steps``):
    each step draws ``batch`` rows of ``arrays`` (each ``[N, H, W, ...]``), turns them all by one
    of the square's eight symmetries, drawn at random, and takes a step on ``loss(model, *rows)``.
    Prints the loss ten times; returns the seconds taken."""
    import jax
    import jax.numpy as jnp
    import optax
    from flax import nnx

    opt = nnx.Optimizer(model, optax.adam(optax.cosine_decay_schedule(2e-3, steps)), wrt=nnx.Param)

    @nnx.jit
    def step(model, opt, *rows):
        value, grads = nnx.value_and_grad(lambda m: loss(m, *rows))(model)
        opt.update(model, grads)
        return value

    rng = np.random.default_rng(seed)
    t = time.perf_counter()
    value = None
    for i in range(steps):
        idx = rng.integers(0, len(arrays[0]), batch)
        rows = [a[idx] for a in arrays]
        if rng.random() < 0.5:
            rows = [r.swapaxes(1, 2) for r in rows]
        k = int(rng.integers(4))
        rows = [jnp.asarray(np.ascontiguousarray(np.rot90(r, k, (1, 2)))) for r in rows]
        value = step(model, opt, *rows)
        if (i + 1) % max(steps // 10, 1) == 0:
            print(f"  step {i + 1}/{steps}: loss {float(value):.4f} ({time.perf_counter() - t:.0f} s)", flush=True)
    if value is not None:
        jax.block_until_ready(value)
    return time.perf_counter() - t


def train_prior(x, y, *, steps: int, batch: int, channels: int, seed: int):
    """Fits the prior to the views ``(x, y)``: ``(model, seconds)``."""
    model = make_prior(channels, seed)
    secs = fit_views(model, lambda m, xb, yb: masked_bce(m(xb), xb, yb), (x, y), steps=steps, batch=batch, seed=seed)
    return model, secs


def prior_probabilities(model):
    """A function ``(blocked, seen) -> float32[n, H, W]`` of blocked probabilities (batches padded
    to a multiple of 64 rows, so the network compiles a few times)."""
    import jax
    import jax.numpy as jnp
    from flax import nnx

    graphdef, state = nnx.split(model)
    run = jax.jit(lambda s, x: jax.nn.sigmoid(nnx.merge(graphdef, s)(x)))

    def probs(blocked, seen):
        x = partial_input(blocked, seen)
        n = len(x)
        pad = -n % 64
        x = np.concatenate([x, np.zeros((pad,) + x.shape[1:], np.float32)])
        out = [np.asarray(run(state, jnp.asarray(x[i : i + 256]))) for i in range(0, len(x), 256)]
        return np.concatenate(out)[:n]

    return probs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--families", default=",".join(FAMILIES))
    p.add_argument("--train-n", type=int, default=300, help="training maps per family (64x64, generated)")
    p.add_argument("--train-seed", type=int, default=2026, help="seed of the training maps and of the network")
    p.add_argument("--steps", type=int, default=2000, help="training steps")
    p.add_argument("--batch", type=int, default=16, help="views per training step")
    p.add_argument("--channels", type=int, default=16, help="channels of the prior's convolutions")
    p.add_argument("--n", type=int, default=100, help="evaluation maps per family (64x64, generated)")
    p.add_argument("--seed", type=int, default=12345, help="seed of the evaluation maps")
    p.add_argument("--lambdas", default="1,3,10", help="comma-separated weights lam of the prior (>= 0)")
    p.add_argument("--forms", default="linear",
                   help="comma-separated unseen-cell factors 1 + lam f(p): linear (f = p), odds (p / (1 - p)), "
                        "threshold (p > 0.5)")
    args = p.parse_args(argv)
    try:
        lambdas = [float(v) for v in args.lambdas.split(",") if v.strip()]
    except ValueError:
        p.error(f"--lambdas: comma-separated numbers, got {args.lambdas!r}")
    families = [f for f in args.families.split(",") if f]
    forms = [f for f in args.forms.split(",") if f]
    if not forms or any(f not in FORMS for f in forms):
        p.error(f"--forms: comma-separated names of {sorted(FORMS)}, got {args.forms!r}")
    if not lambdas or any(not v >= 0 for v in lambdas):
        p.error("--lambdas: numbers >= 0")
    if min(args.train_n, args.n, args.steps, args.batch, args.channels) < 1 or args.seed == args.train_seed:
        p.error("--train-n, --n, --steps, --batch, --channels: >= 1; --seed and --train-seed must differ")

    import jax

    from pbjax import eval as ev
    from pbjax import planners as P

    t = time.perf_counter()
    train, _, _ = ev.generate_families(families, jax.random.key(args.train_seed), args.train_n, shape=(64, 64))
    x, y = record_views(train, P.make("wpn_view", trace=True))
    rng = np.random.default_rng(args.train_seed)
    order = rng.permutation(len(x))
    held = order[: max(len(x) // 10, 1)]
    fit = order[len(held):]
    print(f"views: {len(x)} partial maps from {train.batch_size} training maps ({time.perf_counter() - t:.0f} s); "
          f"{len(held)} held out", flush=True)
    model, secs = train_prior(x[fit], y[fit], steps=args.steps, batch=args.batch, channels=args.channels,
                              seed=args.train_seed)
    probs = prior_probabilities(model)
    ph = probs(x[held][..., 1] > 0, x[held][..., 2] == 0)
    m = x[held][..., 2] > 0
    frac = float((y[fit] & (x[fit][..., 2] > 0)).sum() / max((x[fit][..., 2] > 0).sum(), 1))

    def bce(q):
        q = np.clip(q, 1e-6, 1 - 1e-6)
        return float(-(np.where(y[held], np.log(q), np.log(1 - q)) * m).sum() / m.sum())

    print(f"prior: trained in {secs:.0f} s; held-out unseen-cell loss {bce(ph):.4f} against {bce(np.full(ph.shape, frac)):.4f} "
          f"for the constant {frac:.3f}", flush=True)

    for fam in families:
        problems, opt = held_out(fam, args.n, args.seed)
        for form in forms:
            for lam in lambdas:
                planner = with_unseen_cost(P.make("wpn_view", trace=True),
                                           lambda act, blocked, seen, f=FORMS[form], lam=lam: 1.0 + lam * f(probs(blocked, seen)))
                report(planner, problems, opt, f"{fam:8s} prior {form}, lam {lam:g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
