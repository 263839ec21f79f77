"""WPN-view with a cost on unseen cells: does a simple prior over the unseen map lower its deviation?

    python experiments/wpn_view_unseen_cost.py --families uniform,block,house --n 100 --costs 1.5,2,3

The shipped ``wpn_view`` replans by A* on the map as seen, unseen cells counting as free
(docs/learned-planners.md §6). Here its replanning rounds (every round after the first, which is
WPN on the first view) are replaced by a Dijkstra search on the seen map in which a step into a
cell not yet seen costs ``w`` times its length (``w = 1``: the same shortest paths as the A*,
ties apart). ``w > 1`` prefers routes through what the rays have shown to routes through the
unknown. The search runs in Python, one problem at a time: an experiment, not a planner. Each
cost prints the success rate and the mean and median path deviation (walked length over the
A* optimum on the true map, minus 1) of the same maps, beside the shipped planner's.
"""

from __future__ import annotations

import argparse
import heapq
import sys
import time

import numpy as np

_MOVES = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def dijkstra(blocked: np.ndarray, seen: np.ndarray, start, goal, w):
    """Shortest path from ``start`` to ``goal`` under the MovingAI model (8-connected, no corner
    cutting, Euclidean steps) on ``blocked``, a step into a cell where ``seen`` is False costing
    ``w`` times its length (``w``: a number, or ``float[H, W]`` with one factor per cell, each
    >= 0): ``(path int32[T, 2] or None, cost, settled bool[H, W])``."""
    h, wd = blocked.shape
    factor = np.where(seen, 1.0, np.broadcast_to(np.asarray(w, np.float64), blocked.shape))
    g = np.full((h, wd), np.inf)
    parent = np.full((h, wd), -1, np.int64)
    settled = np.zeros((h, wd), bool)
    g[start] = 0.0
    queue = [(0.0, start[0] * wd + start[1])]
    while queue:
        d, u = heapq.heappop(queue)
        y, x = divmod(u, wd)
        if settled[y, x]:
            continue
        settled[y, x] = True
        if (y, x) == tuple(goal):
            break
        for dy, dx in _MOVES:
            ny, nx = y + dy, x + dx
            if not (0 <= ny < h and 0 <= nx < wd) or blocked[ny, nx]:
                continue
            if dy and dx and (blocked[y, nx] or blocked[ny, x]):
                continue
            nd = d + (np.sqrt(2.0) if dy and dx else 1.0) * factor[ny, nx]
            if nd < g[ny, nx]:
                g[ny, nx], parent[ny, nx] = nd, u
                heapq.heappush(queue, (nd, ny * wd + nx))
    if not settled[tuple(goal)]:
        return None, np.inf, settled
    path, u = [tuple(goal)], goal[0] * wd + goal[1]
    while parent.flat[u] >= 0:
        u = int(parent.flat[u])
        path.append(divmod(u, wd))
    return np.array(path[::-1], np.int32), float(g[tuple(goal)]), settled


def with_unseen_cost(planner, w):
    """``planner`` (a ``wpn_view`` made with ``trace=True``, which keeps the seen cells) with its
    replanning rounds searched by :func:`dijkstra` at unseen-cell cost ``w``: a number, or a
    function called once per round as ``w(act, blocked bool[n, H, W], seen bool[n, H, W])``
    with the round's problems (their known blocked cells and the cells seen) that returns
    per-cell factors ``float[n, H, W]``."""
    import jax.numpy as jnp

    state = {}
    walk = planner._walk

    def walk_and_keep(true, known, seen, *args, **kw):
        state["seen"] = seen  # updated in place by every walk; replanning rounds come after one
        return walk(true, known, seen, *args, **kw)

    def search(known, act, pos, goal, visited):
        seen = state["seen"]
        vis = np.array(visited)
        paths, plen, exp = [], np.zeros(len(act), np.int32), np.zeros(len(act), np.int64)
        blocked, looked = known[act], seen[act] | known[act]
        factors = w(act, blocked, looked) if callable(w) else [w] * len(act)
        for i, (p, a, b) in enumerate(zip(act, pos, goal)):
            path, _, settled = dijkstra(blocked[i], looked[i], (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), factors[i])
            vis[p] |= settled
            exp[i] = settled.sum()
            paths.append(np.asarray(a, np.int32)[None] if path is None else path)
            plen[i] = 0 if path is None else len(path)
        t = max(len(q) for q in paths)
        out = np.stack([np.concatenate([q, np.repeat(q[-1:], t - len(q), 0)]) for q in paths])
        return out, plen, exp, jnp.asarray(vis)

    planner._walk, planner._seen_astar = walk_and_keep, search
    return planner


def optimal_costs(problems) -> np.ndarray:
    """``float64[B]``: the length of A*'s optimal path of each problem."""
    import jax

    from pbjax import planners as P
    from pbjax.moves import path_cost

    a = P.make("astar").plan(jax.random.key(0), problems)
    return np.array([path_cost(np.asarray(a.path[i]), int(a.path_len[i])) for i in range(problems.batch_size)])


def report(planner, problems, opt, label: str) -> None:
    """Plans ``problems`` with ``planner`` and prints ``label``, its success rate, the mean and
    median deviation (walked length over ``opt``, minus 1) of its successes, its mean replans
    and the call's seconds."""
    import jax

    from pbjax.moves import path_cost

    t = time.perf_counter()
    r = planner.plan(jax.random.key(0), problems)
    path, n = np.asarray(r.path), np.asarray(r.path_len)
    ok = np.asarray(r.extras["stop"]) == 1
    dev = np.array([path_cost(path[i], n[i]) / opt[i] - 1 if opt[i] > 0 else 0.0 for i in range(len(opt))])
    print(f"{label:35s} success {100 * ok.mean():5.1f} %  deviation mean {100 * dev[ok].mean():6.2f} %  "
          f"median {100 * np.median(dev[ok]):5.2f} %  replans {np.asarray(r.extras['replans']).mean():4.1f}  "
          f"({time.perf_counter() - t:.0f} s)", flush=True)


def held_out(family: str, n: int, seed: int):
    """``n`` generated 64x64 maps of ``family`` under ``seed`` and their A* optima, the shipped
    ``wpn_view``'s line printed (:func:`report`): ``(problems, opt)``."""
    import jax

    from pbjax import eval as ev
    from pbjax import planners as P

    problems, _, _ = ev.generate_families([family], jax.random.key(seed), n, shape=(64, 64))
    opt = optimal_costs(problems)
    report(P.make("wpn_view"), problems, opt, f"{family:8s} shipped (A*, unseen free)")
    return problems, opt


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--families", default="uniform,block,house")
    p.add_argument("--n", type=int, default=100, help="maps per family (64x64, generated)")
    p.add_argument("--costs", default="1.5,2,3", help="comma-separated unseen-cell costs w (> 0)")
    p.add_argument("--seed", type=int, default=12345, help="map seed")
    args = p.parse_args(argv)
    try:
        costs = [float(c) for c in args.costs.split(",") if c.strip()]
    except ValueError:
        p.error(f"--costs: comma-separated numbers, got {args.costs!r}")
    if not costs or any(not c > 0 for c in costs) or args.n < 1:
        p.error("--costs: numbers > 0; --n: >= 1")

    from pbjax import planners as P

    for fam in [f for f in args.families.split(",") if f]:
        problems, opt = held_out(fam, args.n, args.seed)
        for w in costs:
            report(with_unseen_cost(P.make("wpn_view", trace=True), w), problems, opt, f"{fam:8s} unseen cost {w:g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
