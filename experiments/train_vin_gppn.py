"""Train the shipped VIN and GPPN planners and print their test-set results.

Setups (the issue's targets):

- ``64``: 64x64 maps of the three generator families (uniform, block, house); targets GPPN
  success >= 90 %, VIN >= 80 % on 1000 held-out maps per family.
- ``28g``: 28x28 8-connected maps of the three families under the GPPN paper's movement
  model: every move costs 1 and diagonal moves may cut corners (its "Moore" mechanism, whose
  Dijkstra counts moves), so an optimal path is one with the fewest moves. Target GPPN >=
  96.5 % optimal and >= 97.9 % success (the paper's 28x28 8-connected maze numbers). The
  paper measures these from every free cell of a map (``pbjax.train.diagnose.
  all_states_metrics``), so this target is checked on the ``all succ`` / ``all opt``
  columns; the 64x64 targets (PathBench's) on the one rollout per map from its start.
- ``28``: the same maps and recipe under this library's (MovingAI's) movement model: moves
  cost their Euclidean length and may not cut corners. Stricter than the paper's measure: a
  diagonal costs sqrt(2), so routes that tie when moves are counted differ in cost, often by
  2 - sqrt(2) = 0.59, and the model must rank them. The paper's target does not apply; the
  results are printed beside ``28g``'s.

Each model is trained on ``--n-train`` generated maps per family (seeded 60/20/20 split for
train / validation / internal test) and then rolled out on ``--n-test`` *separately generated*
maps per family (a different key: held out by construction) of the setup's size, whatever
size the last stage trained on (the networks are fully convolutional). Results, training time and the
best model go to ``--workdir/<setup>_<model>/``; ``--ship`` copies the best models into
``pbjax/nets/weights/<model>/`` (what ``pbjax.planners.make("vin")`` loads).

Examples::

    python experiments/train_vin_gppn.py --quick                 # minutes: tiny maps and models
    python experiments/train_vin_gppn.py --setups 64 --models vin,gppn
    python experiments/train_vin_gppn.py --setups 64,28,28g --ship   # everything; ships the 64x64 models
    python experiments/train_vin_gppn.py --preset gpu --setups 64 --models gppn --time-budget 400
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import jax

from pbjax.moves import MovementModel
from pbjax.nets import GPPNConfig, VINConfig
from pbjax.planners.learned import LearnedPlanner, ship_weights
from pbjax.train import (DataConfig, OptimConfig, ScheduleConfig, TrainConfig, epochs_for_budget, generate_dataset, load_model,
                         rollout_metrics, train_and_evaluate)

FAMILIES = ("uniform", "block", "house")


def run(model, *, shape, batch_size: int, epochs: int, learning_rate: float) -> TrainConfig:
    """A setup's config: the network, its map size and schedule (the rest at the defaults)."""
    return TrainConfig(model=model, optim=OptimConfig(learning_rate=learning_rate), data=DataConfig(shape=shape),
                       schedule=ScheduleConfig(batch_size=batch_size, epochs=epochs))


