"""The experiment scripts run end to end (tiny settings) and report what they claim."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "experiments" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_train_vin_gppn_quick(tmp_path, capsys):
    mod = _load("train_vin_gppn")
    assert mod.main(["--quick", "--setups", "64", "--models", "vin", "--workdir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = json.loads((tmp_path / "summary.json").read_text())
    assert [r["family"] for r in rows] == ["uniform", "block", "house"]
    for r in rows:
        assert r["n"] == 16 and 0.0 <= r["success"] <= 1.0 and r["optimal"] <= r["success"] and r["train_seconds"] > 0
        assert 0.0 <= r["all_optimal"] <= r["all_success"] <= 1.0
    assert "held-out rollouts (16 maps per family)" in out and "success>=0.800:" in out
    assert (tmp_path / "64_vin" / "best" / "config.json").is_file() and (tmp_path / "64_vin" / "curves.png").is_file()
    with pytest.raises(SystemExit):
        mod.main(["--quick", "--time-budget", "60", "--epochs", "2", "--workdir", str(tmp_path)])
    assert "--time-budget: expected seconds > 0 and no --epochs" in capsys.readouterr().err


def test_train_vin_gppn_28g_is_the_28_recipe_under_the_gppn_papers_movement_model(tmp_path, capsys):
    mod = _load("train_vin_gppn")
    from pbjax.moves import MovementModel

    for table in (mod.CPU_CONFIGS, mod.GPU_CONFIGS):
        cfg = table[("28g", "gppn")]
        assert cfg.movement.unit_cost and cfg.movement.corner_cutting
        assert cfg.replace(movement=MovementModel()) == table[("28", "gppn")]
    assert mod.CPU_PRETRAIN[("28g", "gppn")] == mod.CPU_PRETRAIN[("28", "gppn")]
    with pytest.raises(SystemExit):
        mod.main(["--setups", "32", "--workdir", str(tmp_path)])
    assert "--setups / --models: unknown '32'" in capsys.readouterr().err


@pytest.mark.slow
def test_train_vin_gppn_28g_trains_under_the_gppn_papers_movement_model(tmp_path, capsys):
    from pbjax.train import load_dataset

    mod = _load("train_vin_gppn")
    assert mod.main(["--quick", "--setups", "28g", "--models", "gppn", "--workdir", str(tmp_path)]) == 0
    assert "all_optimal>=0.965:" in capsys.readouterr().out  # the paper's target is checked on this setup
    movement = load_dataset(tmp_path / "28g_gppn" / "dataset.npz").movement
    assert movement.unit_cost and movement.corner_cutting


def test_portable_config_keeps_the_whole_curriculum(tmp_path):
    """A model continued from a shipped one (itself from a first stage) records both earlier
    stages, in order, and no path of the training machine."""
    mod = _load("train_vin_gppn")
    shipped = {"config": {"k": 64, "shape": [32, 32], "init_from": ""}, "curriculum": {"stage1": {"k": 32, "shape": [16, 16]}}}
    cont = tmp_path / "config.json"
    cont.write_text(json.dumps({"config": {"k": 128, "shape": [64, 64], "init_from": "/machine/path/weights/vin"}}))
    mod.portable_config(cont, heldout=[{"success": 0.5}], init=shipped)
    blob = json.loads(cont.read_text())
    assert blob["config"]["init_from"] == "" and "/machine" not in cont.read_text()
    assert blob["curriculum"] == {"stage1": {"k": 32, "shape": [16, 16]}, "stage2": {"k": 64, "shape": [32, 32]}}
    assert blob["heldout"] == [{"success": 0.5}]


def test_portable_config_follows_a_chain_of_stage_folders(tmp_path):
    """Stages trained in one run point at each other's folders; the shipped config lists them
    all, first stage first, without the folders' paths."""
    mod = _load("train_vin_gppn")
    cfgs = {"stage1": {"k": 64, "shape": [32, 32], "init_from": ""},
            "stage2": {"k": 128, "shape": [64, 64], "epochs": 8, "init_from": str(tmp_path / "stage1" / "best")}}
    for name, c in cfgs.items():
        (tmp_path / name / "best").mkdir(parents=True)
        (tmp_path / name / "best" / "config.json").write_text(json.dumps({"config": c}))
    final = tmp_path / "config.json"
    final.write_text(json.dumps({"config": {"k": 128, "epochs": 20, "init_from": str(tmp_path / "stage2" / "best")}}))
    mod.portable_config(final)
    blob = json.loads(final.read_text())
    assert str(tmp_path) not in final.read_text() and blob["config"]["init_from"] == ""
    assert blob["curriculum"] == {"stage1": {"k": 64, "shape": [32, 32]}, "stage2": {"k": 128, "shape": [64, 64], "epochs": 8}}


