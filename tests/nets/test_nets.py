"""VIN and GPPN: the shift convolution against lax.conv, shapes, receptive field = K iterations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from pbjax.moves import MovementModel
from pbjax.nets import GPPN, VIN, grid_inputs


def rngs(seed=0):
    return nnx.Rngs(params=jax.random.key(seed, impl="rbg"))  # rbg: fast-compiling initialisers


@nnx.jit
def forward(model, occ, goal):  # one compile per model instead of one per eager op
    return model(occ, goal)


def _np_corr(x, w):
    """Plain numpy SAME cross-correlation: x [H, W], w [F, F, C] -> [H, W, C]."""
    f = w.shape[0]
    p = f // 2
    xp = np.pad(x, p)
    out = np.zeros(x.shape + (w.shape[2],))
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            out[i, j] = np.einsum("ab,abc->c", xp[i : i + f, j : j + f], w)
    return out


@pytest.mark.parametrize("kernel", [3, 5])
def test_vin_recurrence_matches_numpy_value_iteration(kernel):
    m = VIN(k=4, h_channels=5, q_channels=3, kernel=kernel, w_init=0.5, init="random", rngs=rngs(2))
    occ = jnp.asarray(np.random.default_rng(0).random((1, 7, 8)) < 0.3)
    goal = jnp.asarray([[3, 4]])
    q, v = nnx.jit(lambda m, o, g: m.values(o, g))(m, occ, goal)
    p = kernel // 2  # the map runs inside a ring of blocked cells p wide
    occ_p = jnp.pad(occ, ((0, 0), (p, p), (p, p)), constant_values=True)
    r = m.reward_scale * np.asarray(m.r(m.h(grid_inputs(occ_p, goal + p))))[0, ..., 0].astype(np.float64)
    w_r, w_v = np.asarray(m.w_r[...], np.float64), np.asarray(m.w_v[...], np.float64)
    qr = _np_corr(r, w_r)
    vv = qr.max(-1)
    for _ in range(3):
        vv = (qr + _np_corr(vv, w_v)).max(-1)
    qq = (qr + _np_corr(vv, w_v))[p:-p, p:-p]
    np.testing.assert_allclose(np.asarray(q[0]), qq, rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(np.asarray(v[0]), qq.max(-1), rtol=1e-3, atol=1e-3)


@pytest.mark.parametrize("conn,kernel", [(8, 3), (4, 5)])
def test_vin_shift_init_reads_each_moves_neighbour(conn, kernel):
    from pbjax.moves import moves

    m = VIN(k=3, h_channels=4, q_channels=conn + 2, kernel=kernel, movement=MovementModel(conn), rngs=rngs(0))
    w_v, c = np.asarray(m.w_v[...]), kernel // 2
    for a, (dy, dx) in enumerate(moves(2, conn)):  # channel a = v at the neighbour of move a, exactly
        want = np.zeros((kernel, kernel))
        want[c + dy, c + dx] = 1.0
        np.testing.assert_array_equal(w_v[..., a], want)
    stay = np.zeros((kernel, kernel))
    stay[c, c] = 1.0
    np.testing.assert_array_equal(w_v[..., conn], stay)
    assert np.abs(w_v[..., conn + 1]).max() < 0.05  # spare channel: small noise only
    pol = np.asarray(m.policy.kernel[...])  # [q_channels, moves]: policy of move a ~ q_a
    assert (np.argmax(pol[:conn], 1) == np.arange(conn)).all() and np.abs(pol[:conn] - np.eye(conn)).max() < 0.5
    with pytest.raises(ValueError, match="q_channels >= 9"):
        VIN(q_channels=8, rngs=rngs(0))
    with pytest.raises(ValueError, match="init:"):
        VIN(init="zeros", rngs=rngs(0))


def test_vin_bellman_init_starts_walls_at_wall_cost_and_q_at_the_entered_cells_reward():
    from pbjax.moves import moves
    from pbjax.nets.vin import INITS, VINConfig

    with pytest.raises(ValueError, match="'model.vin_init'.*" + ", ".join(map(repr, INITS))):  # the config checks the network's list
        VINConfig(vin_init="zeros")
    m = VIN(k=2, h_channels=4, kernel=3, w_init=0.0, wall_cost=7.0, rngs=rngs(3))
    m.r.kernel[...] = m.r.kernel[...].at[0, 0, 1:].set(0.0)  # keep only the reward's initial structure
    occ = jnp.asarray(np.random.default_rng(1).random((1, 6, 7)) < 0.4)
    goal = jnp.asarray([[2, 3]])
    r = m.reward_scale * np.asarray(m.r(m.h(grid_inputs(occ, goal))))[0, ..., 0]
    np.testing.assert_allclose(r, np.where(np.asarray(occ[0]), -7.0, 0.0), atol=1e-5)
    w_r = np.asarray(m.w_r[...])
    for a, (dy, dx) in enumerate(moves(2, 8)):  # q channel a adds r at the cell move a enters
        want = np.zeros((3, 3))
        want[1 + dy, 1 + dx] = 1.0
        np.testing.assert_array_equal(w_r[..., a], want)
    assert not np.any(w_r[..., 8:])
    with pytest.raises(ValueError, match="wall_cost"):
        VIN(wall_cost=-1.0, rngs=rngs(0))


def _hand_set_vin(k):
    """A VIN whose weights are the Bellman update of the movement model, written by hand:
    r = -1 on free cells, -M on blocked ones, 0 at the goal; q_a reads v at the neighbour of
    move a and pays cost(a) * r there (plus eps * r of the two cells a diagonal move passes,
    so corner cuts pay about eps * M); a "stay" channel keeps v at the goal only."""
    import math

    from pbjax.moves import moves

    big, eps = 1e4, 1e-3
    m = VIN(k=k, h_channels=2, reward_scale=1.0, rngs=rngs(0))
    hk, hb = np.zeros(m.h.kernel[...].shape, np.float32), np.zeros(m.h.bias[...].shape, np.float32)
    hk[1, 1, 0, 0], hk[1, 1, 1, 0], hb[0] = big - 1, 1.0, -big  # channel 0 = r
    m.h.kernel[...], m.h.bias[...] = hk, hb
    m.r.kernel[...] = np.eye(2, 1, dtype=np.float32)
    wr, wv = np.zeros(m.w_r[...].shape, np.float32), np.zeros(m.w_v[...].shape, np.float32)
    for a, (dy, dx) in enumerate(moves(2, 8)):
        wr[1 + dy, 1 + dx, a], wv[1 + dy, 1 + dx, a] = math.hypot(dy, dx), 1.0
        if dy and dx:
            wr[1 + dy, 1, a] += eps
            wr[1, 1 + dx, a] += eps
    wr[1, 1, 8:], wv[1, 1, 8:] = big, 1.0
    m.w_r[...], m.w_v[...] = wr, wv
    m.policy.kernel[...] = np.eye(10, 8, dtype=np.float32)
    m.policy.bias[...] = np.zeros(8, np.float32)
    return m


def test_hand_set_vin_plans_like_dijkstra():
    """The architecture can express exact planning: hand-set weights pick an optimal move
    (by the exact cost-to-go labels, an independent Dijkstra) at nearly every cell. The rest
    are near-ties: moving into the goal costs 0 here instead of 1 or sqrt(2). With a
    zero-padded q conv this scored 0.22 (the map's outside looked like the goal)."""
    from pbjax.grid import legal_moves
    from pbjax.train.data import generate_dataset
    from pbjax.train.fit import loss_and_metrics

    # 4 maps of each family at 24x24: the generator compiles tests/planners/test_sprm_jax.py shares
    ds = generate_dataset(jax.random.key(5), families=("uniform", "block", "house"), n_maps=4, shape=(24, 24), fields=("labels",))
    occ, goal = jnp.asarray(ds["occupancy"]), jnp.asarray(ds["goal"])
    logits = forward(_hand_set_vin(k=60), occ, goal)
    t = loss_and_metrics(logits, jnp.asarray(ds["labels"]), legal_moves(occ))
    assert float(t["correct"] / t["count"]) > 0.97
    short = forward(_hand_set_vin(k=8), occ, goal)  # k too small for the far cells
    t = loss_and_metrics(short, jnp.asarray(ds["labels"]), legal_moves(occ))
    assert float(t["correct"] / t["count"]) < 0.9


def test_grid_inputs():
    occ = jnp.zeros((1, 3, 4), bool).at[0, 1, 1].set(True)
    x = np.asarray(grid_inputs(occ, jnp.asarray([[2, 3]])))
    assert x.shape == (1, 3, 4, 2) and x[0, 1, 1, 0] == 0 and x[0, 0, 0, 0] == 1
    assert x[0, :, :, 1].sum() == 1 and x[0, 2, 3, 1] == 1


@pytest.mark.parametrize("conn", [4, 8])
def test_output_shapes(conn):
    occ = jnp.zeros((2, 10, 12), bool)
    g = jnp.asarray([[1, 1], [5, 7]])
    mm = MovementModel(conn)
    for m in (VIN(k=3, h_channels=6, movement=mm, rngs=rngs()), GPPN(k=2, hidden=6, kernel=3, movement=mm, rngs=rngs())):
        out = forward(m, occ, g)
        assert out.shape == (2, 10, 12, conn) and out.dtype == jnp.float32
        assert np.isfinite(np.asarray(out)).all()


def _reach(model, radius_ok, radius_far):
    """Logits at cell (0, 0) must ignore a goal beyond the receptive field, and see one inside."""
    occ = jnp.zeros((1, 40, 40), bool)
    at = lambda r: np.asarray(forward(model, occ, jnp.asarray([[r, r]])))[0, 0, 0]  # noqa: E731
    np.testing.assert_array_equal(at(radius_far), at(radius_far + 3))
    assert not np.allclose(at(radius_ok), at(radius_far), atol=0, rtol=0)


def test_vin_receptive_field_is_k_iterations():
    k = 5  # h (3x3), the q conv of r (3x3), k q-convs of v (3x3): goal influence reaches k + 2 cells
    _reach(VIN(k=k, h_channels=4, w_init=1.0, init="random", rngs=rngs(1)), k + 2, k + 3)  # w_init 1: no underflow


def test_gppn_receptive_field_is_k_iterations():
    k, f = 3, 5  # hid, h0/c0 (3x3) + k convs of radius f // 2
    _reach(GPPN(k=k, hidden=4, kernel=f, rngs=rngs(1)), 2 + k * (f // 2), 3 + k * (f // 2))
    # a 3x3 policy head reads the neighbours' final state: one cell further
    _reach(GPPN(k=k, hidden=4, kernel=f, policy_kernel=3, rngs=rngs(1)), 3 + k * (f // 2), 4 + k * (f // 2))


def test_gppn_mask_blocked_carries_nothing_through_a_wall():
    """Column 1 is blocked in rows 0..7. A goal at (0, 4) or (0, 5) is 4 or 5 cells from (0, 0)
    through that wall, and over 14 moves around it. The input convs (hid, h0) reach 2 cells and
    k=3 steps of F=3 three more, so (0, 0) sees either goal through the wall, unless blocked
    cells hold no state."""
    occ = np.zeros((1, 12, 12), bool)
    occ[0, :8, 1] = True
    at = lambda m, o, g: np.asarray(forward(m, jnp.asarray(o), jnp.asarray([g])))[0, 0, 0]  # noqa: E731
    for mask in (False, True):
        m = GPPN(k=3, hidden=4, kernel=3, mask_blocked=mask, rngs=rngs(1))
        assert np.array_equal(at(m, occ, [0, 4]), at(m, occ, [0, 5])) == mask, f"mask_blocked={mask}"
        # with no wall, both goals are within reach either way
        assert not np.array_equal(at(m, np.zeros_like(occ), [0, 4]), at(m, np.zeros_like(occ), [0, 5])), f"mask_blocked={mask}"


def test_gppn_legal_reads_reads_no_diagonal_past_a_cut_corner():
    """(0, 0) is walled in by (0, 1) and (1, 0): its only neighbour, (1, 1), is one it cannot
    move to without cutting a corner. Goals at (6, 6) and (7, 7) are out of reach of the input
    convs (2 cells) but within k=7 steps of F=3; the 1x1 head reads (0, 0)'s own state. So its
    logits differ between the two goals unless the diagonal read is dropped. With (1, 0)
    opened, (0, 0) reaches the map through it, and they differ either way."""
    occ = np.zeros((1, 10, 10), bool)
    occ[0, 0, 1] = occ[0, 1, 0] = True
    at = lambda m, o, g: np.asarray(forward(m, jnp.asarray(o), jnp.asarray([g])))[0, 0, 0]  # noqa: E731
    opened = occ.copy()
    opened[0, 1, 0] = False
    for legal in (False, True):
        m = GPPN(k=7, hidden=4, kernel=3, mask_blocked=True, legal_reads=legal, rngs=rngs(2))
        assert np.array_equal(at(m, occ, [6, 6]), at(m, occ, [7, 7])) == legal, f"legal_reads={legal}"
        assert not np.array_equal(at(m, opened, [6, 6]), at(m, opened, [7, 7])), f"legal_reads={legal}"
    with pytest.raises(ValueError, match="legal_reads: needs kernel 3 and mask_blocked"):
        GPPN(kernel=3, legal_reads=True, rngs=nnx.Rngs(0))


def test_bad_options():
    with pytest.raises(ValueError, match="k:"):
        VIN(k=0, rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="kernel:"):
        GPPN(kernel=4, rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="inputs:"):
        GPPN(inputs=0, rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="policy_kernel:"):
        GPPN(policy_kernel=2, rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="value_head: replaces the policy head, so policy_kernel must be 1, got 3"):
        GPPN(value_head=True, policy_kernel=3, rngs=nnx.Rngs(0))
    with pytest.raises(ValueError, match="connectivity"):
        VIN(movement=MovementModel(6), rngs=nnx.Rngs(0))


def test_gppn_forget_gate_bias_starts_at_forget_bias():
    for fb in (1.0, 0.0):
        b = np.asarray(GPPN(k=1, hidden=4, kernel=3, forget_bias=fb, rngs=rngs(0)).b_gates[...])
        gates = np.split(b, 4)  # i, f, o, u, as the numpy LSTM below splits them
        np.testing.assert_array_equal(np.stack(gates), [[0] * 4, [fb] * 4, [0] * 4, [0] * 4])


MOVES8 = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]  # pbjax.moves order (row, col)


@pytest.mark.parametrize("inputs,policy_kernel,goal_every_step,value_head,mask,legal,unit",
                         [(1, 1, False, False, False, False, False), (3, 1, False, False, False, False, False),
                          (1, 3, False, False, False, False, False), (2, 3, True, False, False, False, False),
                          (2, 1, True, True, False, False, False), (2, 1, True, True, True, False, False),
                          (2, 1, True, True, True, True, False), (2, 1, True, True, True, False, True)])
def test_gppn_recurrence_matches_numpy_lstm(inputs, policy_kernel, goal_every_step, value_head, mask, legal, unit):
    m = GPPN(k=3, hidden=4, kernel=3, inputs=inputs, policy_kernel=policy_kernel, goal_every_step=goal_every_step,
             value_head=value_head, mask_blocked=mask, legal_reads=legal, movement=MovementModel(unit_cost=unit), rngs=rngs(4))
    if value_head:
        m.cost_scale[...] = jnp.asarray(0.7)  # not 1, so the reference must apply it
    occ = jnp.asarray(np.random.default_rng(1).random((1, 6, 7)) < 0.3)
    goal = jnp.asarray([[2, 5]])
    got = np.asarray(forward(m, occ, goal))[0]
    x = grid_inputs(occ, goal)
    hid = m.hid(x)
    h, c = np.asarray(m.h0(hid))[0].astype(np.float64), np.asarray(m.c0(hid))[0].astype(np.float64)
    free = np.asarray(x)[0, ..., : 2 if goal_every_step else 1]  # [free, goal] / [free] beside h
    keep = (~np.asarray(occ[0]))[..., None] if mask else np.ones(h.shape[:2] + (1,))  # mask: blocked cells hold 0
    h, c = h * keep, c * keep
    w = np.asarray(m.w_conv[...], np.float64)  # [inputs, C_in, F, F]
    assert w.shape[1] == 4 + free.shape[-1]
    w_x, w_h, b = (np.asarray(a[...], np.float64) for a in (m.w_x, m.w_h, m.b_gates))
    sig = lambda z: 1 / (1 + np.exp(-z))  # noqa: E731
    def corr_same(z, w_hwio):  # SAME cross-correlation with zeros off the map, z: [H, W, C]
        r = w_hwio.shape[0] // 2
        zp = np.pad(z, ((r, r), (r, r), (0, 0)))
        return np.stack([[np.einsum("abc,abco->o", zp[i : i + 2 * r + 1, j : j + 2 * r + 1], w_hwio)
                          for j in range(z.shape[1])] for i in range(z.shape[0])])

    if value_head:
        wv, bv = np.asarray(m.value.kernel[...], np.float64)[:, 0], float(m.value.bias[...][0])

        def head(h, c):  # logit of move a at s: -(0.7 |a| + d(s + a)), d a linear read of [h, c]; |a| = 1 with unit
            d = np.concatenate([h, c], -1) @ wv + bv
            out = np.zeros(d.shape + (8,))
            for i in range(d.shape[0]):
                for j in range(d.shape[1]):
                    for a, (dy, dx) in enumerate(MOVES8):
                        y, x_ = i + dy, j + dx
                        inside = 0 <= y < d.shape[0] and 0 <= x_ < d.shape[1]
                        out[i, j, a] = -(0.7 * (1.0 if unit else np.hypot(dy, dx)) + (d[y, x_] if inside else 0.0))
            return out
    else:
        wp = np.asarray(m.policy.kernel[...], np.float64)  # Linear [C, K] or Conv [P, P, C, K]
        wp = wp.reshape((1, 1) + wp.shape) if wp.ndim == 2 else wp
        assert wp.shape[0] == policy_kernel

        def head(h, c):
            return corr_same(h, wp) + np.asarray(m.policy.bias[...], np.float64)
    want = []  # the policy read from h after each step
    for _ in range(3):
        inp = corr_same(np.concatenate([h, free], -1), w.transpose(2, 3, 1, 0)) + np.asarray(m.b_conv[...], np.float64)
        if legal:  # no corner cutting: drop the diagonal neighbours' h where a cell beside the diagonal is blocked
            o = np.asarray(occ[0])
            for i in range(o.shape[0]):
                for j in range(o.shape[1]):
                    for dy, dx in [(-1, -1), (-1, 1), (1, -1), (1, 1)]:
                        y, x_ = i + dy, j + dx
                        if 0 <= y < o.shape[0] and 0 <= x_ < o.shape[1] and (o[y, j] or o[i, x_]):
                            inp[i, j] -= w[:, :4, 1 + dy, 1 + dx] @ h[y, x_]
        g = inp @ w_x.T + h @ w_h.T + b
        gi, gf, go, gu = np.split(g, 4, -1)
        c = (sig(gf) * c + sig(gi) * np.tanh(gu)) * keep
        h = sig(go) * np.tanh(c)
        want.append(head(h, c))
    np.testing.assert_allclose(got, want[-1], rtol=1e-4, atol=1e-5)
    # the intermediate policies of deep supervision
    steps = nnx.jit(lambda m, o, g: m(o, g, steps=(1, 3, 2)))(m, occ, goal)
    assert steps.shape == (3, 1, 6, 7, 8)
    np.testing.assert_allclose(np.asarray(steps)[:, 0], np.stack([want[0], want[2], want[1]]), rtol=1e-4, atol=1e-5)
    for bad in [(), (0,), (4,)]:
        with pytest.raises(ValueError, match="steps: expected step numbers in 1..3"):
            m(occ, goal, steps=bad)


@pytest.mark.parametrize("make", [lambda gs: VIN(k=3, h_channels=6, goal_step=gs, rngs=rngs(5)),
                                  lambda gs: GPPN(k=3, hidden=4, kernel=3, policy_kernel=3, goal_step=gs, rngs=rngs(5)),
                                  lambda gs: GPPN(k=3, hidden=4, kernel=3, value_head=True, goal_step=gs, rngs=rngs(5))])
def test_goal_step_raises_exactly_the_moves_into_the_goal(make):
    # goal (0, 3) on the top edge, (2, 0) on the left one: the moves into it come from its 5
    # in-map neighbours, each by the move pointing at the goal; off-map neighbours get nothing.
    # A value head sets the goal's cost to go to -1e6, so those logits are 1e6 - beta |a|
    # (beta starts at 1); the other heads set them to 1e6.
    occ = jnp.zeros((2, 5, 6), bool).at[0, 1, 3].set(True)  # a blocked neighbour is raised too: legality masks it later
    goal = jnp.asarray([[0, 3], [2, 0]])
    plain, ruled = make(False), make(True)
    value_head = getattr(ruled, "value_head", False)
    base = np.asarray(forward(plain, occ, goal))
    got = np.asarray(forward(ruled, occ, goal))
    want = base.copy()
    for b, (gy, gx) in enumerate(np.asarray(goal)):
        for a, (dy, dx) in enumerate(MOVES8):
            y, x = gy - dy, gx - dx  # the cell whose move a enters the goal
            if 0 <= y < 5 and 0 <= x < 6:
                want[b, y, x, a] = 1e6 - (np.hypot(dy, dx) if value_head else 0.0)
    assert (got != base).sum() == 10  # 5 neighbours of each goal
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    if isinstance(ruled, GPPN):  # the deep-supervision outputs follow the same rule
        steps = np.asarray(nnx.jit(lambda m, o, g: m(o, g, steps=(1, 3)))(ruled, occ, goal))
        np.testing.assert_allclose(steps[1], want, rtol=1e-5, atol=1e-5)
        assert (steps[0] > 1e5).sum() == 10
