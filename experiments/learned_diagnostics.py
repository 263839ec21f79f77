"""Where a trained VIN or GPPN fails: accuracy by cost to goal, how rollouts end, test-time k.

On newly generated maps of the three families (a seeded key the training scripts do not use),
with the map size and movement model of the model's config, it prints

0. the GPPN paper's %Success and %Optimal: the policy followed from every free cell, beside
   the one rollout per map from its start that ``experiments/train_vin_gppn.py`` scores;
1. per-cell accuracy of the arg-max legal move by the cell's cost to the goal (tied optimal
   moves all count as correct; the first two bands are the goal's straight and diagonal
   neighbours), beside the model's reach (``k`` cells for VIN, whose
   value-iteration conv is 3x3; ``k (F - 1) / 2`` for GPPN);
2. how the greedy rollouts end (goal / loop / cap / stuck) and the median cost to the goal at
   the start of the successes and failures, and where the failures stopped;
3. with ``--k``, rollout success when the same weights run a different number of iterations.

Examples::

    python experiments/learned_diagnostics.py --planner vin                  # the shipped VIN
    python experiments/learned_diagnostics.py --planner vin --k 128,192,256
    python experiments/learned_diagnostics.py --planner gppn --model-dir runs/train_vin_gppn/28_gppn/best
    python experiments/learned_diagnostics.py --quick                        # seconds: untrained tiny model
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import numpy as np
from flax import nnx

from pbjax.planners.learned import LearnedPlanner, shipped_weights
from pbjax.nets import config_class
from pbjax.train import DataConfig, TrainConfig, build_model, generate_dataset, load_model, rollout_metrics
from pbjax.train.diagnose import accuracy_by_cost, rollout_failures

FAMILIES = ("uniform", "block", "house")
# the first two bands hold the goal's straight (cost 1) and diagonal (cost sqrt 2) neighbours
BINS = (0, 1.1, 1.5, 4, 8, 12, 16, 24, 32, 48, 64, 96, 128, 1e9)


def reach(cfg: TrainConfig) -> int:
    """Cells a goal's influence can travel in ``model.k`` iterations (Chebyshev distance)."""
    m = cfg.model
    return m.k if m.name == "vin" else m.k * (m.kernel - 1) // 2


