"""WPN-view with a learned cost to go beyond what it has seen: a connectivity prior.

    python experiments/wpn_view_cost_to_go.py --train-n 300 --n 100

The shipped ``wpn_view`` replans on the map as seen, unseen cells counting as free
(docs/learned-planners.md §6). Costs on single unseen cells (``wpn_view_unseen_cost.py``,
``wpn_view_learned_prior.py``) cannot say what makes its house-map detours: whether the way
through a room seen from one door leads on. Here a network predicts, from the partial map,
how much longer the way to the goal from each unseen cell is on the true map than on the
seen one, and the agent heads for the unseen cell where what it knows plus what the network
predicts is least:

1. **Frontier planning.** Each round after the first (which is WPN on the first view, as
   shipped) plans from the agent's cell ``a``: ``D_seen`` is the cost from ``a`` through cells
   seen free, ``D_opt`` the cost to the goal on the seen map with unseen cells free (what
   the shipped planner plans by), and an unseen cell ``u`` entered from a seen free cell ``f``
   costs ``D_seen(f) + step + D(u)`` with ``D(u) = D_opt(u) exp(r(u))``: ``r = 0`` in the
   ``optimistic`` mode (the shipped planner's costs), the network's ``r`` in the ``learned``
   mode, and ``D(u)`` the true cost to go in the ``oracle`` mode, which reads the true map (a
   check of the machinery and the bound a perfect prior would reach, not a planner). The
   goal, when reached through seen cells, costs ``D_seen(goal)``. The plan is the cheapest
   (ties to the ``f`` farthest from the agent): through seen cells to ``f``, into ``u``, then
   ``D_opt``'s way to the goal. The agent walks it (``wpn_view``'s walk, which stops where the
   rays show a cell of the plan blocked) for at most ``--moves`` moves (``replan_every``) and
   plans again, so new views change the choice.
2. **Views.** The ``optimistic`` mode plans ``--train-n`` generated 64x64 maps per family
   under the training seed (never the evaluation's); each round's partial maps are kept.
3. **Network.** A fully convolutional network (dilated 3x3 convolutions, receptive field
   beyond the map) reads a partial map (seen free, seen blocked, unseen, the goal, ``D_opt``)
   and gives ``r >= 0`` at every cell; trained with optax Adam on the squared error against
   ``log(D_true / D_opt)`` (capped at ``log 4``; ``D_true`` the true map's cost to go, from
   :func:`pbjax.train.label.cost_to_go`), on unseen cells next to seen free ones (weight 1)
   and other unseen cells (weight ``--far-weight``), each batch turned by one of the square's
   eight symmetries. The held-out views' loss is printed beside that of ``r = 0``.
4. **Evaluation.** ``--n`` held-out maps per family (seed ``--seed``, the other experiments'
   maps), each mode's success, mean and median deviation and replans beside the shipped
   planner.

An experiment, not a planner.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from wpn_view_learned_prior import fit_views, make_dilated  # noqa: E402
from wpn_view_unseen_cost import held_out, report  # noqa: E402

FAMILIES = ("uniform", "block", "house")
MODES = ("optimistic", "learned", "oracle")
#: the most the network's ratio D_true / D_opt is asked to reach (unreachable cells included)
RATIO_CAP = 4.0


def _fields(blocked, looked, pos, goal):
    """``(d_opt, d_seen)``: cost to ``goal`` on the seen map (unseen cells free) and cost from
    ``pos`` through cells seen free, ``float32[n, H, W]`` (inf: unreachable or blocked)."""
    import jax.numpy as jnp

    from pbjax.train.label import cost_to_go

    blocked = jnp.asarray(blocked)
    d_opt = cost_to_go(blocked, goal)
    d_seen = cost_to_go(blocked | ~jnp.asarray(looked), pos)
    return d_opt, d_seen


def net_input(blocked, looked, goal, d_opt):
    """``float32[n, H, W, 6]``: seen free, seen blocked, unseen, the goal's cell, ``D_opt`` over
    ``H + W`` (0 where infinite) and whether it is finite."""
    import jax.numpy as jnp

    blocked, looked = jnp.asarray(blocked), jnp.asarray(looked)
    n, h, w = blocked.shape
    g = jnp.zeros((n, h, w), bool).at[jnp.arange(n), goal[:, 0], goal[:, 1]].set(True)
    fin = jnp.isfinite(d_opt)
    return jnp.stack([looked & ~blocked, blocked, ~looked, g, jnp.where(fin, d_opt / (h + w), 0.0), fin], -1).astype(jnp.float32)


def frontier(blocked, looked):
    """``bool[n, H, W]``: unseen cells with a seen free cell among their 8 neighbours."""
    import jax.numpy as jnp

    from pbjax.grid.cells import shift
    from pbjax.moves import MOVINGAI

    free = jnp.asarray(looked) & ~jnp.asarray(blocked)
    near = jnp.zeros_like(free)
    for m in MOVINGAI.moves(2):
        near = near | shift(free, m, False)
    return near & ~jnp.asarray(looked)


def targets(blocked, looked, d_opt, d_true, far_weight: float):
    """``(y, weight)``: ``log(D_true / D_opt)`` capped at ``log RATIO_CAP`` on unseen cells with
    a finite, positive ``D_opt``, weighted 1 on the frontier, ``far_weight`` elsewhere, 0 on
    seen cells."""
    import jax.numpy as jnp

    unseen = ~jnp.asarray(looked)
    ok = unseen & jnp.isfinite(d_opt) & (d_opt > 0)
    ratio = jnp.where(ok, jnp.minimum(d_true, RATIO_CAP * d_opt) / jnp.where(ok, d_opt, 1.0), 1.0)
    y = jnp.log(jnp.maximum(ratio, 1.0))
    wgt = jnp.where(ok, jnp.where(frontier(blocked, looked), 1.0, far_weight), 0.0)
    return y, wgt


def choose(blocked, looked, pos, goal, d_opt, d_seen, d_hat):
    """The frontier choice of every problem: ``(kind, f, u, cost)`` with ``kind`` 1 (the goal
    through seen cells), 2 (through ``f`` into the unseen ``u``) or 0 (no way: the goal is
    unreachable on the seen map), ``int32[n, 2]`` cells and ``float32[n]`` costs."""
    import jax.numpy as jnp

    from pbjax.grid.cells import shift
    from pbjax.grid.legal import legal_moves
    from pbjax.moves import MOVINGAI

    blocked, looked = jnp.asarray(blocked), jnp.asarray(looked)
    n, h, w = blocked.shape
    moves, costs = MOVINGAI.moves(2), MOVINGAI.costs(2)
    legal = legal_moves(blocked)
    d_u = jnp.where(~looked, d_hat, jnp.inf)
    cand = jnp.stack([jnp.where(legal[..., k], d_seen + costs[k] + shift(d_u, m, jnp.inf), jnp.inf)
                      for k, m in enumerate(moves)], -1).reshape(n, -1)
    c_best = cand.min(1)
    # ties (within 0.1 %) go to the unseen cell entered from the seen cell farthest from the agent
    # (A*'s deepest-first): the cheapest ways into the unknown are many in open space, and the
    # unseen cells near the agent are mostly those in an obstacle's shadow
    depth = jnp.broadcast_to(d_seen[..., None], (n, h, w, len(moves))).reshape(n, -1)
    tied = cand <= (c_best + 1e-3 * jnp.maximum(c_best, 1.0))[:, None]
    best = jnp.argmax(jnp.where(tied, depth, -1.0), 1)
    cell, k = best // len(moves), best % len(moves)
    f = jnp.stack([cell // w, cell % w], -1)
    u = f + jnp.asarray(moves)[k]
    c_goal = d_seen[jnp.arange(n), goal[:, 0], goal[:, 1]]
    kind = jnp.where(jnp.isfinite(c_goal) & (c_goal <= c_best), 1, jnp.where(jnp.isfinite(c_best), 2, 0))
    return kind, f.astype(jnp.int32), u.astype(jnp.int32), jnp.minimum(c_goal, c_best)


class FrontierReplanner:
    """Turns a ``wpn_view`` planner made with ``trace=True`` into the frontier planner of the
    module docstring: its replanning search and its walk are replaced on the instance.

    Args:
      planner: the ``wpn_view`` planner (``trace=True``, so it keeps the seen cells).
      mode: one of :data:`MODES`.
      predict: ``predict(x float32[n, H, W, 6]) -> r float32[n, H, W]`` for the ``learned`` mode.
      true_cost: ``float32[B, H, W]`` true cost to go of the batch's problems (``oracle`` mode).
      record: a list that receives ``(act, blocked, looked, d_opt)`` of every round, or None.
    """

    def __init__(self, planner, mode: str, predict=None, true_cost=None, record=None):
        if mode not in MODES:
            raise ValueError(f"mode: one of {MODES}, got {mode!r}")
        self.mode, self.predict, self.true_cost, self.record = mode, predict, true_cost, record
        self.planner = planner
        self.state = {}
        self._walk = planner._walk
        planner._walk, planner._seen_astar = self.walk, self.search

    def walk(self, framed, known, seen, walked, wlen, act, plan, plen, rays):
        """The planner's walk, keeping its seen cells for the next search."""
        self.state["seen"] = seen
        return self._walk(framed, known, seen, walked, wlen, act, plan, plen, rays)

    def search(self, known, act, pos, goal, visited):
        import jax.numpy as jnp

        from pbjax.train.label import dense_labels, optimal_trajectories

        b, h, w = known.shape
        m = len(act)
        sel = np.concatenate([act, np.full(b - m, act[0])])  # one shape per batch: compiles once
        blocked = known[sel]
        looked = self.state["seen"][sel] | blocked
        p = np.concatenate([pos, np.repeat(pos[:1], b - m, 0)]).astype(np.int32)
        g = np.concatenate([goal, np.repeat(goal[:1], b - m, 0)]).astype(np.int32)
        d_opt, d_seen = _fields(blocked, looked, jnp.asarray(p), jnp.asarray(g))
        if self.record is not None:
            self.record.append((act.copy(), blocked[:m].copy(), looked[:m].copy(), np.asarray(d_opt)[:m]))
        if self.mode == "optimistic":
            d_hat = d_opt
        elif self.mode == "learned":
            d_hat = d_opt * jnp.exp(self.predict(net_input(blocked, looked, jnp.asarray(g), d_opt)))
        else:
            d_hat = jnp.asarray(self.true_cost[sel])
        kind, f, u, _ = choose(blocked, looked, jnp.asarray(p), jnp.asarray(g), d_opt, d_seen, d_hat)
        kind = np.asarray(kind)
        via = np.where((kind == 1)[:, None], g, np.asarray(f))
        lab_seen = dense_labels(jnp.asarray(blocked) | ~jnp.asarray(looked), d_seen)
        back = optimal_trajectories(lab_seen, jnp.asarray(via), jnp.asarray(p), max_len=2 * (h + w) + h * w // 8)
        on = optimal_trajectories(dense_labels(jnp.asarray(blocked), d_opt), u, jnp.asarray(g), max_len=h * w // 2)
        bc, bl = np.asarray(back["cells"]), np.asarray(back["length"])
        oc, ol = np.asarray(on["cells"]), np.asarray(on["length"])
        paths, plen = [], np.zeros(m, np.int32)
        for i in range(m):
            if kind[i] == 0:
                q = pos[i][None].astype(np.int32)
            else:
                q = bc[i, : bl[i] + 1][::-1]
                if kind[i] == 2:  # then D_opt's way on: walked only as far as the next round, and
                    q = np.concatenate([q, oc[i, : ol[i] + 1]])  # checked by the rays as the agent goes
                plen[i] = len(q)
            paths.append(q)
        t = max(len(q) for q in paths)
        out = np.stack([np.concatenate([q, np.repeat(q[-1:], t - len(q), 0)]) for q in paths])
        return out, plen, np.isfinite(np.asarray(d_seen)[:m]).reshape(m, -1).sum(1), visited


def make_planner(problems, mode: str, moves: int, predict=None, record=None):
    """A ``wpn_view`` (trace on; up to ``4 (H + W)`` rounds, as a round walks at most ``moves``
    moves) replanning as a :class:`FrontierReplanner` on ``problems``."""
    from pbjax import planners as P
    from pbjax.train.label import cost_to_go

    h, w = problems.shape
    planner = P.make("wpn_view", trace=True, max_replans=4 * (h + w), replan_every=moves)
    true_cost = None
    if mode == "oracle":
        true_cost = np.asarray(cost_to_go(problems.occupancy, problems.goal))
    FrontierReplanner(planner, mode, predict=predict, true_cost=true_cost, record=record)
    return planner


def make_net(channels: int, seed: int):
    """The cost-to-go network: ``model(x float32[n, H, W, 6]) -> r float32[n, H, W]`` (>= 0;
    receptive field 129 cells)."""
    from flax import nnx

    return make_dilated(6, channels, (1, 2, 4, 8, 16, 32, 1), seed, out=nnx.softplus)


def weighted_mse(r, y, wgt):
    """The ``wgt``-weighted mean of ``(r - y) ** 2``."""
    return (wgt * (r - y) ** 2).sum() / wgt.sum().clip(1.0)


def views_dataset(record, maps, goals, far_weight: float):
    """The recorded rounds as training arrays: ``(x float32[N, H, W, 6], y, weight)``."""
    import jax.numpy as jnp

    from pbjax.train.label import cost_to_go

    d_true = cost_to_go(jnp.asarray(maps), jnp.asarray(goals))
    xs, ys, ws = [], [], []
    for act, blocked, looked, d_opt in record:
        d_opt = jnp.asarray(d_opt)
        g = jnp.asarray(goals[act])
        xs.append(np.asarray(net_input(blocked, looked, g, d_opt)))
        y, wgt = targets(blocked, looked, d_opt, d_true[act], far_weight)
        ys.append(np.asarray(y))
        ws.append(np.asarray(wgt))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ws)


def train_net(x, y, wgt, *, steps: int, batch: int, channels: int, seed: int):
    """Fits the network to the views: ``(model, seconds)``."""
    model = make_net(channels, seed)
    secs = fit_views(model, lambda m, xb, yb, wb: weighted_mse(m(xb), yb, wb), (x, y, wgt), steps=steps, batch=batch,
                     seed=seed)
    return model, secs


def predictor(model):
    """``predict(x) -> r`` in one jitted call per shape."""
    import jax
    from flax import nnx

    graphdef, state = nnx.split(model)
    run = jax.jit(lambda s, x: nnx.merge(graphdef, s)(x))
    return lambda x: run(state, x)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--families", default=",".join(FAMILIES))
    p.add_argument("--modes", default=",".join(MODES), help=f"comma-separated modes of {MODES}")
    p.add_argument("--moves", default="1,8", help="comma-separated moves walked per round before planning again")
    p.add_argument("--train-moves", type=int, default=8, help="moves per round of the runs that record the views")
    p.add_argument("--train-n", type=int, default=300, help="training maps per family (64x64, generated)")
    p.add_argument("--train-seed", type=int, default=2026, help="seed of the training maps and of the network")
    p.add_argument("--steps", type=int, default=2000, help="training steps")
    p.add_argument("--batch", type=int, default=16, help="views per training step")
    p.add_argument("--channels", type=int, default=24, help="channels of the network's convolutions")
    p.add_argument("--far-weight", type=float, default=0.2, help="loss weight of unseen cells off the frontier")
    p.add_argument("--dagger", type=int, default=0,
                   help="rounds that add the learned mode's own views (on the training maps) and train steps/2 more")
    p.add_argument("--n", type=int, default=100, help="evaluation maps per family (64x64, generated)")
    p.add_argument("--seed", type=int, default=12345, help="seed of the evaluation maps")
    args = p.parse_args(argv)
    families = [f for f in args.families.split(",") if f]
    modes = [m for m in args.modes.split(",") if m]
    if not modes or any(m not in MODES for m in modes):
        p.error(f"--modes: comma-separated names of {MODES}, got {args.modes!r}")
    try:
        moves = [int(v) for v in args.moves.split(",") if v.strip()]
    except ValueError:
        p.error(f"--moves: comma-separated integers, got {args.moves!r}")
    if not moves or min(moves) < 1:
        p.error(f"--moves: integers >= 1, got {args.moves!r}")
    if min(args.train_n, args.n, args.steps, args.batch, args.channels, args.train_moves) < 1 or args.seed == args.train_seed:
        p.error("--train-n, --n, --steps, --batch, --channels, --train-moves: >= 1; --seed and --train-seed must differ")
    if not args.far_weight >= 0 or args.dagger < 0:
        p.error("--far-weight: a number >= 0; --dagger: >= 0")

    import jax

    from pbjax import eval as ev

    predict = None
    if "learned" in modes:
        t = time.perf_counter()
        train, _, _ = ev.generate_families(families, jax.random.key(args.train_seed), args.train_n, shape=(64, 64))
        record = []
        make_planner(train, "optimistic", args.train_moves, record=record).plan(jax.random.key(0), train)
        x, y, wgt = views_dataset(record, np.asarray(train.occupancy), np.asarray(train.goal), args.far_weight)
        order = np.random.default_rng(args.train_seed).permutation(len(x))
        held, fit = order[: max(len(x) // 10, 1)], order[max(len(x) // 10, 1):]
        print(f"views: {len(x)} partial maps from {train.batch_size} training maps ({time.perf_counter() - t:.0f} s); "
              f"{len(held)} held out", flush=True)
        model, secs = train_net(x[fit], y[fit], wgt[fit], steps=args.steps, batch=args.batch, channels=args.channels,
                                seed=args.train_seed)
        predict = predictor(model)
        r = np.concatenate([np.asarray(predict(x[held][i : i + 64])) for i in range(0, len(held), 64)])
        yh, wh = y[held], wgt[held]
        front = wh == 1.0

        def loss(q, mask):
            return float(((q - yh) ** 2 * mask).sum() / max(mask.sum(), 1))

        print(f"network: trained in {secs:.0f} s; held-out frontier loss {loss(r, front):.4f} against "
              f"{loss(np.zeros_like(r), front):.4f} for r = 0", flush=True)
        xf, yf, wf = x[fit], y[fit], wgt[fit]
        for d in range(args.dagger):  # the learned mode's own views join the training set
            t = time.perf_counter()
            record = []
            make_planner(train, "learned", args.train_moves, predict=predict, record=record).plan(jax.random.key(0), train)
            xd, yd, wd = views_dataset(record, np.asarray(train.occupancy), np.asarray(train.goal), args.far_weight)
            xf, yf, wf = np.concatenate([xf, xd]), np.concatenate([yf, yd]), np.concatenate([wf, wd])
            secs = fit_views(model, lambda mdl, xb, yb, wb: weighted_mse(mdl(xb), yb, wb), (xf, yf, wf),
                             steps=max(args.steps // 2, 1), batch=args.batch, seed=args.train_seed + 1 + d)
            predict = predictor(model)
            r = np.concatenate([np.asarray(predict(x[held][i : i + 64])) for i in range(0, len(held), 64)])
            print(f"dagger {d + 1}: {len(xd)} views of the learned mode ({time.perf_counter() - t - secs:.0f} s), "
                  f"{len(xf)} in all; trained {secs:.0f} s more; held-out frontier loss {loss(r, front):.4f}", flush=True)

    for fam in families:
        problems, opt = held_out(fam, args.n, args.seed)
        for k in moves:
            for mode in modes:
                report(make_planner(problems, mode, k, predict=predict), problems, opt, f"{fam:8s} frontier, {mode}, {k} moves")
    return 0


if __name__ == "__main__":
    sys.exit(main())