# Full-size configs (``--preset gpu``): the papers' channel counts, sized for a GPU run (not yet
# run: no session had a GPU). The 64x64 VIN keeps the CPU VIN's k=128, which covers the long
# routes of house maps (90th percentile of the optimal path: 115). The GPPNs take the value
# head (moves scored by a learned cost to go) that raised the CPU GPPN's rollout success,
# re-read the goal at every step, which fixed the CPU GPPN's moves next to the goal, train
# with deep supervision, which raised the CPU GPPN's per-cell accuracy and success
# (``pbjax.nets.GPPN``), and, like the shipped CPU GPPNs, zero the state of blocked cells
# (mask_blocked) and take a legal move into the goal (goal_step, parameter-free).
GPU_CONFIGS = {
    ("64", "vin"): run(VINConfig(k=128, channels=150), shape=(64, 64), batch_size=32, epochs=30, learning_rate=3e-3),
    ("64", "gppn"): run(GPPNConfig(k=40, channels=64, kernel=9, value_head=True, goal_every_step=True, mask_blocked=True,
                                   goal_step=True, deep_every=2, deep_speed=2.0), shape=(64, 64), batch_size=32, epochs=30,
                        learning_rate=1e-3),
    ("28", "vin"): run(VINConfig(k=28, channels=150), shape=(28, 28), batch_size=32, epochs=30, learning_rate=3e-3),
    ("28", "gppn"): run(GPPNConfig(k=20, channels=150, kernel=11, value_head=True, goal_every_step=True, mask_blocked=True,
                                   goal_step=True, deep_every=2, deep_speed=2.0), shape=(28, 28), batch_size=32, epochs=30,
                        learning_rate=1e-3),
}
# CPU-sized configs (``--preset cpu``, the default), sized so that both 64x64 models train in
# well under an hour on the 2-core CPU. VIN's cost is its k value-iteration steps (h channels
# barely matter) and k must cover the longest path in steps (~130 on 64x64 house maps), so it
# keeps k and drops channels. GPPN's per-cell LSTM costs ~4 hidden^2 per step, so the CPU GPPN
# is small (16 hidden channels), with a value head instead of the paper's 1x1 policy conv (see
# ``pbjax.nets.GPPN``). Both first train on smaller maps of the same families (a curriculum:
# the networks are fully convolutional; the VIN on 32x32 maps, the GPPN on 28x28 ones, as the
# 28x28 setup's model), then go on from those weights on 64x64 maps (``init_from``).
CPU_CONFIGS = {
    # held-out success 99.6 / 99.9 / 88.8 %, optimal 57.2 / 97.5 / 82.7 %, per-cell accuracy
    # 0.952, 861 s (stage 1 included). The 'bellman' start of the rewards (vin_init) made the
    # difference: from the 'shift' start, two 64x64 stages (8 then 20 epochs, 2574 s) reached
    # 85.0 / 99.5 / 62.2 %, optimal 38.4 / 67.2 / 38.8 %, 0.886.
    ("64", "vin"): run(VINConfig(k=128, channels=32), shape=(64, 64), batch_size=16, epochs=8, learning_rate=1e-3),
    # held-out success 99.9 / 100.0 / 99.4 %, optimal 67.1 / 95.9 / 98.0 %, per-cell accuracy
    # 0.986, 2720 s: the 28x28 GPPN (its four stages, k=32 / 64 / 96 on 28x28 maps, then
    # goal_step, 2221 s), then this stage at k=160 (499 s). Without goal_step (from the 28x28
    # k=96 stage, 2273 s): 96.7 / 100.0 / 99.7 %, optimal 60.9 / 95.2 / 96.9 %, 0.985. A GPPN
    # does not settle past the k it trained at (see pbjax.nets.GPPN), so each stage starts from
    # a model trained at a k not far below its own.
    # The recipe before (4 LSTM inputs; 32x32 stages at k=48 for 8 epochs, then 96, 128, 160;
    # then this stage, 2786 s): 78.6 / 98.2 / 82.8 %, optimal 42.0 / 87.6 / 76.4 %, 0.946; with
    # one more 32x32 stage at k=192 instead of the 64x64 one (2730 s): 83.2 / 98.2 / 84.8 %. Its
    # per-cell accuracy on uniform maps was 0.95-0.96 at every cost to goal (0.94-0.97 on 32x32
    # maps), where the 28x28 model's is 0.97-0.99. Before (no mask, 32x32 at k=48, then 64x64 at k=96,
    # 2363 s): 58.5 / 96.7 / 24.4 %, optimal 14.2 /
    # 83.4 / 16.3 %, 0.808. The 3x3 recurrence kernel reads only
    # the cells one move away; with F=7 at k=48 (k=24 in stage 1, deep_speed 2): 48.4 / 89.5 /
    # 19.2 %, optimal 15.0 / 71.4 / 14.6 %, 0.769, 2133 s. That 64x64 stage (F=3, k=96)
    # diverged at learning rate 1e-3 (train loss 0.95 to 4.4 after 60 steps), so it ran at 3e-4.
    # With a 3x3 policy conv instead of value_head (F=7): 39.9 / 87.8 / 18.5 %,
    # optimal 10.6 / 74.5 / 11.4 %, 0.783, 2250 s. Deep supervision (deep_every) lets this stage run at twice the first
    # stage's k: without it (k=24 in both stages, 2 epochs here) 29.3 / 64.2 / 12.1 %, optimal
    # 6.7 / 40.3 / 7.3 %, 0.698, 2167 s; without goal_every_step as well: 30.8 / 62.8 / 12.8 %,
    # 0.696, 1867 s. F=9 and 1 input instead of 4 (a step costs 0.6x; 32x32 10 epochs, then 5
    # epochs here, 2139 s): 0.650, 24.0 / 47.2 / 11.4 %. With mask_blocked (not shipped): stage 1
    # reached 0.920 and 83.8 / 97.9 / 63.2 % on its test split (without: 0.815, 71.3 / 94.8 /
    # 25.9 %), but a 64x64 stage at k=96 straight from it diverged at learning rate 3e-4 (train
    # loss 1.8 to 10 in 6 steps) and at 1e-4 ended at 0.758, test split 40.3 / 64.4 / 32.6 %
    # (1178 s); the 32x32 stages at k=96..160 in between fixed that
    ("64", "gppn"): run(GPPNConfig(k=160, channels=16, kernel=3, value_head=True, goal_every_step=True, mask_blocked=True,
                                   goal_step=True, deep_every=2, deep_speed=1.0), shape=(64, 64), batch_size=16, epochs=2,
                        learning_rate=1e-4),
    ("28", "vin"): run(VINConfig(k=56, channels=32), shape=(28, 28), batch_size=16, epochs=12, learning_rate=3e-3),
    # held-out success 99.8 / 100.0 / 100.0 %, optimal 91.3 / 99.5 / 100.0 %, per-cell accuracy
    # 0.993, 2221 s (from every free cell: success 99.8 / 100.0 / 100.0 %, optimal 92.3 / 99.3
    # / 100.0 %): the stages at k=32 (1179 s), 64 (295 s; epochs 2 and 3 at the higher learning
    # rate collapsed, val accuracy 0.991 -> 0.797 -> 0.681, best-by-validation kept epoch 1) and
    # 96 (293 s), then these 2 epochs with goal_step (456 s). Stage 3 alone (the model before):
    # 96.1 / 100.0 / 100.0 % success, optimal 87.7 / 99.6 / 100.0 % (every free cell: 96.1 /
    # 100.0 / 100.0 %, 88.5 / 99.3 / 100.0 %). Its failed uniform maps were the ones whose goal
    # has a single legal move into it (11 of the 14 such maps among 300): its learned cost to go
    # put the goal above that neighbour, and every path looped beside the goal; with goal_step
    # at test time alone, 100 % success and 91.7 % optimal on those 300 maps. With k=32 only,
    # cells beyond cost 32 of the goal were out of reach (per-cell accuracy 0.72-0.81 there), so
    # house maps failed: success 97.6 / 99.2 / 82.1 %, optimal 88.9 / 97.7 / 79.6 %. The uniform
    # maps' optimal rate misses: 1.4 % of their cells pick a wrong move, most often one worth
    # 2 - sqrt(2) more, and 64 % of those moves would be optimal if paths could cut corners.
    # Two more fixes did not help, each tried as 4 epochs with goal_step from stage 3 on uniform
    # maps only and judged from every free cell of 300 other maps (goal_step alone: 93.4 %
    # optimal): a recurrence conv that reads a neighbour only through a legal move, 92.9 % (and
    # from scratch, k=32, 5 epochs: val accuracy 0.719 against 0.863 without it; as the whole
    # first stage, 24 epochs: 0.949 against 0.964); a second loss
    # fitting each map's logits to the exact Q-values up to a scale, 93.2 %. Neither is kept.
    # Nor is a wider LSTM: the same four stages at 32 hidden channels (3918 s: 2249 / 560 / 585
    # / 525 s) reached held-out success 100.0 / 100.0 / 100.0 %, optimal 93.3 / 99.4 / 100.0 %,
    # per-cell accuracy 0.994 (every free cell: optimal 94.0 / 99.1 / 100.0 %), still short
    # of 96.5 % on uniform maps, for 1.8x the time (past an hour). On 100 other uniform maps
    # it picked a wrong move at 830 of 61631 cells (16 channels: 893), 510 of them optimal if
    # paths could cut corners (602). Nor legal_reads (a diagonal neighbour read only through a
    # legal move) in every stage: 2956 s, held-out success 100.0 / 100.0 / 100.0 %, optimal
    # 93.6 / 99.4 / 100.0 % (every free cell: 93.7 / 99.3 / 100.0 %), per-cell accuracy 0.994;
    # wrong at 848 of those cells (471 optimal if paths could cut corners), 731 of them by a
    # move less than 0.6 worse than the best (2 - sqrt(2) = 0.59 is the commonest gap): the
    # learned cost to go is not precise enough at these distances, whatever the recurrence
    # reads (its stages 2-4 shared the CPU with other work).
    # The config before (k=16, F=5, 3x3 policy head, 50 epochs):
    # held-out success 67.3 / 94.6 / 43.8 %, per-cell accuracy 0.878, 1105 s (from every free cell:
    # 68.0 / 94.8 / 43.7 %). Without goal_every_step: 69.5 / 92.6 / 36.7 %, 0.867, 1025 s. With the 1x1 head and
    # forget bias 0: 1 input, 50 epochs: 0.775, 60.6 / 85.7 / 27.5 % in 1253 s; 4 inputs, 24 epochs:
    # 0.816, but 58.6 / 82.3 / 24.2 % in 973 s. F=11 for 24 epochs (same time, 1143 s): 0.844,
    # 65.3 / 91.7 / 31.1 %; after 12 epochs F=5 / 7 / 11 were within 3 points of each other
    # (`experiments/gppn_ablation.py --variants both,f7,f11`: mean success 55.0 / 56.9 / 52.1 %)
    ("28", "gppn"): run(GPPNConfig(k=96, channels=16, kernel=3, value_head=True, mask_blocked=True, goal_every_step=True,
                                   goal_step=True, deep_every=2, deep_speed=1.0), shape=(28, 28), batch_size=16, epochs=2,
                        learning_rate=3e-4),
}
CPU_TRAIN_MAPS = {("64", "vin"): 1000, ("64", "gppn"): 150, ("28", "vin"): 1000, ("28", "gppn"): 1000}
# the stages of the CPU curriculum before the final config: (config changes, as TrainConfig.replace
# takes them, maps per family, learning rate decays along a cosine over the stage), on smaller maps. A GPPN's
# LSTM recurrence does not settle to a fixed point, so a GPPN trained at one k is worse at
# another (a 28x28 GPPN trained at k=16, F=9: per-cell accuracy 0.768 at k=16, 0.660 at k=24,
# 0.523 at k=32); without deep supervision both stages ran at k=24. With it, the first stage
# settles the cells near the goal early and later stages go on at larger k (32 up to 160 with
# F=3, one cell per step) from its weights, a reach the first stage's k could not give: up in k
# on 28x28 maps (cheap steps), then a few steps on 64x64 maps at the k the GPPN runs at. The
# VIN's value iteration does converge, so its first stage may use fewer iterations on the
# smaller maps.
# The VIN's 64x64 stage is 8 epochs with a cosine (from the 'shift' start it took two, 8 and
# then 20 epochs, for less: see its config).
CPU_PRETRAIN = {
    ("64", "vin"): [(dict(data=dict(shape=(32, 32)), model=dict(k=64), schedule=dict(epochs=10), optim=dict(learning_rate=3e-3)),
                     1000, False)],
    # without goal_step: trained before it existed
    ("28", "gppn"): [(dict(model=dict(k=32, goal_step=False), schedule=dict(epochs=24), optim=dict(learning_rate=3e-3)), 1000, True),
                     (dict(model=dict(k=64, goal_step=False), schedule=dict(epochs=3), optim=dict(learning_rate=1e-3)), 1000, True),
                     (dict(model=dict(k=96, goal_step=False), schedule=dict(epochs=2), optim=dict(learning_rate=3e-4)), 1000, True)],
}
# CPU setups whose model goes on from another setup's trained model (its whole recipe, trained
# or resumed in <workdir>/<that setup>_<model>/, where that setup's own run finds it): the
# 64x64 GPPN is the 28x28 one run on at k=160
CPU_CONTINUES = {("64", "gppn"): "28"}
# CPU final stages whose learning rate decays along a cosine over the whole stage
CPU_DECAY = {("64", "vin"), ("64", "gppn"), ("28", "gppn")}
# the 28g setup: the 28x28 recipes under the GPPN paper's movement model (unit step costs,
# corner cutting), everything else the same. The GPPN, from every free cell of the held-out
# maps: success 99.9 / 100.0 / 100.0 %, optimal 99.3 / 100.0 / 100.0 % (from the start 100.0 /
# 100.0 / 100.0 %, 99.4 / 100.0 / 100.0 %), per-cell accuracy 1.000, 2693 s (stages 1502 / 426
# / 386 / 379 s); after stage 1, per-cell validation accuracy 0.992 (the 28 setup: 0.964)
PAPER_MOVEMENT = MovementModel(corner_cutting=True, unit_cost=True)
for _table in (CPU_CONFIGS, GPU_CONFIGS):
    _table.update({("28g", m): c.replace(movement=PAPER_MOVEMENT) for (s, m), c in list(_table.items()) if s == "28"})