def test_portable_config_reads_nested_stage_configs(tmp_path):
    """Stages saved with nested configs (``schedule.init_from``) chain the same way, back to a
    shipped model whose config and curriculum are in the one-table form."""
    mod = _load("train_vin_gppn")
    shipped = {"config": {"k": 64, "init_from": ""}, "curriculum": {"stage1": {"k": 32}}}
    (tmp_path / "shipped").mkdir()
    (tmp_path / "shipped" / "config.json").write_text(json.dumps(shipped))
    s2 = {"model": {"name": "vin", "k": 96}, "schedule": {"epochs": 3, "init_from": str(tmp_path / "shipped")}}
    (tmp_path / "s2").mkdir()
    (tmp_path / "s2" / "config.json").write_text(json.dumps({"config": s2}))
    final = tmp_path / "config.json"
    final.write_text(json.dumps({"config": {"model": {"name": "vin", "k": 128},
                                            "schedule": {"epochs": 8, "init_from": str(tmp_path / "s2")}}}))
    mod.portable_config(final)
    blob = json.loads(final.read_text())
    assert blob["config"]["schedule"] == {"epochs": 8, "init_from": ""} and str(tmp_path) not in final.read_text()
    assert blob["curriculum"] == {"stage1": {"k": 32}, "stage2": {"k": 64},
                                  "stage3": {"model": {"name": "vin", "k": 96}, "schedule": {"epochs": 3}}}


def test_gppn_ablation_argument_errors(tmp_path, capsys):
    mod = _load("gppn_ablation")
    with pytest.raises(SystemExit):
        mod.main(["--variants", "nope", "--workdir", str(tmp_path)])
    assert "unknown ['nope']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        mod.main(["--quick", "--time-budget", "0", "--workdir", str(tmp_path)])
    assert "--time-budget: expected seconds > 0" in capsys.readouterr().err


@pytest.mark.slow
def test_gppn_ablation_quick(tmp_path, capsys):
    mod = _load("gppn_ablation")
    assert mod.main(["--quick", "--variants", "paper,both", "--workdir", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "summary.json").read_text())
    assert [r["variant"] for r in rows] == ["paper", "both"]
    assert rows[1]["changes"] == {"policy_kernel": 3, "forget_bias": 1.0}
    for r in rows:
        assert 0 <= r["accuracy"] <= 1 and r["mean"] == sum(r[f] for f in ("uniform", "block", "house")) / 3
    both = json.loads((tmp_path / "both" / "results.json").read_text())["config"]
    assert (both["model"]["policy_kernel"], both["model"]["forget_bias"], both["model"]["k"], both["schedule"]["epochs"]) == (3, 1.0, 4, 1)
    assert "variant" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        mod.main(["--variants", "nope", "--workdir", str(tmp_path)])
    assert "unknown ['nope']" in capsys.readouterr().err
    # equal time: a budget too small for one epoch still trains one, and the table says so
    assert mod.main(["--quick", "--variants", "h32", "--time-budget", "1e-6", "--workdir", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "summary.json").read_text())[0]["epochs"] == 1
    assert "a 1e-06 s budget" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        mod.main(["--quick", "--time-budget", "0", "--workdir", str(tmp_path)])
    assert "--time-budget: expected seconds > 0" in capsys.readouterr().err


