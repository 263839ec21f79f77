"""The fast inference of the learned planners against the formulation they replaced.

References kept here, as they ran before: the per-problem ``vmap``-ed rollout loop, and the
networks' training forward pass (``model(occupancy, goal)``, unchanged, the formulation the
planner ran before ``infer``). The new code must give the same paths (bit for bit) and logits
equal up to float rounding, on hand-made policies and on the shipped weights.
"""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from pbjax import eval as ev
from pbjax.grid import legal_moves
from pbjax.moves import MovementModel
from pbjax.nets import GPPN, VIN, load_network
from pbjax.planners import learned


@partial(jax.jit, static_argnames=("max_steps", "movement"))
def rollout_reference(logits, legal, start, goal, *, max_steps, movement):
    """The rollout as it was: one ``while_loop`` per problem, ``vmap``-ed."""
    mv = jnp.asarray(movement.moves(2))
    act = jnp.argmax(jnp.where(legal, logits, jnp.finfo(jnp.float32).min), -1)
    has = jnp.any(legal, -1)

    def one(act, has, s, g):
        h, w = act.shape
        path0 = jnp.broadcast_to(s, (max_steps + 1, 2))
        vis0 = jnp.zeros((h, w), bool).at[s[0], s[1]].set(True)
        stop0 = jnp.where(jnp.all(s == g), learned.STOP_GOAL, 0)

        def body(c):
            t, pos, path, vis, stop = c
            a = act[pos[0], pos[1]]
            stuck = ~has[pos[0], pos[1]]
            nxt = pos + mv[a]
            loop = vis[nxt[0], nxt[1]]
            move = ~stuck & ~loop
            pos2 = jnp.where(move, nxt, pos)
            path = jnp.where(move, path.at[t + 1].set(nxt), path)
            vis = vis.at[pos2[0], pos2[1]].set(True)
            t2 = t + move.astype(t.dtype)
            stop = jnp.where(stuck, learned.STOP_STUCK, jnp.where(loop, learned.STOP_LOOP, jnp.where(
                jnp.all(pos2 == g), learned.STOP_GOAL, jnp.where(t2 >= max_steps, learned.STOP_CAP, 0))))
            return t2, pos2, path, vis, stop

        t, pos, path, vis, stop = jax.lax.while_loop(lambda c: c[4] == 0, body, (jnp.int32(0), s, path0, vis0, stop0))
        path = jnp.where((jnp.arange(max_steps + 1) < t + 1)[:, None], path, path[t])
        return path, t + 1, vis, t, stop

    return jax.vmap(one)(act, has, start, goal)


def _same_rollouts(logits, legal, start, goal, cap, movement):
    got = learned.rollout(logits, legal, start, goal, max_steps=cap, movement=movement)
    want = rollout_reference(logits, legal, start, goal, max_steps=cap, movement=movement)
    for name, a, b in zip(("path", "path_len", "visited", "steps", "stop"), got, want):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)
    return [np.asarray(a) for a in got]


@pytest.mark.parametrize("conn,cap", [(8, 40), (4, 7)])
def test_batched_rollout_matches_the_per_problem_loop_on_random_policies(conn, cap):
    # random maps and random logits: every stopping rule occurs (goal, loop, cap, walled-in
    # starts, start == goal), with rollouts of many different lengths in one batch
    rng = np.random.default_rng(conn)
    b, hh, ww = 400, 9, 11
    occ = rng.random((b, hh, ww)) < 0.25
    start = np.stack([rng.integers(0, hh, b), rng.integers(0, ww, b)], 1)
    goal = np.stack([rng.integers(0, hh, b), rng.integers(0, ww, b)], 1)
    goal[:20] = start[:20]
    occ[np.arange(b), start[:, 0], start[:, 1]] = False
    occ[20:40] = True  # walled-in starts (their own cell free, every neighbour blocked)
    occ[np.arange(20, 40), start[20:40, 0], start[20:40, 1]] = False
    mvm = MovementModel(conn)
    legal = legal_moves(jnp.asarray(occ), movement=mvm)
    logits = jnp.asarray(rng.normal(size=(b, hh, ww, conn)).astype(np.float32))
    _, n, _, _, stop = _same_rollouts(logits, legal, jnp.asarray(start), jnp.asarray(goal), cap, mvm)
    for s in (learned.STOP_GOAL, learned.STOP_LOOP, learned.STOP_STUCK):
        assert (stop == s).any(), s
    assert len(set(n.tolist())) > 3


def rngs(seed):
    return nnx.Rngs(params=jax.random.key(seed, impl="rbg"))