CPU_TRAIN_MAPS.update({("28g", m): n for (s, m), n in list(CPU_TRAIN_MAPS.items()) if s == "28"})
CPU_PRETRAIN.update({("28g", m): st for (s, m), st in list(CPU_PRETRAIN.items()) if s == "28"})
CPU_DECAY |= {("28g", m) for s, m in CPU_DECAY if s == "28"}
SIZE = {"64": 64, "28": 28, "28g": 28}


QUICK = dict(vin=dict(k=12, channels=16), gppn=dict(k=8, channels=16, kernel=5))  # model fields of --quick
TARGETS = {("64", "gppn"): {"success": 0.90}, ("64", "vin"): {"success": 0.80},
           ("28g", "gppn"): {"all_success": 0.979, "all_optimal": 0.965}}


def portable_config(path: Path, heldout=None, init=None) -> None:
    """Rewrites a shipped model's ``config.json`` without paths of the training machine: the
    ``init_from`` chain of folders is replaced by the configs of the stages before it (under
    ``curriculum``, ``stage1`` first), and the held-out results are recorded beside it.

    ``init``: the ``config.json`` contents of the ``init_from`` folder, read before that folder
    may be replaced (continuing the shipped model ships over its own folder); default: read it
    now. The chain is followed back through each stage's ``init_from`` until a stage that
    already records its ``curriculum`` (a shipped model) or has no ``init_from``."""
    blob = json.loads(path.read_text())
    src = init_from(blob["config"])
    if src:
        stages = [init if init is not None else json.loads((Path(src) / "config.json").read_text())]  # nearest first
        while not stages[-1].get("curriculum") and init_from(stages[-1]["config"]):
            stages.append(json.loads((Path(init_from(stages[-1]["config"])) / "config.json").read_text()))
        chain = dict(stages[-1].get("curriculum", {}))
        for stage in reversed(stages):
            chain[f"stage{len(chain) + 1}"] = init_from(stage["config"], drop=True)
        blob["curriculum"] = chain
        c = blob["config"]
        (c["schedule"] if isinstance(c.get("schedule"), dict) else c)["init_from"] = ""
    if heldout is not None:
        blob["heldout"] = heldout
    path.write_text(json.dumps(blob, indent=1))


