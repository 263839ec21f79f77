"""The optax training loop for dense-label grid planners (VIN, GPPN, ...).

The network sees a map and its goal and outputs move logits at every cell; the loss at
each labelled cell is ``-log P(optimal set)`` = ``logsumexp(legal logits) - logsumexp(optimal
logits)`` (illegal moves are masked out, so ties among optimal moves are never penalised),
averaged over the labelled cells of the batch. Accuracy = the arg-max legal move is optimal.

:func:`fit` runs epochs of a jitted train step over a seeded 60/20/20 split, validates every
epoch, keeps the best parameters by the validation metric, checkpoints with orbax (parameters,
optimiser state, config, history) and resumes an interrupted run exactly: the batch order is
a function of (seed, epoch) and the checkpoint holds everything else.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import time
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx

from pbjax.grid.legal import legal_moves
from pbjax.progress import Progress
from pbjax.train import checkpoint as ckpt
from pbjax.train.config import TrainConfig
from pbjax.train.data import Dataset, split_indices
from pbjax.train.optim import make_optimizer
from pbjax.train.plots import plot_history
from pbjax.train.tasks import DENSE_KEYS, batch_keys, task_of

__all__ = [
    "model_fns",
    "pure_apply",
    "loss_and_metrics",
    "make_train_step",
    "make_eval_step",
    "evaluate",
    "epochs_for_budget",
    "fit",
    "FitResult",
    "rollout_metrics",
    "train_and_evaluate",
]

log = logging.getLogger("pbjax.train")
log.propagate = False  # the run's log goes to its train.log (the CLI adds a console handler)


def model_fns(cfg: TrainConfig, key: jax.Array) -> tuple[Callable, dict]:
    """A pure ``apply(params, occupancy, goal) -> logits`` and the initial pure-dict params.

    The initialisation runs as one compiled call (eager initialisers compile one by one).
    """
    apply, init, *_ = _functions(_compile_key(cfg))
    return apply, init(key)


def pure_apply(model: nnx.Module) -> tuple[Callable, dict]:
    """Splits an nnx model into a pure apply function and its pure-dict parameters."""
    graphdef, state = nnx.split(model)

    def apply(params, occupancy, goal, **kw):
        st = jax.tree.map(lambda x: x, state)
        nnx.replace_by_pure_dict(st, params)
        return nnx.merge(graphdef, st)(occupancy, goal, **kw)

    return apply, nnx.to_pure_dict(state)


def loss_and_metrics(logits: jax.Array, labels: jax.Array, legal: jax.Array, weight: jax.Array | None = None) -> dict:
    """Sums of the set loss and of correct arg-max moves over labelled cells.

    Args:
      logits: ``float[B, *S, K]``.
      labels: ``bool[B, *S, K]`` multi-hot optimal moves (a subset of ``legal``).
      legal: ``bool[B, *S, K]`` legal moves.
      weight: ``float[B]`` per-map weight (0 drops a padding map); default 1.

    Returns:
      dict of scalars ``loss_sum``, ``correct``, ``count`` (labelled cells).
    """
    neg = jnp.finfo(jnp.float32).min
    lse_all = jax.nn.logsumexp(jnp.where(legal, logits, neg), axis=-1)
    lse_opt = jax.nn.logsumexp(jnp.where(labels, logits, neg), axis=-1)
    has = jnp.any(labels, axis=-1).astype(jnp.float32)
    if weight is not None:
        has = has * weight.reshape((-1,) + (1,) * (has.ndim - 1))
    best = jnp.argmax(jnp.where(legal, logits, neg), axis=-1)
    hit = jnp.take_along_axis(labels, best[..., None], axis=-1)[..., 0]
    return {
        "loss_sum": jnp.sum(has * (lse_all - lse_opt)),
        "correct": jnp.sum(has * hit),
        "count": jnp.sum(has),
    }


def _batch_terms(apply, cfg, params, batch, weight=None, deep=False):
    task = task_of(cfg.model)
    if task is not None:  # a network trained on another task (pbjax.train.tasks)
        return task.terms(apply, cfg, params, batch, weight)
    occ, goal, labels = batch["occupancy"], batch["goal"], batch["labels"]
    legal = legal_moves(occ, movement=cfg.movement)
    steps = cfg.model.deep_supervision() if deep else ()
    if not steps:
        return loss_and_metrics(apply(params, occ, goal), labels, legal, weight)
    logits = apply(params, occ, goal, steps=tuple(s for s, _ in steps) + (cfg.model.k,))
    t = loss_and_metrics(logits[-1], labels, legal, weight)
    # step s scores only the cells within its radius of the goal: the goal's influence can
    # have reached them, and once scored a cell is scored at every later step
    inter = 0.0
    for j, (_, radius) in enumerate(steps):
        near = (batch["cost_to_go"] <= radius)[..., None]
        inter += loss_and_metrics(logits[j], labels & near, legal, weight)["loss_sum"]
    return {**t, "loss_sum": t["loss_sum"] + inter / len(steps)}


def make_train_step(apply: Callable, tx: optax.GradientTransformation, cfg: TrainConfig) -> Callable:
    """The jitted ``step(params, opt_state, batch) -> (params, opt_state, metrics)``.

    ``batch`` holds ``occupancy: bool[B, H, W]``, ``goal: int32[B, 2]``,
    ``labels: bool[B, H, W, K]`` (and ``cost_to_go: float[B, H, W]`` under deep supervision);
    ``metrics`` has ``loss`` and ``accuracy`` of the batch (the accuracy of the final step;
    the loss adds the mean of the intermediate steps' losses under deep supervision).
    """

    def loss_fn(params, batch):
        t = _batch_terms(apply, cfg, params, batch, deep=True)
        n = jnp.maximum(t["count"], 1.0)
        return t["loss_sum"] / n, t["correct"] / n

    @jax.jit
    def step(params, opt_state, batch):
        (loss, acc), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, batch)
        updates, opt_state = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, {"loss": loss, "accuracy": acc}

    return step


def make_eval_step(apply: Callable, cfg: TrainConfig) -> Callable:
    """The jitted ``eval(params, batch, weight) -> {loss_sum, correct, count}``."""
    return jax.jit(lambda params, batch, weight: _batch_terms(apply, cfg, params, batch, weight))


def _gather(ds: Dataset, idx: np.ndarray, keys=DENSE_KEYS, cost: bool = False) -> dict:
    return {k: jnp.asarray(ds[k][idx]) for k in tuple(keys) + (("cost_to_go",) if cost and "cost_to_go" not in keys else ())}


def evaluate(eval_step: Callable, params, ds: Dataset, idx: np.ndarray, batch_size: int, *, keys=DENSE_KEYS) -> dict:
    """Mean loss and accuracy over the labelled cells of maps ``idx`` (fixed batch shape);
    ``keys``: the dataset arrays a batch holds (:func:`pbjax.train.tasks.batch_keys`)."""
    tot = {"loss_sum": 0.0, "correct": 0.0, "count": 0.0}
    idx = np.asarray(idx)
    for lo in range(0, len(idx), batch_size):
        part = idx[lo : lo + batch_size]
        w = np.ones(batch_size, np.float32)
        if len(part) < batch_size:  # pad with copies of the first map at weight 0
            w[len(part) :] = 0.0
            part = np.concatenate([part, np.full(batch_size - len(part), part[0])])
        t = jax.device_get(eval_step(params, _gather(ds, part, keys), jnp.asarray(w)))
        for k in tot:
            tot[k] += float(t[k])
    n = max(tot["count"], 1.0)
    return {"loss": tot["loss_sum"] / n, "accuracy": tot["correct"] / n}


def epochs_for_budget(cfg: TrainConfig, seconds: float, *, n_maps_total: int | None = None, repeats: int = 3,
                      step_seconds: float | None = None, eval_seconds: float | None = None) -> int:
    """The number of epochs of ``cfg`` that fit ``seconds`` of training on this machine.

    An epoch is ``train maps // batch_size`` train steps plus the validation pass; the step
    times come from timing the compiled train and eval steps on a random batch of ``cfg``'s
    shape (compilation excluded; the median of ``repeats`` calls), unless given. Runs sized
    this way compare at equal training time, and the epochs they get are kept in their
    config, so each can be rerun exactly.

    Args:
      cfg: the training config (model, sizes, batch size, split).
      seconds: the training budget, > 0.
      n_maps_total: dataset size (default: ``data.n_maps`` per family, as generated).
      step_seconds, eval_seconds: one train / eval step's time, instead of timing them.

    Returns:
      At least 1.
    """
    if not (seconds > 0 and math.isfinite(seconds)):
        raise ValueError(f"seconds: expected a finite budget > 0, got {seconds}")
    data, bs = cfg.data, cfg.schedule.batch_size
    n = data.n_maps * len(data.families) if n_maps_total is None else int(n_maps_total)
    n_train, n_val = int(round(data.split[0] * n)), int(round(data.split[1] * n))
    spe = n_train // bs
    if spe == 0:
        raise ValueError(f"batch_size: {bs} exceeds the {n_train} training maps")
    if step_seconds is None or eval_seconds is None:
        _, init, tx, step_fn, eval_fn = _functions(_compile_key(cfg))
        k_occ, k_lab = jax.random.split(jax.random.key(cfg.schedule.seed))
        occ = jax.random.uniform(k_occ, (bs,) + tuple(data.shape)) < 0.2
        goal = jnp.zeros((bs, 2), jnp.int32)
        legal = legal_moves(occ, movement=cfg.movement)
        batch = {"occupancy": occ, "goal": goal, "labels": legal & (jax.random.uniform(k_lab, legal.shape) < 0.3)}
        if cfg.model.deep_supervision():  # the arrays fit's batches hold, so fit reuses the probe's compiled steps
            batch["cost_to_go"] = jnp.zeros(occ.shape, jnp.float32)
        params = init(jax.random.key(cfg.schedule.seed))
        opt_state = tx.init(params)
        weight = jnp.ones(bs, jnp.float32)

        def median_time(call):
            jax.block_until_ready(call())  # compile
            ts = []
            for _ in range(max(1, int(repeats))):
                t0 = time.perf_counter()
                jax.block_until_ready(call())
                ts.append(time.perf_counter() - t0)
            return float(np.median(ts))

        if step_seconds is None:
            step_seconds = median_time(lambda: step_fn(params, opt_state, batch)[2])
        if eval_seconds is None:
            eval_seconds = median_time(lambda: eval_fn(params, batch, weight))
    per_epoch = spe * step_seconds + math.ceil(n_val / bs) * eval_seconds
    return max(1, int(seconds // per_epoch))


@dataclasses.dataclass
class FitResult:
    """What :func:`fit` returns.

    Attributes:
      params: final parameters; best_params: parameters of the best validation epoch.
      history: one dict per finished epoch (epoch, step, train/val loss and accuracy, seconds).
      step: number of train steps done; finished: whether all epochs ran.
      split: train / validation / test map indices.
      apply: the pure ``apply(params, occupancy, goal) -> logits``.
    """

    params: Any
    best_params: Any
    history: list
    step: int
    finished: bool
    split: tuple
    apply: Callable
    workdir: Path


def _compile_key(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with the parts that do not affect the compiled functions (all but
    :attr:`TrainConfig.COMPILE_PARTS`) set to defaults."""
    return TrainConfig(**{p: getattr(cfg, p) for p in TrainConfig.COMPILE_PARTS})


@functools.lru_cache(maxsize=8)
def _functions(cfg: TrainConfig):
    """Compiled ``(apply, init, tx, train_step, eval_step)`` shared by fits of one model setup
    (so a resumed or repeated run in the same process does not recompile)."""
    model = nnx.eval_shape(lambda: ckpt.build_model(cfg, jax.random.key(0)))
    apply, _ = pure_apply(model)
    init = jax.jit(lambda k: nnx.to_pure_dict(nnx.state(ckpt.build_model(cfg, k))))
    tx = make_optimizer(cfg.optim)
    return apply, init, tx, make_train_step(apply, tx, cfg), make_eval_step(apply, cfg)


def _saved_config(d: dict) -> TrainConfig | None:
    """The config a checkpoint recorded (None when it no longer parses)."""
    try:
        return TrainConfig.from_dict(d)
    except (TypeError, ValueError):
        return None


def _better(metric: str, new: float, old: float | None) -> bool:
    if old is None:
        return True
    return new > old if metric == "accuracy" else new < old


def fit(
    cfg: TrainConfig,
    dataset: Dataset,
    workdir,
    *,
    max_steps: int | None = None,
    resume: bool = True,
    progress: bool = True,
    plot: bool = True,
) -> FitResult:
    """Trains ``cfg.model`` on ``dataset`` (which needs the ``labels`` field).

    Args:
      cfg: the training config.
      dataset: a labelled dataset whose movement model matches ``cfg``.
      workdir: run folder: ``checkpoints/``, ``best/`` (the best model so far, in
        :func:`pbjax.train.load_model` form, written when the call returns), ``train.log``, ``curves.png``.
      max_steps: stop after this many total steps (simulates an interruption; a later call
        with ``resume=True`` continues).
      resume: continue from the newest checkpoint in ``workdir`` when there is one.
      progress: show a progress bar.
      plot: write ``curves.png`` after every epoch.

    Returns:
      A :class:`FitResult`.
    """
    if task_of(cfg.model) is not None:
        missing = [k for k in batch_keys(cfg.model) if k not in dataset]
        if missing:
            raise ValueError(f"dataset: model {cfg.model.name!r} trains on the arrays {missing}, which it lacks "
                             f"(pbjax.train.seq.sequence_dataset builds them)")
    elif "labels" not in dataset:
        raise ValueError("dataset: needs the 'labels' field (pbjax.train.data.augment(ds, ['labels']))")
    if cfg.model.deep_supervision() and "cost_to_go" not in dataset:
        raise ValueError("dataset: deep supervision (model.deep_every > 0) needs the 'cost_to_go' field")
    if dataset.movement != cfg.movement:
        fields = lambda m: ", ".join(f"{k}={v}" for k, v in m.to_dict().items())  # noqa: E731
        raise ValueError(f"dataset: labelled with {fields(dataset.movement)} but the config asks for {fields(cfg.movement)}")
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(workdir / "train.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:
        return _fit(cfg, dataset, workdir, max_steps, resume, progress, plot)
    finally:
        log.removeHandler(handler)
        handler.close()


def _fit(cfg, dataset, workdir, max_steps, resume, progress, plot):
    sched = cfg.schedule
    bs = sched.batch_size
    key = jax.random.key(sched.seed)
    k_split, k_init, k_shuffle = jax.random.split(key, 3)
    train_idx, val_idx, test_idx = split_indices(k_split, len(dataset), cfg.data.split)
    spe = len(train_idx) // bs
    if spe == 0:
        raise ValueError(f"batch_size: {bs} exceeds the {len(train_idx)} training maps")
    total = spe * sched.epochs
    keys = batch_keys(cfg.model, deep=bool(cfg.model.deep_supervision()))
    apply, init_fn, tx, step_fn, eval_fn = _functions(_compile_key(cfg))
    manager = ckpt.checkpoint_manager(workdir / "checkpoints", max_to_keep=sched.max_to_keep)
    resuming = resume and manager.latest_step() is not None
    params = init_fn(k_init)
    if sched.init_from and not resuming:  # a resumed run restores its own parameters
        start = ckpt.load_init_params(sched.init_from, cfg)
        params = jax.tree.map(lambda a, b: jnp.asarray(b, a.dtype), params, start)
        log.info("parameters from %s", sched.init_from)
    state = {"params": params, "opt_state": tx.init(params), "best_params": params, "step": jnp.asarray(0, jnp.int32)}
    meta = {"config": cfg.to_dict(), "history": [], "best": None, "running": [0.0, 0.0, 0]}
    if resuming:
        state, meta, _ = ckpt.restore_state(manager, state)
        # fields added since the checkpoint was made take their defaults, which keep the old behaviour
        if _saved_config(meta["config"]) != cfg:
            raise ValueError(f"{workdir}: its checkpoints were made with a different config; use a new workdir or resume=False")
        log.info("resumed at step %d", int(state["step"]))
    step = int(state["step"])
    stop = total if max_steps is None else min(total, int(max_steps))
    params, opt_state = state["params"], state["opt_state"]
    best_params = state["best_params"]
    history, best, running = meta["history"], meta["best"], list(meta["running"])
    log.info("model %s, %d/%d/%d maps, %d steps/epoch, %d epochs", cfg.model.name, len(train_idx), len(val_idx), len(test_idx), spe,
             sched.epochs)

    def snapshot():
        s = {"params": params, "opt_state": opt_state, "best_params": best_params, "step": jnp.asarray(step, jnp.int32)}
        ckpt.save_state(manager, step, s, {"config": cfg.to_dict(), "history": history, "best": best, "running": running})

    bar = None
    if progress:
        bar = Progress(total, initial=step)
    t_epoch = time.perf_counter()
    perm, perm_epoch = None, -1
    while step < stop:
        epoch, i = divmod(step, spe)
        if perm_epoch != epoch:
            perm = np.asarray(jax.random.permutation(jax.random.fold_in(k_shuffle, epoch), len(train_idx)))
            perm_epoch = epoch
        idx = train_idx[perm[i * bs : (i + 1) * bs]]
        params, opt_state, mt = step_fn(params, opt_state, _gather(dataset, idx, keys))
        mt = jax.device_get(mt)
        running = [running[0] + float(mt["loss"]), running[1] + float(mt["accuracy"]), running[2] + 1]
        step += 1
        if bar is not None:
            bar.update(1, f"train {cfg.model.name} loss {float(mt['loss']):.4f} acc {float(mt['accuracy']):.3f}")
        if not math.isfinite(float(mt["loss"])):
            raise FloatingPointError(f"training diverged at step {step}: loss {mt['loss']}; lower learning_rate")
        if step % spe == 0:
            v = evaluate(eval_fn, params, dataset, val_idx, bs, keys=keys)
            rec = {
                "epoch": epoch + 1,
                "step": step,
                "train_loss": running[0] / running[2],
                "train_accuracy": running[1] / running[2],
                "val_loss": v["loss"],
                "val_accuracy": v["accuracy"],
                "seconds": time.perf_counter() - t_epoch,
            }
            t_epoch = time.perf_counter()
            running = [0.0, 0.0, 0]
            score = v[sched.val_metric]
            if _better(sched.val_metric, score, None if best is None else best["score"]):
                best = {"score": score, "epoch": epoch + 1, "val": v}
                best_params = params
            history.append(rec)
            log.info(
                "epoch %d step %d train loss %.4f acc %.4f | val loss %.4f acc %.4f | %.1fs",
                rec["epoch"], step, rec["train_loss"], rec["train_accuracy"], rec["val_loss"], rec["val_accuracy"], rec["seconds"],
            )
            if plot:
                plot_history(history, workdir / "curves.png")
            snapshot()
        elif sched.checkpoint_every and step % sched.checkpoint_every == 0:
            snapshot()
    if bar is not None:
        bar.close()
    if manager.latest_step() != step:
        snapshot()
    manager.close()
    if best is not None:
        ckpt.save_model(workdir / "best", best_params, cfg, extra={"epoch": best["epoch"], "val": best["val"]})
    return FitResult(params, best_params, history, step, step >= total, (train_idx, val_idx, test_idx), apply, workdir)


def rollout_metrics(planner, ds: Dataset, idx=None, *, tol: float = 1e-3, all_states: bool = False) -> dict:
    """Success and optimality of a planner's rollouts on dataset maps (needs ``cost_to_go``),
    judged by :func:`pbjax.eval.metrics` under the dataset's movement model.

    Success: the path starts at the start, ends at the goal and every step is legal. Optimal:
    a success whose cost (its Euclidean length; its number of moves for a ``unit_cost``
    dataset) is within ``tol`` (relative) of the exact cost, the dataset's ``cost_to_go`` at
    the start.

    ``all_states`` (a learned planner's dense policy): also the GPPN paper's rates from every
    free cell (:func:`pbjax.train.diagnose.all_states_metrics`), from the same forward pass.

    Returns:
      dict with ``n``, ``success``, ``optimal`` (rates in [0, 1]), ``deviation`` (mean % excess
      cost over successes), ``solvable`` (rate of maps with a finite optimum), ``seconds``
      (of the forward pass and the rollouts), and with ``all_states`` ``all_success`` and
      ``all_optimal``.
    """
    from pbjax.eval.metrics import metrics

    idx = np.arange(len(ds)) if idx is None else np.asarray(idx)
    sub = ds.take(idx)
    problems = sub.problems()
    t0 = time.perf_counter()
    if all_states:
        policy = planner.policy(problems)
        res = planner.plan(jax.random.key(0), problems, policy=policy)
    else:
        res = planner.plan(jax.random.key(0), problems)
    jax.block_until_ready(res.path)
    seconds = time.perf_counter() - t0
    start, goal = sub["start"], sub["goal"]
    opt = sub["cost_to_go"][np.arange(len(idx)), start[:, 0], start[:, 1]]
    m = jax.device_get(metrics(problems, res, movement=ds.movement, optimal=opt))
    succ = np.asarray(m["success"], bool)
    dev = np.where(succ, np.asarray(m["path_deviation"], np.float64), np.nan)
    solvable = np.isfinite(opt)
    out = {
        "n": int(len(idx)),
        "success": float(succ.mean()) if len(idx) else float("nan"),
        "optimal": float((succ & (dev <= tol * 100.0)).mean()) if len(idx) else float("nan"),
        "deviation": float(np.nanmean(dev)) if succ.any() else float("nan"),
        "solvable": float(solvable.mean()) if len(idx) else float("nan"),
        "seconds": seconds,
    }
    if all_states:
        from pbjax.train.diagnose import all_states_metrics, policy_path_costs

        pc = policy_path_costs(np.asarray(policy[0]), np.asarray(policy[1]), goal, movement=ds.movement)
        every = all_states_metrics(pc, sub["cost_to_go"], goal, tol=tol)
        out.update(all_success=every["success"], all_optimal=every["optimal"])
    return out


def train_and_evaluate(cfg: TrainConfig, workdir, *, dataset: Dataset | None = None, max_steps: int | None = None,
                       resume: bool = True, progress: bool = True, key: jax.Array | None = None) -> dict:
    """Dataset (load, or generate and save), :func:`fit`, then test-split results.

    Args:
      cfg: the config; ``cfg.data.dataset`` names a saved dataset, else ``data.n_maps`` maps of
        each of ``data.families`` at ``data.shape`` are generated under ``cfg.movement`` (and
        saved as ``workdir/dataset.npz``, reused by a resumed run).
      workdir: the run folder (see :func:`fit`); ``results.json`` is written there.
      dataset: use this dataset instead.
      key: generation key; default ``fold_in(key(schedule.seed), 1)``.

    Returns:
      dict with ``config``, ``train_seconds`` (the recorded seconds of the run's epochs,
      whichever call trained them, so a resumed run counts the epochs trained before it
      stopped and not the time the resume took; the fit call's wall time when no epoch
      finished), ``history``, ``test`` (per-cell loss/accuracy of
      the best model), ``rollout`` (per family: success, optimal, deviation, n) and
      ``best_epoch``.
    """
    import json

    from pbjax.planners.learned import LearnedPlanner
    from pbjax.train.data import augment, generate_dataset, load_dataset, save_dataset

    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    data, bs = cfg.data, cfg.schedule.batch_size
    if dataset is None:
        saved = Path(data.dataset) if data.dataset else workdir / "dataset.npz"
        if saved.is_file():
            dataset = load_dataset(saved)
        elif data.dataset:
            raise FileNotFoundError(f"config field 'data.dataset': {data.dataset!r} not found")
        else:
            gkey = jax.random.fold_in(jax.random.key(cfg.schedule.seed), 1) if key is None else key
            dataset = generate_dataset(gkey, families=data.families, n_maps=data.n_maps, shape=data.shape, movement=cfg.movement,
                                       fields=("labels",))
            save_dataset(saved, dataset)
    if "labels" not in dataset:
        dataset = augment(dataset, ["labels"])
    t_data = time.perf_counter() - t0
    t1 = time.perf_counter()
    r = fit(cfg, dataset, workdir, max_steps=max_steps, resume=resume, progress=progress)
    t_train = time.perf_counter() - t1
    _, _, test_idx = r.split
    _, _, _, _, eval_fn = _functions(_compile_key(cfg))
    test = evaluate(eval_fn, r.best_params, dataset, test_idx, bs) if len(test_idx) else {}
    model = nnx.eval_shape(lambda: ckpt.build_model(cfg, jax.random.key(0)))
    state = nnx.state(model, nnx.Param)
    nnx.replace_by_pure_dict(state, r.best_params)
    nnx.update(model, state)
    planner = LearnedPlanner(cfg.model.name, model, cfg.network, batch_size=bs)
    fams = dataset.meta.get("families") or ["all"]
    rollout = {}
    for f, name in enumerate(fams):
        idx = test_idx[dataset["family_id"][test_idx] == f] if dataset.meta.get("families") else test_idx
        if len(idx):
            rollout[name] = rollout_metrics(planner, dataset, idx)
    vm = cfg.schedule.val_metric
    out = {
        "config": cfg.to_dict(),
        "data_seconds": t_data,
        "train_seconds": sum(h["seconds"] for h in r.history) if r.history else t_train,
        "steps": r.step,
        "finished": r.finished,
        "history": r.history,
        "best_epoch": max(r.history, key=lambda h: h["val_" + vm] * (1 if vm == "accuracy" else -1))["epoch"] if r.history else None,
        "test": test,
        "rollout": rollout,
    }
    (workdir / "results.json").write_text(json.dumps(out, indent=1))
    return out