@pytest.mark.parametrize("make", [
    lambda: VIN(k=5, h_channels=5, q_channels=3, kernel=3, init="random", w_init=0.5, rngs=rngs(1)),
    lambda: VIN(k=6, h_channels=5, q_channels=10, kernel=5, goal_step=True, rngs=rngs(2)),
    lambda: VIN(k=60, h_channels=5, q_channels=10, kernel=3, rngs=rngs(2)),
    lambda: GPPN(k=4, hidden=5, kernel=3, rngs=rngs(3)),
    lambda: GPPN(k=4, hidden=5, kernel=5, inputs=3, policy_kernel=3, rngs=rngs(3)),
    lambda: GPPN(k=4, hidden=5, kernel=3, inputs=2, goal_every_step=True, value_head=True, mask_blocked=True, goal_step=True,
                 rngs=rngs(4)),
    lambda: GPPN(k=4, hidden=5, kernel=3, mask_blocked=True, legal_reads=True, movement=MovementModel(4), rngs=rngs(4)),
], ids=["vin", "vin-k5-goalstep", "vin-k60", "gppn", "gppn-f5-inputs3-conv-head", "gppn-shipped-options", "gppn-legal-reads"])
def test_infer_gives_the_training_forward_pass_logits(make):
    m = make()
    rng = np.random.default_rng(0)
    occ = jnp.asarray(rng.random((3, 9, 11)) < 0.3)
    goal = jnp.asarray([[2, 5], [0, 0], [8, 10]])
    want = np.asarray(nnx.jit(lambda m, o, g: m(o, g))(m, occ, goal))
    tol = 1e-5 * np.abs(want[np.abs(want) < 1e5]).max()
    got = np.asarray(nnx.jit(lambda m, o, g: m.infer(o, g))(m, occ, goal))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=tol)
    if isinstance(m, GPPN):  # chunks of 2 maps, the last one padded
        got = np.asarray(nnx.jit(lambda m, o, g: m.infer(o, g, chunk=2))(m, occ, goal))
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=tol)


def _shipped_against_reference(name, problems):
    model, net, _ = load_network(learned.shipped_weights(name))
    occ, goal = problems.occupancy, problems.goal
    gd, st = nnx.split(model)
    old = jax.jit(lambda st, o, g: nnx.merge(gd, st)(o, g))
    want = np.asarray(old(st, occ, goal))
    planner = learned.LearnedPlanner(name, model, net)
    logits, legal = planner.policy(problems)
    got = np.asarray(logits)
    big = np.abs(want) < 1e5  # moves into the goal are set to about 1e6 by rule
    np.testing.assert_allclose(got[big], want[big], rtol=1e-5, atol=1e-5 * np.abs(want[big]).max())
    np.testing.assert_array_equal(got[~big], want[~big])
    # the chosen move at every cell whose best legal move leads the next by more than rounding
    # (cells the goal's influence has not reached can tie to the last bit between moves)
    lm = np.asarray(legal)
    neg = np.finfo(np.float32).min
    top = np.sort(np.where(lm, want, -np.inf), -1)
    clear = (top[..., -1] - top[..., -2]) > 1e-4 * np.maximum(1.0, np.abs(top[..., -1]))
    assert clear[lm.any(-1)].mean() > 0.99
    np.testing.assert_array_equal(np.where(lm, got, neg).argmax(-1)[clear], np.where(lm, want, neg).argmax(-1)[clear])
    res = planner.plan(jax.random.key(0), problems)
    cap = planner.cap(problems.shape)
    path, n_, _, steps, stop = rollout_reference(jnp.asarray(want), legal, problems.start, problems.goal, max_steps=cap,
                                                 movement=planner.movement)
    np.testing.assert_array_equal(np.asarray(res.path), np.asarray(path, np.float32))
    np.testing.assert_array_equal(np.asarray(res.path_len), np.asarray(n_))
    np.testing.assert_array_equal(np.asarray(res.extras["stop"]), np.asarray(stop))


def _first_map():
    """The map the default check has always used, the first of
    ``generate_families(["uniform", "block", "house"], key(7), 1)``: generated alone (the
    uniform batch of the first split key), without compiling the block and house generators
    only to drop their maps."""
    from pbjax.maps import generate

    return generate("uniform", jax.random.split(jax.random.key(7), 3)[0], 1, shape=(64, 64))


@pytest.mark.parametrize("name", ["vin", "gppn"])
def test_shipped_planners_plan_as_before(name):
    _shipped_against_reference(name, _first_map())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["vin", "gppn"])
def test_shipped_planners_plan_as_before_on_more_maps(name):
    _shipped_against_reference(name, ev.generate_families(["uniform", "block", "house"], jax.random.key(7), 20, shape=(64, 64))[0])