def init_from(config: dict, *, drop: bool = False):
    """A saved config's ``init_from`` (``schedule.init_from``, or a top-level key in the one-table
    form of older files, shipped curricula among them); with ``drop``, the config without it."""
    nested = isinstance(config.get("schedule"), dict)
    if not drop:
        return (config["schedule"] if nested else config).get("init_from", "")
    if nested:
        return {**config, "schedule": {k: v for k, v in config["schedule"].items() if k != "init_from"}}
    return {k: v for k, v in config.items() if k != "init_from"}


def trained_seconds(model_dir: Path, blob: dict) -> float:
    """What the saved model in ``model_dir`` (its ``config.json`` contents: ``blob``) cost to
    train, all its stages: recorded by this script in a shipped config or beside a run's
    ``best/`` (``heldout.json``); else by ``train_and_evaluate`` beside a workdir's ``best/``
    (``results.json``: that stage alone); else 0."""
    run = Path(model_dir).resolve().parent
    heldout = blob.get("heldout") or (json.loads((run / "heldout.json").read_text()) if (run / "heldout.json").is_file() else [])
    if heldout:
        return float(heldout[0].get("train_seconds", 0.0))
    if (run / "results.json").is_file():
        return float(json.loads((run / "results.json").read_text()).get("train_seconds", 0.0))
    return 0.0


