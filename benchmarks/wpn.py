"""WPN and WPN-view beside A*: success, deviation, search space and time, judged by pbjax.eval.

Two sets: ``--n`` held-out generated 64x64 maps per family (uniform, block, house; a key no
training uses), planned in one batched call per planner; and the MovingAI street maps in
``../shared/data/movingai/street`` (512x512, ``--pairs`` scenario problems per map; the global
kernel saw 64x64 maps only). Every figure comes from :func:`pbjax.eval.metrics` on the planner's
paths (success and deviation against the exact distance field, never the planner's claims).
Time: the wall time of the whole batch's ``plan`` after ``block_until_ready``, its second call
(the first, which compiles, is printed beside it).

Examples::

    python benchmarks/wpn.py --n 1000                       # 3000 maps, wpn / wpn_view / astar
    python benchmarks/wpn.py --n 100 --street --street-maps 30
    python benchmarks/wpn.py --n 100 --planners wpn_view --view 1      # WPN-view with the 8 compass rays
    python benchmarks/wpn.py --n 100 --every 4,8,16 --planners wpn   # the waypoint spacing
    python benchmarks/wpn.py --global-kernel online_lstm --n 1000
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

FAMILIES = ("uniform", "block", "house")
EVAL_SEED = 2022_1222  # held-out maps (the key of experiments/train_lstm_wpn_mpnet.py's evaluation)
STREET = Path(__file__).resolve().parents[2] / "shared" / "data" / "movingai" / "street"


def generated(n: int, shape=(64, 64)):
    """``n`` held-out maps per family, one batch."""
    from pbjax import maps

    key = jax.random.key(EVAL_SEED)
    return maps.stack_problems([maps.generate(f, jax.random.fold_in(key, i), n, shape=shape)
                                for i, f in enumerate(FAMILIES)])


def street(n_maps: int, pairs: int):
    """``pairs`` scenario problems on each of the first ``n_maps`` street maps."""
    from pbjax.maps.select import load_selected, map_files

    problems, _ = load_selected(map_files([STREET]), n=n_maps, pairs=pairs, seed=0)
    return problems


def run(planner, problems, *, repeat: bool = True) -> dict:
    """Plans the batch (twice when ``repeat``: the second call is timed) and scores it."""
    from pbjax.eval import metrics

    key = jax.random.key(0)
    t = time.perf_counter()
    res = jax.block_until_ready(planner.plan(key, problems))
    first = time.perf_counter() - t
    total = first
    if repeat:
        t = time.perf_counter()
        res = jax.block_until_ready(planner.plan(key, problems))
        total = time.perf_counter() - t
    m = {k: np.asarray(v) for k, v in metrics(problems, res, movement=planner.movement).items()}
    ok = m["success"].astype(bool)
    row = {
        "success_%": 100 * ok.mean(),
        "deviation_%": float(np.nanmean(np.where(ok, m["path_deviation"], np.nan))) if ok.any() else float("nan"),
        "distance_left": float(m["distance_left"][~ok].mean()) if (~ok).any() else 0.0,
        "search_space_%": float(np.nanmean(np.where(ok, m["search_space"], np.nan))) if ok.any() else float("nan"),
        "s_per_map": total / problems.batch_size,
        "batch_s": total,
        "first_call_s": first,
    }
    for k in ("replans", "num_waypoints", "segments"):
        if k in res.extras:
            row[k] = float(np.asarray(res.extras[k]).mean())
    return row


def _planners(names, global_kernel, global_options, every, view_global_every, view=None, reach=None):
    from pbjax.planners import make

    out = []
    for name in names:
        if name in ("wpn", "wpn_view"):
            for k in every:
                opts = dict(global_kernel=global_kernel, global_options=global_options or None, every=k)
                if name == "wpn_view":
                    opts["global_every"] = view_global_every
                    opts |= {k: v for k, v in (("view", view), ("reach", reach)) if v is not None}
                label = name + (f"[every={k}]" if len(every) > 1 else "")
                out.append((label, make(name, **opts)))
        else:
            out.append((name, make(name)))
    return out


def _table(title, rows):
    cols = ["success_%", "deviation_%", "distance_left", "search_space_%", "s_per_map", "batch_s", "first_call_s",
            "replans", "num_waypoints", "segments"]
    cols = [c for c in cols if any(c in r for _, r in rows)]
    print(f"\n### {title}\n")
    print("| planner | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for name, r in rows:
        print(f"| {name} | " + " | ".join("" if c not in r else f"{r[c]:.4g}" for c in cols) + " |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=100, help="held-out 64x64 maps per family (0: skip the set)")
    ap.add_argument("--planners", default="wpn,wpn_view,astar")
    ap.add_argument("--global-kernel", default=None, help="the global kernel (default: wpn's default)")
    ap.add_argument("--global-options", default="{}", help="JSON options for the global kernel")
    ap.add_argument("--every", default="8", help="waypoint spacing(s), comma-separated")
    ap.add_argument("--view-global-every", default="none", help="wpn_view's global_every (an int or 'none')")
    ap.add_argument("--view", type=int, default=None, help="wpn_view's view (8 view rays; default the planner's)")
    ap.add_argument("--reach", type=int, default=None, help="wpn_view's reach (cells per ray; default the planner's)")
    ap.add_argument("--street-view", action="store_true", help="also wpn_view on the street maps")
    ap.add_argument("--street", action="store_true", help="also the MovingAI street maps")
    ap.add_argument("--street-maps", type=int, default=30)
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--street-global-options", default='{"batch_size": 4}',
                    help="JSON options for the global kernel on the street maps (memory of 512x512 forwards)")
    ap.add_argument("--once", action="store_true", help="plan each batch once (its time includes compilation)")
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    a = ap.parse_args(argv)
    names = [s for s in a.planners.split(",") if s]
    every = [int(s) for s in a.every.split(",")]
    vge = None if a.view_global_every == "none" else int(a.view_global_every)
    from pbjax.planners.wpn import default_global_kernel

    gk = a.global_kernel or default_global_kernel()
    print(f"global kernel: {gk}; load average {open('/proc/loadavg').read().split()[:3]} on {jax.devices()[0]}")
    out = {}
    if a.n:
        p = generated(a.n)
        rows = [(label, run(pl, p, repeat=not a.once))
                for label, pl in _planners(names, gk, json.loads(a.global_options), every, vge, a.view, a.reach)]
        _table(f"{p.batch_size} held-out 64x64 maps ({a.n} per family: {', '.join(FAMILIES)})"
               + (" (time includes compilation)" if a.once else ""), rows)
        out["64x64"] = dict(rows)
    if a.street:
        p = street(a.street_maps, a.pairs)
        rows = [(label, run(pl, p, repeat=False))
                for label, pl in _planners([n for n in names if a.street_view or n != "wpn_view"], gk,
                                           json.loads(a.street_global_options), every, vge, a.view, a.reach)]
        _table(f"MovingAI street: {p.batch_size} problems on {p.num_maps} maps (time includes compilation)", rows)
        out["street"] = dict(rows)
    if a.json:
        Path(a.json).write_text(json.dumps({"global_kernel": gk, **out}, indent=1))


if __name__ == "__main__":
    main()