def test_learned_diagnostics_quick(capsys):
    mod = _load("learned_diagnostics")
    assert mod.main(["--quick", "--planner", "gppn", "--k", "2"]) == 0
    out = capsys.readouterr().out
    assert "reach 4 cells" in out  # k=4, F=3: one cell per iteration
    assert "per-cell accuracy by cost to goal" in out and "rollouts: how they ended" in out
    assert "rollout success at test-time k" in out
    with pytest.raises(SystemExit):
        mod.main(["--quick", "--k", "0"])
    assert "--k: iteration counts must be >= 1" in capsys.readouterr().err


def test_trained_seconds_counts_every_stage_of_the_started_from_run(tmp_path):
    """Continuing a run of the script counts all its stages (its heldout.json), not only its
    last stage's results.json; a shipped config's record comes first."""
    mod = _load("train_vin_gppn")
    best = tmp_path / "run" / "best"
    best.mkdir(parents=True)
    assert mod.trained_seconds(best, {}) == 0.0
    (best.parent / "results.json").write_text(json.dumps({"train_seconds": 293.0}))
    assert mod.trained_seconds(best, {}) == 293.0
    (best.parent / "heldout.json").write_text(json.dumps([{"family": "uniform", "train_seconds": 1767.0}]))
    assert mod.trained_seconds(best, {}) == 1767.0
    assert mod.trained_seconds(best, {"heldout": [{"train_seconds": 2730.0}]}) == 2730.0


@pytest.mark.slow
def test_a_continued_setup_trains_its_base_in_the_base_setups_folder(tmp_path, monkeypatch):
    """The 64x64 GPPN recipe goes on from the 28x28 setup's model: that model is trained in
    28_gppn/ (all its stages), the 64x64 stage starts from its best/ and counts its time, and a
    later run of the 28 setup resumes it instead of training it again."""
    mod = _load("train_vin_gppn")
    from pbjax.nets import GPPNConfig

    tiny = dict(shape=(8, 8), batch_size=4, epochs=1, learning_rate=1e-3)
    monkeypatch.setattr(mod, "CPU_CONFIGS", {("64", "gppn"): mod.run(GPPNConfig(k=4, channels=4), **tiny),
                                             ("28", "gppn"): mod.run(GPPNConfig(k=3, channels=4), **tiny)})
    monkeypatch.setattr(mod, "CPU_PRETRAIN", {("28", "gppn"): [(dict(model=dict(k=2)), 10, False)]})
    monkeypatch.setattr(mod, "CPU_TRAIN_MAPS", {("64", "gppn"): 10, ("28", "gppn"): 10})
    assert mod.main(["--setups", "64", "--models", "gppn", "--n-test", "1", "--workdir", str(tmp_path)]) == 0
    cfg64 = json.loads((tmp_path / "64_gppn" / "best" / "config.json").read_text())["config"]
    assert cfg64["model"]["k"] == 4 and cfg64["schedule"]["init_from"] == str(tmp_path / "28_gppn" / "best")
    cfg28 = json.loads((tmp_path / "28_gppn" / "best" / "config.json").read_text())["config"]
    assert cfg28["model"]["k"] == 3 and cfg28["schedule"]["init_from"] == str(tmp_path / "28_gppn" / "stage1" / "best")
    assert not (tmp_path / "64_gppn" / "stage1").exists()
    stages = [json.loads((tmp_path / d / "results.json").read_text())["train_seconds"] for d in ("28_gppn/stage1", "28_gppn", "64_gppn")]
    row = json.loads((tmp_path / "64_gppn" / "heldout.json").read_text())[0]
    assert row["train_seconds"] == pytest.approx(sum(stages))
    assert mod.main(["--setups", "28", "--models", "gppn", "--n-test", "1", "--workdir", str(tmp_path)]) == 0
    assert (tmp_path / "28_gppn" / "train.log").read_text().count(" epoch 1 ") == 1  # resumed, not trained again
    # both setups in one process: the 28 setup's stages are trained once, not resumed again
    calls = []
    train = mod.train_and_evaluate
    monkeypatch.setattr(mod, "train_and_evaluate", lambda cfg, wd, **kw: calls.append(Path(wd).name) or train(cfg, wd, **kw))
    assert mod.main(["--setups", "64,28", "--models", "gppn", "--n-test", "1", "--workdir", str(tmp_path / "both")]) == 0
    assert calls == ["stage1", "28_gppn", "64_gppn"]
    rows = json.loads((tmp_path / "both" / "summary.json").read_text())
    assert [r["setup"] for r in rows] == ["64"] * 3 + ["28"] * 3


