"""Train the shipped VIN and GPPN planners and print their test-set results.

Setups (the issue's targets):

- ``64``: 64x64 maps of the three generator families (uniform, block, house); targets GPPN
  success >= 90 %, VIN >= 80 % on 1000 held-out maps per family.
- ``28``: 28x28 8-connected maps of the three families; target GPPN >= 96.5 % optimal and
  >= 97.9 % success (the GPPN paper's 28x28 maze numbers).

Each model is trained on ``--n-train`` generated maps per family (seeded 60/20/20 split for
train / validation / internal test) and then rolled out on ``--n-test`` *separately generated*
maps per family (a different key: held out by construction). Results, training time and the
best model go to ``--workdir/<setup>_<model>/``; ``--ship`` copies the best models into
``pbjax/nets/weights/<model>/`` (what ``pbjax.planners.make("vin")`` loads).

Examples::

    python experiments/train_vin_gppn.py --quick                 # minutes: tiny maps and models
    python experiments/train_vin_gppn.py --setups 64 --models vin,gppn
    python experiments/train_vin_gppn.py --setups 64,28 --ship   # the shipped weights (GPU)
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import jax

from pbjax.planners.learned import LearnedPlanner, shipped_weights
from pbjax.train import TrainConfig, generate_dataset, load_model, rollout_metrics, train_and_evaluate

FAMILIES = ("uniform", "block", "house")
# Full-size configs (sized for a GPU run; on the 2-core CPU use --quick or smaller --set values).
CONFIGS = {
    ("64", "vin"): TrainConfig(model="vin", k=40, channels=150, batch_size=32, epochs=30, learning_rate=3e-3, shape=(64, 64)),
    ("64", "gppn"): TrainConfig(model="gppn", k=40, channels=64, kernel=9, batch_size=32, epochs=30, learning_rate=1e-3, shape=(64, 64)),
    ("28", "vin"): TrainConfig(model="vin", k=28, channels=150, batch_size=32, epochs=30, learning_rate=3e-3, shape=(28, 28)),
    ("28", "gppn"): TrainConfig(model="gppn", k=20, channels=150, kernel=11, batch_size=32, epochs=30, learning_rate=1e-3, shape=(28, 28)),
}
QUICK = dict(vin=dict(k=12, channels=16), gppn=dict(k=8, channels=16, kernel=5))
TARGETS = {("64", "gppn"): {"success": 0.90}, ("64", "vin"): {"success": 0.80}, ("28", "gppn"): {"success": 0.979, "optimal": 0.965}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--setups", default="64,28", help="comma list of 64, 28")
    ap.add_argument("--models", default="vin,gppn")
    ap.add_argument("--n-train", type=int, default=3000, help="generated maps per family for train/val/test split")
    ap.add_argument("--n-test", type=int, default=1000, help="separately generated held-out maps per family")
    ap.add_argument("--epochs", type=int, default=None, help="override the configs' epochs")
    ap.add_argument("--workdir", default="runs/train_vin_gppn")
    ap.add_argument("--quick", action="store_true", help="tiny run: 16x16 / 28x28 maps, small models, 2 epochs, few maps")
    ap.add_argument("--ship", action="store_true", help="copy the best 64x64 models into pbjax/nets/weights/")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    setups = a.setups.split(",")
    models = a.models.split(",")
    n_train, n_test = (40, 16) if a.quick else (a.n_train, a.n_test)
    root = Path(a.workdir)
    rows = []
    t_all = time.perf_counter()
    for setup in setups:
        for model in models:
            cfg = CONFIGS[(setup, model)].replace(families=FAMILIES, n_maps=n_train, seed=a.seed)
            if a.quick:
                cfg = cfg.replace(shape=(16, 16) if setup == "64" else (28, 28), epochs=2, batch_size=8, **QUICK[model])
            if a.epochs is not None:
                cfg = cfg.replace(epochs=a.epochs)
            wd = root / f"{setup}_{model}"
            print(f"== {setup} {model}: {cfg}", flush=True)
            out = train_and_evaluate(cfg, wd, progress=True)
            net, cfg_best, _ = load_model(wd / "best")
            planner = LearnedPlanner(model, net, cfg_best, batch_size=cfg.batch_size)
            test_ds = generate_dataset(jax.random.fold_in(jax.random.key(a.seed), 1000 + int(setup)), families=FAMILIES,
                                       n_maps=n_test, shape=cfg.shape, connectivity=cfg.connectivity,
                                       corner_cutting=cfg.corner_cutting, fields=("cost_to_go",))
            for f, fam in enumerate(FAMILIES):
                idx = (test_ds["family_id"] == f).nonzero()[0]
                m = rollout_metrics(planner, test_ds, idx)
                rows.append({"setup": setup, "model": model, "family": fam, **m, "train_seconds": out["train_seconds"],
                             "test_accuracy": out["test"].get("accuracy", float("nan"))})
            (wd / "heldout.json").write_text(json.dumps([r for r in rows if r["setup"] == setup and r["model"] == model], indent=1))
            if a.ship and setup == "64":
                dst = shipped_weights(model)
                if dst.exists():
                    shutil.rmtree(dst)
                shutil.copytree(wd / "best", dst)
                print(f"shipped {wd / 'best'} -> {dst}")
    print(f"\nheld-out rollouts ({n_test} maps per family), total time {time.perf_counter() - t_all:.0f} s")
    print(f"{'setup':<6} {'model':<6} {'family':<8} {'n':>5} {'success':>8} {'optimal':>8} {'dev %':>7} {'cell acc':>8} {'train s':>8}  target")
    for r in rows:
        tgt = TARGETS.get((r["setup"], r["model"]), {})
        ok = " ".join(f"{k}>={v:.3f}:{'ok' if r[k] >= v else 'MISS'}" for k, v in tgt.items())
        print(f"{r['setup']:<6} {r['model']:<6} {r['family']:<8} {r['n']:>5} {r['success']:>8.3f} {r['optimal']:>8.3f} "
              f"{r['deviation']:>7.2f} {r['test_accuracy']:>8.3f} {r['train_seconds']:>8.0f}  {ok}")
    (root / "summary.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