def _compiled_gppn():
    from pbjax.nets import gppn

    if not gppn.compiled_available():
        pytest.skip("the compiled GPPN recurrence (pbjax.nets._gppn_ffi) is not built: reinstall with a C++17 compiler")


@pytest.mark.parametrize("kw", [
    dict(k=6, hidden=5, kernel=3),
    dict(k=5, hidden=3, kernel=5, policy_kernel=3),
    dict(k=40, hidden=4, kernel=3, goal_every_step=True, value_head=True, mask_blocked=True, goal_step=True),
    dict(k=3, hidden=17, kernel=3, mask_blocked=True, movement=MovementModel(4)),
], ids=["plain", "f5-conv-head", "shipped-options-k40", "17-hidden-4-connected"])
def test_compiled_gppn_recurrence_gives_the_training_forward_pass_logits(kw):
    """The compiled CPU recurrence against the training forward pass (an NCHW conv + LSTM in
    JAX), on maps whose width is and is not a whole number of the kernel's 16-cell tiles, one
    with walls that cover whole tiles (which the kernel skips under ``mask_blocked``), and the
    same logits bit for bit whatever the thread count."""
    _compiled_gppn()
    m = GPPN(**kw, rngs=rngs(5))
    rng = np.random.default_rng(1)
    for shape, goal in (((3, 9, 21), [[2, 5], [0, 0], [8, 20]]), ((2, 17, 32), [[16, 31], [5, 9]]), ((1, 1, 1), [[0, 0]]),
                        ((2, 20, 53), [[19, 52], [10, 3]])):
        occ = rng.random(shape) < 0.3
        if shape[2] == 53:  # walls: whole rows, a block over tiles 1-2 only (cells 16-47), one over part of tile 3
            occ[:, :4] = True
            occ[:, 6:14, 12:50] = True
            occ[1, 15:18, 49:] = True
        goal = np.asarray(goal)
        occ[np.arange(shape[0]), goal[:, 0], goal[:, 1]] = False
        occ, goal = jnp.asarray(occ), jnp.asarray(goal)
        want = np.asarray(nnx.jit(lambda m, o, g: m(o, g))(m, occ, goal))
        small = np.abs(want) < 1e5
        tol = 1e-5 * max(1.0, np.abs(want[small]).max())
        outs = [np.asarray(nnx.jit(lambda m, o, g, t=t: m.infer(o, g, impl="compiled", threads=t))(m, occ, goal)) for t in (1, 3)]
        np.testing.assert_allclose(outs[0], want, rtol=1e-4, atol=tol)
        np.testing.assert_array_equal(outs[0], outs[1])
        every_tile = np.asarray(nnx.jit(lambda m, o, g: m.infer(o, g, impl="compiled", threads=2, skip_blocked=False))(m, occ, goal))
        np.testing.assert_array_equal(outs[0], every_tile)  # skipping the all-blocked tiles changes nothing
        from pbjax.nets import gppn

        auto = np.asarray(nnx.jit(lambda m, o, g: m.infer(o, g))(m, occ, goal))  # the compiled kernel only where it is fast
        want_auto = outs[0] if gppn.compiled_is_fast() else np.asarray(nnx.jit(lambda m, o, g: m.infer(o, g, impl="jax"))(m, occ, goal))
        np.testing.assert_array_equal(auto, want_auto)


def test_gppn_infer_rejects_bad_impl_and_threads():
    m = GPPN(k=2, hidden=3, kernel=3, inputs=2, rngs=rngs(6))
    occ, goal = jnp.zeros((1, 4, 4), bool), jnp.zeros((1, 2), jnp.int32)
    with pytest.raises(ValueError, match="impl: must be one of"):
        m.infer(occ, goal, impl="fast")
    with pytest.raises(ValueError, match="inputs=1 only"):
        m.infer(occ, goal, impl="compiled")
    _compiled_gppn()
    with pytest.raises(ValueError, match="threads: must be >= 1"):
        GPPN(k=2, hidden=3, kernel=3, rngs=rngs(6)).infer(occ, goal, impl="compiled", threads=0)


def test_compiled_gppn_fast_copy_is_used_where_the_cpu_has_avx2_and_fma():
    """``compiled_is_fast`` (the kernel's own CPU check) against the CPU flags Linux reports."""
    _compiled_gppn()
    import platform
    from pathlib import Path

    from pbjax.nets import gppn

    info = Path("/proc/cpuinfo")
    if platform.machine() != "x86_64" or not info.is_file():
        assert not gppn.compiled_is_fast()
        return
    flags = next(line for line in info.read_text().splitlines() if line.startswith("flags")).split()
    assert gppn.compiled_is_fast() == ("avx2" in flags and "fma" in flags)