@pytest.mark.slow
def test_train_lstm_wpn_mpnet_quick(tmp_path, capsys):
    """The issue #22 script end to end at its tiny preset: every model trains and every planner
    is scored (untrained networks; the figures are not checked, the table and records are)."""
    mod = _load("train_lstm_wpn_mpnet")
    models = "online_lstm,cae,cae_lstm,bagging_lstm,mpnet"
    assert mod.main(["--quick", "--no-progress", "--no-street", "--out", str(tmp_path), "--models", models]) == 0
    out = capsys.readouterr().out
    records = json.loads((tmp_path / "train_records.json").read_text())
    assert list(records) == models.split(",") and all(r["wall_seconds"] > 0 for r in records.values())
    res = json.loads((tmp_path / "eval.json").read_text())
    assert list(res) == list(mod.PLANNERS)
    for name, by in res.items():
        assert by["64"]["n"] == 24 and 0.0 <= by["64"]["success"] <= 100.0 and f"| {name} | 64x64 | 24 |" in out
    for name in ("wpn", "wpn_view", "mpnet_hybrid"):  # every solvable problem is solved, whatever the network
        assert res[name]["64"]["success"] == 100.0


def test_wpn_view_unseen_cost_search_against_hand_cases_and_astar():
    """The experiment's Dijkstra: with every cell seen it finds the A* optimum (random maps);
    with an unseen short cut it takes the seen detour once the cut costs more (hand-computed)."""
    import jax
    import numpy as np

    from pbjax import make_problems
    from pbjax import planners as P
    from pbjax.moves import path_cost

    mod = _load("wpn_view_unseen_cost")
    rng = np.random.default_rng(3)
    occ = rng.random((6, 16, 16)) < 0.3
    occ[:, 0, 0] = occ[:, -1, -1] = False
    res = P.make("astar").plan(jax.random.key(0), make_problems(occ, np.zeros((6, 2), int), np.full((6, 2), 15)))
    for i in range(6):
        path, cost, _ = mod.dijkstra(occ[i], np.ones((16, 16), bool), (0, 0), (15, 15), 5.0)
        if int(res.path_len[i]) == 0:
            assert path is None
            continue
        want = path_cost(np.asarray(res.path[i]), int(res.path_len[i]))
        assert cost == pytest.approx(want, abs=1e-9) and path_cost(path) == pytest.approx(want, abs=1e-9)
    # a 3x5 room: the straight row 1 from (1, 0) to (1, 4) is unseen, rows 0 and 2 around it seen
    blocked = np.zeros((3, 5), bool)
    seen = np.ones((3, 5), bool)
    seen[1, 1:4] = False
    straight, cost1, _ = mod.dijkstra(blocked, seen, (1, 0), (1, 4), 1.0)
    assert cost1 == pytest.approx(4.0) and [tuple(c) for c in straight] == [(1, x) for x in range(5)]
    # w = 1.2: the straight row costs 1.2 * 3 + 1 = 4.6, still under the seen detour's 2 sqrt(2) + 2 = 4.83
    _, cost_low, _ = mod.dijkstra(blocked, seen, (1, 0), (1, 4), 1.2)
    assert cost_low == pytest.approx(4.6)
    # w = 2: straight 2 * 3 + 1 = 7, the detour through row 0 (or 2) 2 sqrt(2) + 2 = 4.83
    detour, cost2, _ = mod.dijkstra(blocked, seen, (1, 0), (1, 4), 2.0)
    assert cost2 == pytest.approx(2 * np.sqrt(2) + 2) and all(seen[tuple(c)] for c in detour)