def train_setup(setup: str, model: str, a, configs: dict, root: Path, done: dict):
    """Trains one setup's model, all its stages, in ``root/<setup>_<model>/`` (or resumes it);
    returns the folder, the final stage's config, ``train_and_evaluate``'s results with
    ``train_seconds`` summed over the stages, and the ``--init-from`` model's config.json
    contents (None without it). ``done`` holds what this process has trained already, by
    ``(setup, model)``: a setup another one continued from is not resumed a second time."""
    if (setup, model) in done:
        return done[(setup, model)]
    n_train = a.n_train or (CPU_TRAIN_MAPS[(setup, model)] if a.preset == "cpu" else 3000)
    if a.quick:
        n_train = 16  # as many as the held-out maps below: each family's maps compile their generator once
    cfg = configs[(setup, model)].replace(data=dict(families=FAMILIES, n_maps=n_train), schedule=dict(seed=a.seed))
    if a.quick:
        cfg = cfg.replace(data=dict(shape=(16, 16) if setup == "64" else (28, 28)), schedule=dict(epochs=2, batch_size=8),
                          model=QUICK[model])
    if a.epochs is not None:
        cfg = cfg.replace(schedule=dict(epochs=a.epochs))
    elif a.time_budget is not None:
        cfg = cfg.replace(schedule=dict(epochs=epochs_for_budget(cfg, a.time_budget)))
    wd = root / f"{setup}_{model}"
    pre_seconds = 0.0
    init_blob = None  # the started-from model's config.json (read before --ship replaces it)
    curriculum = a.preset == "cpu" and not a.quick
    if a.init_from:
        cfg = cfg.replace(schedule=dict(init_from=str(Path(a.init_from).resolve())))
        init_blob = json.loads((Path(a.init_from) / "config.json").read_text())
        pre_seconds = trained_seconds(Path(a.init_from), init_blob)
    elif curriculum and (setup, model) in CPU_CONTINUES:
        base = CPU_CONTINUES[(setup, model)]
        print(f"== {setup} {model} continues the {base} setup's model", flush=True)
        base_wd, _, base_out, _ = train_setup(base, model, a, configs, root, done)
        pre_seconds = base_out["train_seconds"]
        cfg = cfg.replace(schedule=dict(init_from=str(base_wd / "best")))
    elif curriculum and (setup, model) in CPU_PRETRAIN:
        for j, (changes, n_pre, decay) in enumerate(CPU_PRETRAIN[(setup, model)], 1):
            pre = cfg.replace(**changes).replace(data=dict(n_maps=n_pre))
            pre = pre.with_cosine_decay() if decay else pre
            print(f"== {setup} {model}, stage {j}: {pre}", flush=True)
            pre_seconds += train_and_evaluate(pre, wd / f"stage{j}", progress=True)["train_seconds"]
            cfg = cfg.replace(schedule=dict(init_from=str(wd / f"stage{j}" / "best")))
    if curriculum and (setup, model) in CPU_DECAY:
        cfg = cfg.with_cosine_decay()
    print(f"== {setup} {model}: {cfg}", flush=True)
    out = train_and_evaluate(cfg, wd, progress=True)
    print(f"trained in {out['train_seconds']:.0f} s (+{pre_seconds:.0f} s before this stage)", flush=True)
    out["train_seconds"] += pre_seconds
    done[(setup, model)] = (wd, cfg, out, init_blob)
    return done[(setup, model)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--setups", default="64,28,28g", help=f"comma list of {', '.join(SIZE)}")
    ap.add_argument("--models", default="vin,gppn")
    ap.add_argument("--preset", choices=("cpu", "gpu"), default="cpu", help="model sizes: CPU-sized (default) or the papers' (GPU)")
    ap.add_argument("--n-train", type=int, default=None,
                    help="generated maps per family for the train/val/test split (default: 3000 for gpu, per model for cpu)")
    ap.add_argument("--n-test", type=int, default=1000, help="separately generated held-out maps per family")
    ap.add_argument("--epochs", type=int, default=None, help="override the configs' epochs")
    ap.add_argument("--time-budget", type=float, default=None,
                    help="seconds of training for each model's final stage: sets its epochs by a timed probe of the "
                         "train step (instead of --epochs; the epochs chosen are printed and kept in its config)")
    ap.add_argument("--workdir", default="runs/train_vin_gppn")
    ap.add_argument("--quick", action="store_true", help="tiny run: 16x16 / 28x28 maps, small models, 2 epochs, 16 maps per family")
    ap.add_argument("--ship", action="store_true", help="copy the best 64x64 models into pbjax/nets/weights/")
    ap.add_argument("--init-from", default=None,
                    help="start from this saved model instead of the CPU first stage, e.g. pbjax/nets/weights/vin to "
                         "continue training the shipped VIN (one setup and model only)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    setups = a.setups.split(",")
    models = a.models.split(",")
    configs = CPU_CONFIGS if a.preset == "cpu" else GPU_CONFIGS
    root = Path(a.workdir)
    if a.time_budget is not None and (a.epochs is not None or not a.time_budget > 0):
        ap.error(f"--time-budget: expected seconds > 0 and no --epochs, got {a.time_budget}")
    unknown = [x for x in setups if x not in SIZE] + [x for x in models if x not in ("vin", "gppn")]
    if unknown:
        ap.error(f"--setups / --models: unknown {', '.join(map(repr, unknown))}; setups: {', '.join(SIZE)}; models: vin, gppn")
    if a.init_from and len(setups) * len(models) != 1:
        ap.error("--init-from: give exactly one --setups and one --models")
    rows, done = [], {}
    t_all = time.perf_counter()
    for setup in setups:
        for model in models:
            wd, cfg, out, init_blob = train_setup(setup, model, a, configs, root, done)
            net, cfg_best, _ = load_model(wd / "best")
            planner = LearnedPlanner(model, net, cfg_best.network, batch_size=cfg.schedule.batch_size)
            test_ds = generate_dataset(jax.random.fold_in(jax.random.key(a.seed), 1000 + SIZE[setup]), families=FAMILIES,
                                       n_maps=16 if a.quick else a.n_test, shape=cfg.data.shape if a.quick else (SIZE[setup],) * 2,
                                       movement=cfg.movement,
                                       fields=("cost_to_go",))
            for f, fam in enumerate(FAMILIES):
                idx = (test_ds["family_id"] == f).nonzero()[0]
                m = rollout_metrics(planner, test_ds, idx, all_states=True)
                rows.append({"setup": setup, "model": model, "family": fam, **m, "train_seconds": out["train_seconds"],
                             "test_accuracy": out["test"].get("accuracy", float("nan"))})
            (wd / "heldout.json").write_text(json.dumps([r for r in rows if r["setup"] == setup and r["model"] == model], indent=1))
            if a.ship and setup == "64":
                held = [r for r in rows if r["setup"] == setup and r["model"] == model]

                def fill(d, wd=wd, held=held):
                    # orbax's commit marker names the training machine's checkpoint path; loading does not need it
                    shutil.copytree(wd / "best", d, ignore=shutil.ignore_patterns("commit_success.txt"))
                    portable_config(d / "config.json", heldout=held, init=init_blob)

                dst = ship_weights(model, fill)
                print(f"shipped {wd / 'best'} -> {dst}")
    print(f"\nheld-out rollouts ({rows[0]['n'] if rows else 0} maps per family), total time {time.perf_counter() - t_all:.0f} s")
    print("(success / optimal: one rollout per map from its start; all succ / all opt: from every free cell)")
    print(f"{'setup':<6} {'model':<6} {'family':<8} {'n':>5} {'success':>8} {'optimal':>8} {'dev %':>7} {'all succ':>8} {'all opt':>8} "
          f"{'cell acc':>8} {'train s':>8}  target")
    for r in rows:
        tgt = TARGETS.get((r["setup"], r["model"]), {})
        ok = " ".join(f"{k}>={v:.3f}:{'ok' if r[k] >= v else 'MISS'}" for k, v in tgt.items())
        print(f"{r['setup']:<6} {r['model']:<6} {r['family']:<8} {r['n']:>5} {r['success']:>8.3f} {r['optimal']:>8.3f} "
              f"{r['deviation']:>7.2f} {r['all_success']:>8.3f} {r['all_optimal']:>8.3f} {r['test_accuracy']:>8.3f} "
              f"{r['train_seconds']:>8.0f}  {ok}")
    (root / "summary.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
