"""``pbjax train MODEL --config FILE``: train a network, then report test results.

Every network whose training task :mod:`pbjax.train.fit` has a recipe for trains here: the
dense planners (VIN, GPPN), the sequence planners (Online LSTM, CAE-LSTM), MPNet and the CAE.
"""

from __future__ import annotations

import argparse
import ast
import logging
import sys
import warnings
from pathlib import Path

__all__ = ["add_parser", "run"]


def _setting(text: str):
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--set: expected FIELD=VALUE, got {text!r}")
    k, v = text.split("=", 1)
    try:
        val = ast.literal_eval(v)
    except (ValueError, SyntaxError):
        val = v  # a bare word is a string
    return k.strip(), list(val) if isinstance(val, tuple) else val


def _positive_int(text: str) -> int:
    """An argparse type: an integer >= 1 (argparse names the option in its error)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {n}")
    return n


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Adds the ``train`` sub-command to an ``argparse`` sub-parser set."""
    from pbjax.nets import model_names

    p = subparsers.add_parser(
        "train",
        help="train a learned planner (vin, gppn, online_lstm, cae_lstm, mpnet) or the CAE and report test-set results",
        description="Generates or loads a dataset labelled for MODEL's task (dense labels; optimal trajectories with "
        "masks for the sequence models; sampled waypoint steps of the optimal paths for MPNet; maps for the CAE), trains MODEL with the config's optimiser, keeps the best "
        "validation model in WORKDIR/best (load it with pbjax.planners.make(MODEL, checkpoint=WORKDIR)), and prints "
        "the test results: per family, the rollouts' success and deviation. An interrupted run resumes from "
        "WORKDIR/checkpoints. cae_lstm starts from a trained CAE: --set schedule.init_from=CAE_WORKDIR. A sequence model "
        "with --set schedule.dagger_epochs=[N, ...] then runs DAgger rounds on its training maps; the last round's model "
        "becomes WORKDIR/best.",
    )
    p.add_argument("model", choices=model_names(), help="network to train")
    p.add_argument("--config", default=None,
                   help="TOML or JSON config file: one table per part of pbjax.train.TrainConfig ([model], [optim], [data], "
                        "[schedule], [movement]), or the one-table form of older files")
    p.add_argument("--set", dest="sets", action="append", type=_setting, default=[], metavar="FIELD=VALUE",
                   help="override one config field (repeatable), as part.field or by its one-table name, e.g. "
                        "--set schedule.epochs=3 --set data.shape=[28,28] --set k=12")
    p.add_argument("--workdir", default=None, help="run folder (default runs/MODEL)")
    p.add_argument("--max-steps", type=_positive_int, default=None, metavar="N",
                   help="stop after N >= 1 steps in all, counting those of a resumed run (resume later)")
    p.add_argument("--no-resume", action="store_true", help="ignore existing checkpoints in WORKDIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Runs ``pbjax train`` with parsed ``args``; returns the exit status."""
    import jax

    from pbjax.train.checkpoint import CheckpointWarning
    from pbjax.train.config import TrainConfig, load_config
    from pbjax.train.fit import check_trainable, train_and_evaluate

    overrides = [*args.sets, ("model.name", args.model)]
    try:
        cfg = load_config(args.config, **dict(overrides)) if args.config else TrainConfig.from_dict(overrides, source="--set")
        check_trainable(cfg)
    except (ValueError, TypeError, FileNotFoundError) as e:
        print(f"pbjax train: {e}", file=sys.stderr)
        return 2
    workdir = Path(args.workdir or Path("runs") / args.model)
    console = logging.StreamHandler(sys.stderr)
    console.setFormatter(logging.Formatter("%(message)s"))
    log = logging.getLogger("pbjax.train")
    log.addHandler(console)
    try:
        with warnings.catch_warnings():
            # the console handler above prints the run's log, which has the same line
            warnings.simplefilter("ignore", CheckpointWarning)
            out = train_and_evaluate(cfg, workdir, max_steps=args.max_steps, resume=not args.no_resume, progress=not args.no_progress)
    except (ValueError, FileNotFoundError, FloatingPointError) as e:
        # a checkpoint that cannot be resumed, a bad dataset file, another run's workdir: the
        # messages name the file or field
        print(f"pbjax train: {e}", file=sys.stderr)
        return 1
    except jax.errors.JaxRuntimeError as e:
        if "RESOURCE_EXHAUSTED" not in str(e):
            raise
        # the default config is the paper's size (a GPU's): say which fields set the memory
        print(f"pbjax train: out of memory for {cfg.model.name} with batch_size={cfg.schedule.batch_size}, "
              f"channels={cfg.model.channels}, k={cfg.model.k}, shape={list(cfg.data.shape)} ({str(e).splitlines()[0]}); "
              f"lower them, e.g. --set schedule.batch_size=4 --set model.channels=16", file=sys.stderr)
        return 1
    finally:
        log.removeHandler(console)
    print(f"trained {cfg.model.name} for {out['steps']} steps in {out['train_seconds']:.1f} s "
          f"(data {out['data_seconds']:.1f} s); best epoch {out['best_epoch']}")
    for i, rd in enumerate(out.get("dagger", []), 1):
        print(f"DAgger round {i}: {rd['rollouts_reached']:.1%} of the training rollouts reached the goal; trained "
              f"{rd['train_seconds']:.1f} s (rollouts {rd['data_seconds']:.1f} s), val accuracy {rd['val_accuracy']:.4f}")
    if out["test"]:
        print(f"test {out.get('test_unit', 'per-cell')}: loss {out['test']['loss']:.4f}, accuracy {out['test']['accuracy']:.4f}")
    if out["rollout"]:
        print(f"{'family':<10} {'n':>6} {'success':>8} {'optimal':>8} {'dev %':>7}")
        for fam, m in out["rollout"].items():
            print(f"{fam:<10} {m['n']:>6} {m['success']:>8.3f} {m['optimal']:>8.3f} {m['deviation']:>7.2f}")
    elif out.get("note"):
        print(out["note"])
    best = workdir / "best"
    if (best / "config.json").is_file():
        print(f"results: {workdir / 'results.json'}; model: {best}")
    else:  # stopped (--max-steps) before the first epoch ended: no best model is saved yet
        print(f"results: {workdir / 'results.json'}; no model saved yet: stopped at step {out['steps']} before the first "
              f"epoch ended (run again without --max-steps to resume)")
    return 0
