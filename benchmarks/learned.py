"""Inference speed of the learned planners (shipped VIN and GPPN) on generated 64x64 maps.

Prints, per planner, the compile time (first call) apart from the median over ``--repeats``
timed ``plan`` calls (network forward pass in batches + batched greedy rollout, after
``block_until_ready``) in ms per map, with the split between forward pass and rollout, and
the success rate judged by ``pbjax.eval.metrics`` (never by the planner). The same-run
baselines are ``astar`` on the same maps and, with ``--old`` (default on), the formulation
the learned planners ran before ``infer`` and the batched rollout: the networks' training
forward pass ``model(occupancy, goal)`` in the same batches and the per-problem ``vmap``-ed
rollout loop (:func:`rollout_vmap`, kept here), timed in the same run and checked to give
the same paths. For a network whose ``infer`` runs its recurrence in a compiled CPU kernel
(GPPN), the same pass with the recurrence in JAX (``infer(impl="jax")``) is timed alternately
with it too, and its paths compared.

Example::

    python benchmarks/learned.py                     # 100 maps per family, shipped weights
    python benchmarks/learned.py --n 1000 --planners vin
"""

from __future__ import annotations

import argparse
import inspect
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx


@partial(jax.jit, static_argnames=("max_steps", "movement"))
def rollout_vmap(logits, legal, start, goal, *, max_steps, movement):
    """The learned planners' rollout before the batched loop: one ``while_loop`` per problem, ``vmap``-ed."""
    from pbjax.planners.learned import STOP_CAP, STOP_GOAL, STOP_LOOP, STOP_STUCK

    mv = jnp.asarray(movement.moves(2))
    act = jnp.argmax(jnp.where(legal, logits, jnp.finfo(jnp.float32).min), -1)
    has = jnp.any(legal, -1)

    def one(act, has, s, g):
        path0 = jnp.broadcast_to(s, (max_steps + 1, 2))
        vis0 = jnp.zeros(act.shape, bool).at[s[0], s[1]].set(True)

        def body(c):
            t, pos, path, vis, stop = c
            stuck = ~has[pos[0], pos[1]]
            nxt = pos + mv[act[pos[0], pos[1]]]
            loop = vis[nxt[0], nxt[1]]
            move = ~stuck & ~loop
            pos2 = jnp.where(move, nxt, pos)
            path = jnp.where(move, path.at[t + 1].set(nxt), path)
            vis = vis.at[pos2[0], pos2[1]].set(True)
            t2 = t + move.astype(t.dtype)
            stop = jnp.where(stuck, STOP_STUCK, jnp.where(loop, STOP_LOOP, jnp.where(
                jnp.all(pos2 == g), STOP_GOAL, jnp.where(t2 >= max_steps, STOP_CAP, 0))))
            return t2, pos2, path, vis, stop

        stop0 = jnp.where(jnp.all(s == g), STOP_GOAL, 0)
        t, pos, path, vis, stop = jax.lax.while_loop(lambda c: c[4] == 0, body, (jnp.int32(0), s, path0, vis0, stop0))
        path = jnp.where((jnp.arange(max_steps + 1) < t + 1)[:, None], path, path[t])
        return path, t + 1, vis, t, stop

    return jax.vmap(one)(act, has, start, goal)