def test_wpn_view_unseen_cost_per_cell_factors():
    """A factor map instead of one number (hand-computed): a dear unseen cell in the middle of
    the 3x5 room's row 1 sends the path around it through the seen rows."""
    import numpy as np

    mod = _load("wpn_view_unseen_cost")
    blocked = np.zeros((3, 5), bool)
    seen = np.ones((3, 5), bool)
    seen[1, 1:4] = False
    factor = np.ones((3, 5))
    factor[1, 2] = 5.0
    # straight: 1 + 5 + 1 + 1 = 8; around (1, 2): 1 + 2 sqrt(2) + 1 = 4.83
    path, cost, _ = mod.dijkstra(blocked, seen, (1, 0), (1, 4), factor)
    assert cost == pytest.approx(2 + 2 * np.sqrt(2)) and (1, 2) not in [tuple(c) for c in path]
    factor[1, 2] = 1.5  # straight 4.5 < 4.83
    path, cost, _ = mod.dijkstra(blocked, seen, (1, 0), (1, 4), factor)
    assert cost == pytest.approx(4.5) and [tuple(c) for c in path] == [(1, x) for x in range(5)]


def test_wpn_view_learned_prior_views_and_quick_run(capsys):
    """The recorded views are true to the map (a cell seen free is free, one seen blocked is
    blocked) and the experiment runs end to end on a few maps."""
    import jax
    import numpy as np

    from pbjax import eval as ev
    from pbjax import planners as P

    mod = _load("wpn_view_learned_prior")
    problems, _, _ = ev.generate_families(["house"], jax.random.key(5), 4, shape=(64, 64))
    x, y = mod.record_views(problems, P.make("wpn_view", trace=True))
    assert x.shape[0] == y.shape[0] > 0 and x.shape[1:] == (64, 64, 3)
    assert np.all(x.sum(-1) == 1)  # one state per cell
    assert not np.any((x[..., 0] > 0) & y) and np.all(y[x[..., 1] > 0])
    assert mod.main(["--families", "block", "--train-n", "2", "--n", "2", "--steps", "2", "--channels", "4",
                     "--lambdas", "1", "--forms", "odds,threshold"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("views:") and "held-out unseen-cell loss" in lines[-4]
    assert "shipped" in lines[-3] and "prior odds, lam 1" in lines[-2] and "prior threshold, lam 1" in lines[-1]
    assert all("success 100.0 %" in line for line in lines[-3:])
    with pytest.raises(SystemExit):
        mod.main(["--seed", "3", "--train-seed", "3"])


def test_wpn_view_unseen_cost_quick(capsys):
    mod = _load("wpn_view_unseen_cost")
    assert mod.main(["--families", "block", "--n", "3", "--costs", "2"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and "shipped" in lines[0] and "unseen cost 2" in lines[1]
    assert all("success 100.0 %" in line for line in lines)
    with pytest.raises(SystemExit):
        mod.main(["--costs", "0"])


def test_wpn_view_cost_to_go_frontier_choice_by_hand():
    """The frontier choice on a 5x7 room (hand-computed): columns 0-2 seen free, 3-6 unseen,
    agent at (2, 0), goal at (2, 6)."""
    import jax.numpy as jnp
    import numpy as np

    mod = _load("wpn_view_cost_to_go")
    blocked = np.zeros((1, 5, 7), bool)
    looked = np.zeros((1, 5, 7), bool)
    looked[:, :, :3] = True
    pos, goal = jnp.asarray([[2, 0]]), jnp.asarray([[2, 6]])
    d_opt, d_seen = mod._fields(blocked, looked, pos, goal)
    assert float(d_opt[0, 2, 3]) == pytest.approx(3.0) and float(d_seen[0, 1, 2]) == pytest.approx(1 + np.sqrt(2))
    assert not np.isfinite(float(d_seen[0, 2, 3]))  # the cost from the agent runs through seen cells only
    # optimistic: the straight row, into (2, 3) from (2, 2): 2 + 1 + 3
    kind, f, u, cost = mod.choose(blocked, looked, pos, goal, d_opt, d_seen, d_opt)
    assert int(kind[0]) == 2 and f[0].tolist() == [2, 2] and u[0].tolist() == [2, 3] and float(cost[0]) == pytest.approx(6.0)
    # (2, 3) predicted 3 times dearer: the way through (1, 3) or (3, 3), 2 + sqrt(2) + (2 + sqrt(2))
    d_hat = d_opt.at[0, 2, 3].multiply(3.0)
    kind, f, u, cost = mod.choose(blocked, looked, pos, goal, d_opt, d_seen, d_hat)
    assert int(kind[0]) == 2 and tuple(u[0].tolist()) in {(1, 3), (3, 3)}
    assert float(cost[0]) == pytest.approx(4 + 2 * np.sqrt(2), abs=1e-5)
    # a wall at column 3 but for (4, 3): the only way in is the seen corner's diagonal or (4, 3) itself
    blocked[0, :4, 3] = True
    d_opt, d_seen = mod._fields(blocked, looked | blocked, pos, goal)
    kind, f, u, cost = mod.choose(blocked, looked | blocked, pos, goal, d_opt, d_seen, d_opt)
    assert int(kind[0]) == 2 and u[0].tolist() == [4, 3]
    assert float(cost[0]) == pytest.approx(float(d_opt[0, 2, 0]), abs=1e-4)  # = the optimistic cost to go
    # everything seen: the goal itself, through seen cells
    looked[:] = True
    d_opt, d_seen = mod._fields(blocked, looked, pos, goal)
    kind, _, _, cost = mod.choose(blocked, looked, pos, goal, d_opt, d_seen, d_opt)
    assert int(kind[0]) == 1 and float(cost[0]) == pytest.approx(float(d_opt[0, 2, 0]), abs=1e-4)


def test_wpn_view_cost_to_go_targets_by_hand():
    """log(D_true / D_opt) on unseen cells, capped; weight 1 on the frontier, far_weight beyond."""
    import jax.numpy as jnp
    import numpy as np

    mod = _load("wpn_view_cost_to_go")
    blocked = np.zeros((1, 1, 5), bool)
    looked = np.array([[[True, True, False, False, False]]])
    d_opt = jnp.asarray([[[4.0, 3.0, 2.0, 1.0, 0.0]]])
    d_true = jnp.asarray([[[8.0, 7.0, 6.0, jnp.inf, 0.0]]])
    y, w = mod.targets(blocked, looked, d_opt, d_true, 0.25)
    np.testing.assert_allclose(np.asarray(y[0, 0]), [0, 0, np.log(3.0), np.log(mod.RATIO_CAP), 0], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(w[0, 0]), [0, 0, 1.0, 0.25, 0])  # the goal (D_opt 0) is not a target


def test_wpn_view_cost_to_go_oracle_walks_optimal_paths_and_quick_run(capsys):
    """With the true cost to go beyond the seen cells (the oracle mode) the frontier planner
    walks (nearly) optimal paths, judged against A* on the true maps; the experiment runs end
    to end on a few maps."""
    import jax
    import numpy as np

    from pbjax import eval as ev
    from pbjax.moves import path_cost

    mod = _load("wpn_view_cost_to_go")
    problems, _, _ = ev.generate_families(["house"], jax.random.key(7), 6, shape=(64, 64))
    opt = _load("wpn_view_unseen_cost").optimal_costs(problems)
    for mode, most in (("oracle", 0.01), ("optimistic", None)):
        r = mod.make_planner(problems, mode, 1).plan(jax.random.key(0), problems)
        n = np.asarray(r.path_len)
        path = np.asarray(r.path)
        assert np.all(np.asarray(r.extras["stop"]) == 1)
        assert np.all(path[np.arange(6), n - 1] == np.asarray(problems.goal))
        dev = np.array([path_cost(path[i], n[i]) / opt[i] - 1 for i in range(6)])
        assert np.all(dev > -1e-6)
        if most is not None:
            assert dev.mean() <= most
    assert mod.main(["--families", "block", "--train-n", "2", "--n", "2", "--steps", "2", "--channels", "4",
                     "--moves", "4", "--dagger", "1"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("views:") and any(line.startswith("network: trained") for line in lines)
    assert lines[-5].startswith("dagger 1: ") and "held-out frontier loss" in lines[-5]
    assert "shipped" in lines[-4]
    assert [line.split("frontier, ")[1].split(" moves")[0] for line in lines[-3:]] == [f"{m}, 4" for m in mod.MODES]
    assert all("success 100.0 %" in line for line in lines[-4:])
    for bad in (["--modes", "greedy"], ["--moves", "0"], ["--dagger", "-1"]):
        with pytest.raises(SystemExit):
            mod.main(bad)
