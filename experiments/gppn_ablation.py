"""Short GPPN ablations on 28x28 maps: which change to the paper's GPPN helps, at equal epochs.

Every variant trains for the same number of epochs on one generated dataset (28x28 maps of the
three families, seeded 60/20/20 split) with the library's training loop, and is then rolled
out on the test split (by the reference checker, as ``experiments/train_vin_gppn.py`` does).
The base is the CPU GPPN of the 28x28 setup (16 hidden channels, F=5, k=16, one LSTM input)
with the paper's per-cell policy head and forget bias 0; each variant changes a few fields.
Equal epochs are not equal time (the table prints the training seconds), and differences of a
few points after 12 epochs were within the spread between two generated datasets: confirm a
candidate with a full-length run of ``experiments/train_vin_gppn.py`` before adopting it.
``--time-budget`` compares at equal time instead: each variant gets the epochs that fit the
budget by a timed probe of its train step (``pbjax.train.epochs_for_budget``).

Examples::

    python experiments/gppn_ablation.py                        # the four head / forget-bias variants
    python experiments/gppn_ablation.py --variants both,f7,f11 --epochs 12
    python experiments/gppn_ablation.py --variants both,h32 --time-budget 600   # equal time
    python experiments/gppn_ablation.py --quick                # seconds: a smoke run
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

from pbjax.nets import GPPNConfig
from pbjax.train import (DataConfig, OptimConfig, ScheduleConfig, TrainConfig, epochs_for_budget, generate_dataset, load_dataset,
                         save_dataset, train_and_evaluate)

FAMILIES = ("uniform", "block", "house")
BASE = TrainConfig(model=GPPNConfig(k=16, channels=16, kernel=5, lstm_inputs=1, policy_kernel=1, forget_bias=0.0),
                   optim=OptimConfig(learning_rate=3e-3), data=DataConfig(shape=(28, 28), families=FAMILIES),
                   schedule=ScheduleConfig(batch_size=16, epochs=12))
BOTH = dict(policy_kernel=3, forget_bias=1.0)
# each variant: changes to BASE's model fields
VARIANTS = {
    "paper": {},
    "head3": dict(policy_kernel=3),
    "fb1": dict(forget_bias=1.0),
    "both": BOTH,
    # on top of both (the shipped 28x28 recipe); reach is k * (F - 1) / 2 cells, 32 for the base
    "k32": dict(BOTH, k=32),
    "f7": dict(BOTH, kernel=7),
    "f9": dict(BOTH, kernel=9),
    "f11": dict(BOTH, kernel=11),
    "in4": dict(BOTH, lstm_inputs=4),
    # width: the papers use 150 hidden channels; a step costs about 2x (32) and 5.6x (64) the
    # base's on the 2-core CPU. After 12 epochs h32 reached per-cell accuracy 0.800 and mean
    # success 58.0 % against both's 0.793 and 55.0 % (688 against 264 s); h64's validation
    # accuracy after 4 epochs was 0.726 against 0.714 (both) and 0.691 (h32)
    "h32": dict(BOTH, channels=32),
    "h64": dict(BOTH, channels=64),
    # the goal one-hot re-read by the recurrence at every step (fixes the 64x64 GPPN's wrong
    # moves next to the goal; the 28x28 base has no such defect)
    "goal": dict(BOTH, goal_every_step=True),
    # deep supervision (the policy after every 2nd step scored within cost 2 per step of the
    # goal), to make the recurrence settle outward from the goal as a wavefront
    "deep": dict(BOTH, goal_every_step=True, deep_every=2, deep_speed=2.0),
    # on top of deep: the policy is the greedy step on a learned cost to go, read from the
    # LSTM's h and c (pbjax.nets.GPPN, value_head). After 12 epochs: per-cell accuracy 0.854
    # and mean success 71.8 % against deep's 0.813 and 59.0 % (323 against 330 s); read from h
    # alone (tried, not kept): 0.733 and 50.3 %
    "value": dict(BOTH, policy_kernel=1, goal_every_step=True, deep_every=2, deep_speed=2.0, value_head=True),
    # on top of value: a 3x3 recurrence kernel (a step cannot reach across a wall), with twice
    # the steps and deep supervision at the 1 cell per step it can reach. After 12 epochs: 0.884
    # and 81.9 % (house maps 67.4 against 40.4 %), 560 s
    "value_f3": dict(BOTH, policy_kernel=1, goal_every_step=True, deep_every=2, deep_speed=1.0, value_head=True, kernel=3, k=32),
    # on top of value_f3: blocked cells hold a zero LSTM state, so nothing passes through walls
    "value_f3_mask": dict(BOTH, policy_kernel=1, goal_every_step=True, deep_every=2, deep_speed=1.0, value_head=True, kernel=3, k=32,
                          mask_blocked=True),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variants", default="paper,head3,fb1,both", help=f"comma list of {', '.join(VARIANTS)}")
    ap.add_argument("--epochs", type=int, default=BASE.schedule.epochs)
    ap.add_argument("--time-budget", type=float, default=None,
                    help="seconds of training per variant: sets each variant's epochs (instead of --epochs)")
    ap.add_argument("--n-maps", type=int, default=1000, help="generated maps per family (60/20/20 split)")
    ap.add_argument("--workdir", default="runs/gppn_ablation")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="tiny run: 20 maps per family, 1 epoch, k=4")
    a = ap.parse_args(argv)
    names = a.variants.split(",")
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        ap.error(f"--variants: unknown {unknown}; choose from {', '.join(VARIANTS)}")
    if a.time_budget is not None and not a.time_budget > 0:
        ap.error(f"--time-budget: expected seconds > 0, got {a.time_budget}")
    root = Path(a.workdir)
    root.mkdir(parents=True, exist_ok=True)
    n_maps, epochs, extra = (20, 1, dict(k=4)) if a.quick else (a.n_maps, a.epochs, {})
    data = root / f"dataset_{n_maps}_{a.seed}.npz"
    if data.is_file():
        ds = load_dataset(data)
    else:
        ds = generate_dataset(jax.random.fold_in(jax.random.key(a.seed), 28), families=FAMILIES, n_maps=n_maps, shape=BASE.data.shape,
                              fields=("labels", "cost_to_go"))
        save_dataset(data, ds)
    rows = []
    for name in names:
        cfg = BASE.replace(model={**VARIANTS[name], **extra}, data=dict(n_maps=n_maps), schedule=dict(epochs=epochs, seed=a.seed))
        if a.time_budget is not None:
            cfg = cfg.replace(schedule=dict(epochs=epochs_for_budget(cfg, a.time_budget, n_maps_total=len(ds))))
        cfg = cfg.with_cosine_decay(len(ds))
        print(f"== {name}: {cfg}", flush=True)
        t0 = time.perf_counter()
        out = train_and_evaluate(cfg, root / name, dataset=ds, resume=False, progress=False)
        succ = [out["rollout"][f]["success"] for f in FAMILIES]
        rows.append({"variant": name, "changes": VARIANTS[name], "accuracy": out["test"]["accuracy"],
                     **{f: s for f, s in zip(FAMILIES, succ)}, "mean": float(np.mean(succ)),
                     "optimal": float(np.mean([out["rollout"][f]["optimal"] for f in FAMILIES])),
                     "epochs": cfg.schedule.epochs, "train_seconds": out["train_seconds"], "n_test": sum(out["rollout"][f]["n"] for f in FAMILIES)})
        print(f"{name}: {time.perf_counter() - t0:.0f} s", flush=True)
    budget = f"a {a.time_budget:g} s budget" if a.time_budget is not None else f"{epochs} epochs"
    print(f"\n{budget}, {n_maps} maps per family; rollout success on the test split ({rows[0]['n_test']} maps)")
    print(f"{'variant':<8} {'cell acc':>8} " + " ".join(f"{f:>8}" for f in FAMILIES)
          + f" {'mean':>7} {'optimal':>8} {'epochs':>6} {'train s':>8}  changes")
    for r in rows:
        print(f"{r['variant']:<8} {r['accuracy']:>8.3f} " + " ".join(f"{r[f]:>8.3f}" for f in FAMILIES)
              + f" {r['mean']:>7.3f} {r['optimal']:>8.3f} {r['epochs']:>6d} {r['train_seconds']:>8.0f}  {r['changes']}")
    (root / "summary.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