def old_policy(planner, problems, *, jax_loop: bool = False):
    """``planner.policy`` with the networks' training forward pass (``model(occupancy, goal)``),
    or with ``jax_loop`` the inference pass with the recurrence in JAX (``infer(impl="jax")``,
    for a network whose ``infer`` also has a compiled kernel)."""
    from flax import nnx

    from pbjax.grid.legal import legal_moves

    attr = "_jax_loop_forward" if jax_loop else "_old_forward"
    if not hasattr(planner, attr):
        graphdef = planner._graphdef

        def fwd(st, o, g):
            net = nnx.merge(graphdef, st)
            return net.infer(o, g, impl="jax") if jax_loop else net(o, g), legal_moves(o, movement=planner.movement)

        setattr(planner, attr, jax.jit(fwd))
    b, bs = problems.batch_size, planner.batch_size
    outs = []
    for lo in range(0, b, bs):
        chunk = problems[lo : lo + bs]
        occ, goal = chunk.occupancy, chunk.goal
        n = occ.shape[0]
        if n < bs and b > bs:
            occ = jnp.concatenate([occ, jnp.repeat(occ[:1], bs - n, 0)])
            goal = jnp.concatenate([goal, jnp.repeat(goal[:1], bs - n, 0)])
        lg, lm = getattr(planner, attr)(planner._params, occ, goal)
        outs.append((lg[:n], lm[:n]))
    return jnp.concatenate([o[0] for o in outs]), jnp.concatenate([o[1] for o in outs])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="maps per family (default 100)")
    ap.add_argument("--families", default="uniform,block,house")
    ap.add_argument("--planners", default="vin,gppn")
    ap.add_argument("--batch-size", type=int, default=64, help="maps per forward pass (default 64; at most the number of maps, so no padding rows are timed)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-old", dest="old", action="store_false", help="skip the old formulation's same-run timing")
    args = ap.parse_args(argv)
    if args.n < 1 or args.batch_size < 1 or args.repeats < 1:
        ap.error(f"--n, --batch-size, --repeats: expected integers >= 1, got {args.n}, {args.batch_size}, {args.repeats}")

    from pbjax import eval as ev
    from pbjax import planners as registry
    from pbjax.timing import median_seconds, timed
    from pbjax.planners.learned import rollout

    families = args.families.split(",")
    map_key, plan_key = jax.random.split(jax.random.key(args.seed))
    problems, _, _ = ev.generate_families(families, map_key, args.n, shape=(64, 64))
    b = problems.batch_size
    print(f"device: {jax.devices()[0].device_kind}; {b} maps 64x64 ({', '.join(families)}), batch {min(args.batch_size, b)}")

    base = registry.make("astar")
    _, first = timed(base.plan, plan_key, problems)
    t_base = median_seconds(lambda: base.plan(plan_key, problems), args.repeats)
    print(f"  {'astar':<6} {1e3 * t_base / b:9.3f} ms/map (first call incl. compile {first:.1f} s)  [baseline]")

    for name in args.planners.split(","):
        # a batch larger than the maps would time padding rows too (the planner pads the last batch)
        p = registry.make(name, batch_size=min(args.batch_size, b))
        res, first = timed(p.plan, plan_key, problems)
        t_plan = median_seconds(lambda: p.plan(plan_key, problems), args.repeats)
        t_fwd = median_seconds(lambda: p.policy(problems), args.repeats)
        logits, legal = p.policy(problems)
        cap = p.cap(problems.shape)

        def roll():
            return rollout(logits, legal, problems.start, problems.goal, max_steps=cap, movement=p.movement)

        jax.block_until_ready(roll())  # its own compile (a call outside plan's batching)
        t_roll = median_seconds(roll, args.repeats)
        m = ev.metrics(problems, res, movement=p.movement)  # judged under the model it was trained under
        fam = np.asarray(problems.family_id)
        ok = np.asarray(m["success"])
        per = ", ".join(f"{f} {100 * ok[fam == i].mean():.1f}" for i, f in enumerate(families))
        print(f"  {name:<6} {1e3 * t_plan / b:9.3f} ms/map (forward {1e3 * t_fwd / b:.3f} + rollout {1e3 * t_roll / b:.3f}; "
              f"first call incl. compile {first:.1f} s) = {t_plan / t_base:.1f}x astar | success {100 * ok.mean():.1f} % ({per})")
        net = nnx.merge(p._graphdef, p._params)
        if args.old and "impl" in inspect.signature(getattr(net, "infer", lambda: None)).parameters:
            # the same inference pass with its recurrence in JAX instead of the compiled CPU kernel
            jl_logits, _ = jax.block_until_ready(old_policy(p, problems, jax_loop=True))
            ts_j, ts_c = [], []
            for _ in range(args.repeats):
                ts_j.append(median_seconds(lambda: old_policy(p, problems, jax_loop=True), 1))
                ts_c.append(median_seconds(lambda: p.policy(problems), 1))
            t_j, t_c = float(np.median(ts_j)), float(np.median(ts_c))
            j_path, j_n = (np.asarray(a) for a in rollout(jl_logits, legal, problems.start, problems.goal, max_steps=cap,
                                                           movement=p.movement)[:2])
            same = np.array_equal(j_path, np.asarray(res.path)) and np.array_equal(j_n, np.asarray(res.path_len))
            print(f"  {name + '-jax':<10} forward {1e3 * t_j / b:9.3f} ms/map with the recurrence in JAX, {1e3 * t_c / b:.3f} "
                  f"compiled, timed alternately | compiled/jax {t_c / t_j:.3f} | same paths: {same}")
        if args.old:
            old_logits, _ = jax.block_until_ready(old_policy(p, problems))  # compiles
            # the old and new forward passes alternately, so a change in the shared machine's load hits both
            ts_old, ts_new = [], []
            for _ in range(args.repeats):
                ts_old.append(median_seconds(lambda: old_policy(p, problems), 1))
                ts_new.append(median_seconds(lambda: p.policy(problems), 1))
            t_ofwd, t_fwd = float(np.median(ts_old)), float(np.median(ts_new))

            def old_roll():
                return rollout_vmap(old_logits, legal, problems.start, problems.goal, max_steps=cap, movement=p.movement)

            jax.block_until_ready(old_roll())
            t_oroll = median_seconds(old_roll, args.repeats)
            o_path, o_n = (np.asarray(a) for a in old_roll()[:2])
            same = np.array_equal(o_path, np.asarray(res.path)) and np.array_equal(o_n, np.asarray(res.path_len))
            t_old = t_ofwd + t_oroll
            print(f"  {name + '-old':<10} {1e3 * t_old / b:9.3f} ms/map (forward {1e3 * t_ofwd / b:.3f} + rollout "
                  f"{1e3 * t_oroll / b:.3f}; new forward timed alternately with it {1e3 * t_fwd / b:.3f}) | "
                  f"new/old: forward {t_fwd / t_ofwd:.3f}, rollout {t_roll / t_oroll:.3f}, "
                  f"forward+rollout {(t_fwd + t_roll) / t_old:.3f} | same paths: {same}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