def with_k(model, cfg: TrainConfig, k: int):
    """The same weights run with ``k`` iterations (the networks' parameters do not depend on k)."""
    cfg_k = cfg.replace(model=dict(k=k))
    net = build_model(cfg_k, jax.random.key(0))
    nnx.update(net, nnx.state(model, nnx.Param))
    return net, cfg_k


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--planner", choices=("vin", "gppn"), default="vin")
    ap.add_argument("--model-dir", default=None, help="a saved model folder (default: the shipped weights of --planner)")
    ap.add_argument("--n-maps", type=int, default=150, help="generated maps per family")
    ap.add_argument("--k", default="", help="comma list of test-time iteration counts")
    ap.add_argument("--batch-size", type=int, default=32, help="maps per forward pass")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="tiny run: an untrained 16x16 model, 16 maps per family")
    a = ap.parse_args(argv)
    try:
        ks = [int(x) for x in a.k.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--k: expected a comma list of integers, got {a.k!r}")
    if any(k < 1 for k in ks):
        ap.error(f"--k: iteration counts must be >= 1, got {ks}")
    if a.quick:
        cfg = TrainConfig(model=config_class(a.planner)(k=4, channels=8, kernel=3), data=DataConfig(shape=(16, 16)))
        # 16 maps per family, as train_vin_gppn.py --quick holds out: the same generator compiles
        model, n_maps = build_model(cfg, jax.random.key(a.seed)), 16
        src = "untrained (--quick)"
    else:
        src = Path(a.model_dir) if a.model_dir else shipped_weights(a.planner)
        try:
            model, cfg, _ = load_model(src)
        except FileNotFoundError as e:
            ap.error(f"--model-dir: {e}")
        n_maps = a.n_maps
    ds = generate_dataset(jax.random.fold_in(jax.random.key(a.seed), 7919), families=FAMILIES, n_maps=n_maps, shape=cfg.data.shape,
                          movement=cfg.movement, fields=("labels", "cost_to_go"))
    planner = LearnedPlanner(cfg.model.name, model, cfg.network, batch_size=a.batch_size)
    h, w = cfg.data.shape
    print(f"{cfg.model.name} from {src}: {h}x{w}, k={cfg.model.k}, reach {reach(cfg)} cells; {n_maps} maps per family "
          f"({cfg.movement})")

    fam = np.asarray(ds["family_id"])
    print("\nsuccess and optimal rate: one rollout per map (from its start) | from every free cell (the GPPN paper's)")
    print(f"{'family':<8} {'success':>8} {'optimal':>8} | {'success':>8} {'optimal':>8}")
    for f, name in enumerate(FAMILIES):
        idx = np.nonzero(fam == f)[0]
        m = rollout_metrics(planner, ds, idx, all_states=True)
        print(f"{name:<8} {m['success']:>8.3f} {m['optimal']:>8.3f} | {m['all_success']:>8.3f} {m['all_optimal']:>8.3f}")

    problems = ds.problems()
    logits, legal = planner.policy(problems)
    res = planner.plan(jax.random.key(0), problems, policy=(logits, legal))
    fail = rollout_failures(res.extras["stop"], res.path, res.path_len, ds["start"], ds["cost_to_go"])
    bands = None
    rows = []
    for f, name in enumerate(FAMILIES):
        idx = np.nonzero(fam == f)[0]
        acc = accuracy_by_cost(np.asarray(logits)[idx], np.asarray(legal)[idx], ds["labels"][idx], ds["cost_to_go"][idx], BINS)
        bands = bands or [f"{lo:g}-{hi:g}" if hi < 1e8 else f">={lo:g}" for lo, hi in zip(acc["lo"], acc["hi"])]
        rows.append((name, acc))
    print("\nper-cell accuracy by cost to goal (cells in the band below)")
    print(f"{'family':<8} " + " ".join(f"{b:>7}" for b in bands))
    for name, acc in rows:
        print(f"{name:<8} " + " ".join(f"{x:>7.3f}" for x in acc["accuracy"]))
        print(f"{'':<8} " + " ".join(f"{c:>7d}" for c in acc["cells"]))

    print("\nrollouts: how they ended; median cost to goal at the start (successes, failures) and where failures stopped")
    print(f"{'family':<8} {'goal':>5} {'loop':>5} {'cap':>5} {'stuck':>5}  {'start ok':>8} {'start bad':>9} {'stop cost q25/50/75':>20}")
    for f, name in enumerate(FAMILIES):
        m = fam == f
        ok, bad = m & (fail["stop"] == "goal"), m & (fail["stop"] != "goal")
        med = lambda x: f"{np.median(x):.1f}" if len(x) else "-"  # noqa: E731
        q = "/".join(f"{v:.1f}" for v in np.percentile(fail["end_cost"][bad], [25, 50, 75])) if bad.any() else "-"
        c = {s: int((fail["stop"][m] == s).sum()) for s in ("goal", "loop", "cap", "stuck")}
        print(f"{name:<8} {c['goal']:>5} {c['loop']:>5} {c['cap']:>5} {c['stuck']:>5}  {med(fail['start_cost'][ok]):>8} "
              f"{med(fail['start_cost'][bad]):>9} {q:>20}")

    if ks:
        print("\nrollout success at test-time k (same weights)")
        print(f"{'k':>5} {'reach':>6} " + " ".join(f"{n:>8}" for n in FAMILIES) + f" {'mean':>7}")
        for k in ks:
            net, cfg_k = with_k(model, cfg, k)
            pl = LearnedPlanner(cfg.model.name, net, cfg_k.network, batch_size=a.batch_size)
            succ = [rollout_metrics(pl, ds, np.nonzero(fam == f)[0])["success"] for f in range(len(FAMILIES))]
            print(f"{k:>5} {reach(cfg_k):>6} " + " ".join(f"{s:>8.3f}" for s in succ) + f" {np.mean(succ):>7.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
