"""``pbjax train`` for the sequence models and the CAE: end to end on a few 16x16 maps.

One tiny Online LSTM is trained through the CLI uninterrupted (the reference run) and again
stopped by ``--max-steps`` mid-epoch and resumed; its saved model is loaded as a planner and
its rollouts are re-checked with the LSTM tests' reference path checker and a numpy
path-length oracle. The default tests train on 15 random-fill maps (numpy, tagged with three
family names) given as ``data.dataset``, which the CLI labels for the sequence task: the map
generators' compiles would triple the file's time; the slow CAE test generates its maps.
"""

import contextlib
import importlib.util
import io
import json
from pathlib import Path

import jax
import numpy as np
import pytest

from cli_runs import FAMILIES, save_random_maps
from cli_runs import train as _train

SETS = [f"data.families={list(FAMILIES)}", "data.shape=[16,16]", "schedule.epochs=2", "schedule.batch_size=3",
        "model.hidden=8", "model.head=8", "model.layers=1", "max_steps_factor=4.0"]


def _oracle():
    spec = importlib.util.spec_from_file_location("lstm_conftest", Path(__file__).resolve().parents[1] / "lstm" / "conftest.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.legal_path_oracle


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run: its folder and what it printed."""
    tmp = tmp_path_factory.mktemp("seq")
    save_random_maps(tmp / "maps.npz", 3)
    wd = tmp / "full"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert _train("online_lstm", wd, SETS + [f"data.dataset={tmp / 'maps.npz'}"]) == 0
    return wd, out.getvalue()


def _test_split(wd):
    """The labelled maps and the test maps' indices, from the run's seed and split as
    split_indices draws them."""
    from pbjax.train import load_dataset, split_indices

    ds = load_dataset(wd.parent / "maps.npz")
    k_split = jax.random.split(jax.random.key(0), 3)[0]  # schedule.seed 0; fit's first split key
    return ds, split_indices(k_split, len(ds), (0.6, 0.2, 0.2))[2]


def test_table_lists_the_test_families(reference):
    wd, out = reference
    ds, test = _test_split(wd)
    want = {f: int(np.sum(ds["family_id"][test] == i)) for i, f in enumerate(FAMILIES)}
    rows = {}
    lines = out.splitlines()
    head = next(i for i, line in enumerate(lines) if line.split()[:2] == ["family", "n"])
    for line in lines[head + 1:]:
        parts = line.split()
        if parts and parts[0] in FAMILIES:
            rows[parts[0]] = int(parts[1])
    assert rows == {f: n for f, n in want.items() if n}
    assert "test per-step: loss" in out and f"model: {wd / 'best'}" in out


def test_saved_model_plans_legal_paths_with_the_printed_rates(reference):
    from train_oracle import dijkstra

    from pbjax.planners import make

    wd, _ = reference
    ds, test = _test_split(wd)
    planner = make("online_lstm", checkpoint=wd)  # the workdir: its best/ model
    sub = ds.take(test)
    res = planner.plan(jax.random.key(0), sub.problems())
    path, n = np.asarray(res.path).astype(int), np.asarray(res.path_len)
    check = _oracle()
    results = json.loads((wd / "results.json").read_text())["rollout"]
    for i, fam in enumerate(FAMILIES):
        sel = np.nonzero(sub["family_id"] == i)[0]
        if not len(sel):
            continue
        succ, dev = [], []
        for j in sel:
            ok, why = check(sub["occupancy"][j], sub["start"][j], sub["goal"][j], path[j], int(n[j]))
            assert ok, why
            p = path[j, : n[j]]
            reached = tuple(p[-1]) == tuple(sub["goal"][j])
            succ.append(reached)
            if reached:  # Euclidean length against the exact optimum (the oracle's Dijkstra, 8-connected)
                length = np.sum(np.hypot(*np.diff(p, axis=0).T))
                opt = dijkstra(sub["occupancy"][j], sub["goal"][j], 8)[tuple(sub["start"][j])]
                dev.append(100.0 * (length / opt - 1.0))
        r = results[fam]
        assert r["n"] == len(sel) and r["success"] == pytest.approx(np.mean(succ))
        if dev:
            assert r["deviation"] == pytest.approx(np.mean(dev), rel=1e-4, abs=1e-3)
        else:
            assert np.isnan(r["deviation"])


def test_resume_after_max_steps_matches_the_uninterrupted_run(reference, tmp_path, capsys):
    from pbjax.nets import load_network
    from flax import nnx

    wd, _ = reference
    sets = SETS + [f"data.dataset={wd.parent / 'maps.npz'}"]
    assert _train("online_lstm", tmp_path, sets, "--max-steps", "4") == 0  # 9 train maps, 3 steps per epoch: inside epoch 2
    assert "for 4 steps" in capsys.readouterr().out
    assert _train("online_lstm", tmp_path, sets) == 0
    assert "resumed at step 4" in (tmp_path / "train.log").read_text()
    full, part = (json.loads((d / "results.json").read_text()) for d in (wd, tmp_path))
    assert part["steps"] == full["steps"] == 6
    for a, b in zip(full["history"], part["history"]):
        assert {k: v for k, v in a.items() if k != "seconds"} == {k: v for k, v in b.items() if k != "seconds"}
    assert part["rollout"] == {f: {**m, "seconds": part["rollout"][f]["seconds"]} for f, m in full["rollout"].items()}
    pa, pb = (jax.tree.leaves(nnx.state(load_network(d / "best")[0], nnx.Param)) for d in (wd, tmp_path))
    assert len(pa) == len(pb) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(pa, pb))


def test_dagger_epochs_run_rounds_on_the_training_maps_only(reference, tmp_path, capsys, monkeypatch):
    """schedule.dagger_epochs: the first fit is the reference run's, the round rolls out on
    its 9 training maps only (never the validation or test maps), trains on them beside
    the 9 optimal trajectories with the same validation and test maps, and its model
    becomes WORKDIR/best."""
    from flax import nnx

    from pbjax.nets import load_network
    from pbjax.train import seq, split_indices

    wd, _ = reference
    seen = []
    real = seq.rollout_dataset
    monkeypatch.setattr(seq, "rollout_dataset", lambda problems, *a, **k: (seen.append(problems), real(problems, *a, **k))[1])
    sets = SETS + [f"data.dataset={wd.parent / 'maps.npz'}", "schedule.dagger_epochs=[1]", "schedule.dagger_learning_rate=1e-3"]
    assert _train("online_lstm", tmp_path, sets) == 0
    out = capsys.readouterr().out
    assert "DAgger round 1: " in out and "of the training rollouts reached the goal" in out
    ds, _ = _test_split(wd)
    train, val, test = split_indices(jax.random.split(jax.random.key(0), 3)[0], len(ds), (0.6, 0.2, 0.2))
    (rolled,) = seen
    assert np.array_equal(np.asarray(rolled.start), ds["start"][train]) and np.array_equal(np.asarray(rolled.goal), ds["goal"][train])
    assert np.array_equal(np.asarray(rolled.occupancy), ds["occupancy"][train])
    assert "model online_lstm, 18/3/3 maps" in (tmp_path / "dagger1" / "train.log").read_text()
    params = lambda d: jax.tree.leaves(nnx.state(load_network(d)[0], nnx.Param))  # noqa: E731
    same = lambda a, b: all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b))  # noqa: E731
    assert same(params(tmp_path / "best.fit"), params(wd / "best"))  # the first fit: the reference run's model
    assert same(params(tmp_path / "best"), params(tmp_path / "dagger1" / "best"))
    assert not same(params(tmp_path / "best"), params(wd / "best"))
    kept = params(tmp_path / "best")
    assert _train("online_lstm", tmp_path, sets) == 0  # run again: both fits resume finished, nothing changes
    assert same(params(tmp_path / "best"), kept) and same(params(tmp_path / "best.fit"), params(wd / "best"))
    res = json.loads((tmp_path / "results.json").read_text())
    assert len(res["dagger"]) == 1 and res["rollout"] and set(res["rollout"]) == set(json.loads((wd / "results.json").read_text())["rollout"])
    # a dense network has no DAgger rounds: the field is named before any data is made
    assert _train("vin", tmp_path / "vin", ["schedule.dagger_epochs=[1]"]) == 2
    assert "schedule.dagger_epochs" in capsys.readouterr().err and not (tmp_path / "vin").exists()


@pytest.mark.slow
def test_dagger_round_fine_tunes_on_the_models_own_rollouts(reference):
    from pbjax.planners import make
    from pbjax.train import TrainConfig, load_dataset
    from pbjax.train.seq import add_sequence_labels, dagger

    wd, _ = reference
    ds = add_sequence_labels(load_dataset(wd.parent / "maps.npz"))  # the reference run's labelled maps
    cfg = TrainConfig.from_dict(json.loads((wd / "results.json").read_text())["config"])
    best, (rec,) = dagger(cfg, ds, wd, [1], learning_rate=1e-3, progress=False)
    assert best == wd.parent / "full_dagger1" / "best" and (best / "config.json").is_file()
    # 15 optimal trajectories + 15 rollouts, split 0.6 / 0.2 / 0.2
    assert "18/6/6 maps" in (wd.parent / "full_dagger1" / "train.log").read_text()
    # the rollouts it labelled are the planner's, capped at the trajectories' length
    planner = make("online_lstm", checkpoint=wd, max_steps=ds["step_labels"].shape[1])
    res = planner.plan(jax.random.key(0), ds.problems())
    last = np.asarray(res.path)[np.arange(len(ds)), np.asarray(res.path_len) - 1].astype(int)
    assert rec["rollouts_reached"] == pytest.approx(np.mean(np.all(last == ds["goal"], 1)))
    assert make("online_lstm", checkpoint=best).name == "online_lstm"


@pytest.mark.slow
def test_cae_then_cae_lstm_keeps_the_trained_encoder(tmp_path, capsys):
    from pbjax.nets import load_network

    small = ["model.size=16", "model.channels=[4,4]", "model.latent=4"]
    base = ["data.n_maps=4"] + SETS[:4]
    assert _train("cae", tmp_path / "cae", base + small) == 0
    out = capsys.readouterr().out
    assert "test per-cell reconstruction: loss" in out and "no planner" in out
    enc = ["model.cae_size=16", "model.cae_channels=[4,4]", "model.cae_latent=4", "model.hidden=8", "model.head=8"]
    assert _train("cae_lstm", tmp_path / "cl", base + enc + [f"schedule.init_from={tmp_path / 'cae'}"]) == 0
    assert "family" in capsys.readouterr().out
    cae, _, _ = load_network(tmp_path / "cae" / "best")
    cl, _, _ = load_network(tmp_path / "cl" / "best")
    from flax import nnx

    a, b = (jax.tree.leaves(nnx.state(m, nnx.Param)) for m in (cae, cl.cae))
    assert all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b))  # frozen: exactly the CAE's
