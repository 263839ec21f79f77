"""A*: best-first search with the octile heuristic, batched in JAX, 2D and 3D.

A true A* (Hart, Nilsson & Raphael 1968) under the movement model of DESIGN.md §3: open and
closed sets, decrease-key on a shorter path to an open cell, no reopening (the heuristic is
consistent), stop when the goal is taken off the open set. ``visited`` is exactly the closed set
and ``expansions`` its size (the goal counts when it is popped), so the search-space metric
measures what A* really did.

Heuristic: octile distance (2D, 8-connected), 3D octile (``sqrt 3`` corner diagonals, then
``sqrt 2`` edge diagonals, then straight moves; 3D, 26- and 18-connected), Manhattan distance
for 4- and 6-connected moves. With ``unit_cost`` (every move costs 1) it is the number of moves
instead: Chebyshev distance (8- and 26-connected), ``max(max|d|, ceil(sum|d| / 2))``
(18-connected), Manhattan (4, 6). Each is the exact cost on an empty grid, so it is admissible
and consistent.

Two kernels run this same search, chosen by the platform: on the CPU a compiled C++ kernel
behind JAX's FFI (``pbjax/planners/_csrc/astar_ffi.cc``, built by ``pip install``: a
binary-heap A* per problem, looping over the batch inside one custom call), on accelerators
the JAX kernel described below. Where the CPU is JAX's only backend the compiled kernel is
used directly; where accelerators are present the choice is made per lowering platform
(``jax.lax.platform_dependent``, which traces both). Both pop in the same order and do the
same float32 arithmetic, so on the same problems they return the same paths, closed sets and
expansion counts. If the compiled extension is missing (it failed to build) the JAX kernel
runs on the CPU too, with a warning once. ``impl="jax"`` or ``impl="compiled"`` forces one.

The JAX kernel's priority structure: an exact two-level ("square-root") priority queue. The
cells of the map (padded with a blocked ring) are cut into ``nb`` blocks of ``bs ~ sqrt(cells)``
consecutive flat indices; every block keeps the key of its best open cell. A pop takes the best block (a
reduction over ``nb``) and the best cell in it (a reduction over ``bs``), then recomputes that
block's key; a push lowers its block's key with a scatter-min. So each expansion does
``O(sqrt(cells) + K)`` work in a handful of vector operations and never scans the map.

Tie-breaking (deterministic, both kernels): lowest ``f = g + h``, then lowest ``h`` (deepest
cell first), then lowest flat cell index (row-major order). In the JAX kernel ``f`` is float32;
``h`` is compared through its exact integer rank among the heuristic values of the map's offsets (equal floats, equal rank), so the
``(h, index)`` tie-break is one packed int32 key and each block / row minimum takes two
reductions. ``h`` and its rank come from one small table indexed by ``|cell - goal|``.

Batching: the search state of every problem lives in flat batch arrays; ``lanes`` problems
are searched side by side, one expansion per lane per step (pop one cell, relax its K
neighbours, all lanes in one set of vector operations). A lane whose problem is finished takes
the next problem from a queue, so the batch costs about ``sum(expansions) / lanes`` steps
instead of ``max(expansions)`` (what a ``vmap`` of a per-problem ``while_loop`` would take, and
that would also select the whole search state of every problem on every step). Once the
queue is empty the unfinished lanes are compacted into 4x fewer lanes, repeatedly, so the
slowest problem's tail runs on narrow vectors. Finished lanes only ever drop their scatters;
results do not depend on ``lanes``. One compile per (shape, movement model, options, batch
size). The planner is a :class:`pbjax.planners.common.GridPlanner` around the kernel
``_astar_jit``, which picks the compiled kernel or the JAX one per platform.

Trace (``trace=True``, off by default): ``extras["trace"]: int32[B, *S]``, the expansion step
(0, 1, ...) at which each cell was taken off the open set, -1 for cells never expanded; so
``trace >= 0`` is ``visited`` and its maximum is ``expansions - 1``. Both kernels record it (the
compiled one through a second FFI target, ``pbjax_astar_trace``). Without it the planner runs
the same compiled function as a planner made before the option existed.

Costs: ``g`` is accumulated in float32 (relative error ~1e-7 per step). The path itself is a
shortest path up to that rounding; sum its step lengths in float64 (``pbjax.moves.path_cost``)
for an exact cost. ``extras["cost"]`` is that float32 ``g`` of the goal (the JAX kernel's value
can differ from the compiled one's in the last bit: it stores closed cells as ``-1 - g``).
"""

from __future__ import annotations

import functools
import importlib
import math
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pbjax.grid.legal import outgoing_move_bits
from pbjax.moves import MOVINGAI, MovementModel
from pbjax import _ffi
from pbjax.planners.common import GridPlanner, KernelOutput, make_grid_planner
from pbjax.planners.registry import register
from pbjax.planners.trace import trace_option

__all__ = ["astar", "heuristic"]

_INF = float("inf")


def heuristic(delta: jax.Array, movement: MovementModel = MOVINGAI) -> jax.Array:
    """Exact empty-grid cost of an offset ``delta`` (``[..., nd]``, any sign) as float32.

    Octile in 2D (8-connected), 3D octile (26- and 18-connected), Manhattan for 4 / 6; with
    ``movement.unit_cost`` the fewest moves (Chebyshev for 8 / 26, ``max(max|d|, ceil(sum|d| / 2))``
    for 18).
    """
    d = jnp.abs(delta).astype(jnp.float32)
    connectivity = movement.connectivity_for(d.shape[-1])
    if connectivity in (4, 6):
        return jnp.sum(d, axis=-1)
    if movement.unit_cost:
        hi = jnp.max(d, axis=-1)
        return hi if connectivity in (8, 26) else jnp.maximum(hi, jnp.ceil(jnp.sum(d, axis=-1) / 2))
    if d.shape[-1] == 2:
        lo, hi = jnp.min(d, -1), jnp.max(d, -1)
        return (hi - lo) + jnp.float32(math.sqrt(2)) * lo
    s = jnp.sort(d, axis=-1)
    d1, d2, d3 = s[..., 0], s[..., 1], s[..., 2]
    return jnp.float32(math.sqrt(3)) * d1 + jnp.float32(math.sqrt(2)) * (d2 - d1) + (d3 - d2)


_BIGQ = np.iinfo(np.int32).max


def _lexmin(f: jax.Array, q: jax.Array, pos_bits):
    """Index, f and q of the lexicographically smallest ``(f, q, index)`` along the last axis.

    ``f: float32[..., n]``, ``q: int32[..., n]`` (a rank, ``>= 0``). Two reductions: the min of
    ``f``, then the min of ``q * 2**pos_bits + index`` over the entries that hold it (one
    integer key, so ties need no further pass); needs ``q < 2**(31 - pos_bits)``. With
    ``pos_bits=None`` (maps too large for that) the second reduction is an argmin instead.
    """
    n = f.shape[-1]
    fm = jnp.min(f, -1)
    if pos_bits is None:
        qq = jnp.where(f == fm[..., None], q, _BIGQ)
        idx = jnp.argmin(qq, -1).astype(jnp.int32)  # the first (lowest index) of the minima
        return idx, fm, jnp.take_along_axis(qq, idx[..., None], -1)[..., 0]
    packed = (q << pos_bits) | jnp.arange(n, dtype=jnp.int32)
    m = jnp.min(jnp.where(f == fm[..., None], packed, _BIGQ), -1)
    return m & ((1 << pos_bits) - 1), fm, m >> pos_bits


class _Layout:
    """Static geometry of one padded map: strides, blocks, move offsets (host-side numbers)."""

    def __init__(self, shape, movement: MovementModel):
        self.shape = tuple(int(s) for s in shape)
        self.nd = len(self.shape)
        self.movement = movement.resolve(self.nd)
        self.corner_cutting = self.movement.corner_cutting
        self.pshape = tuple(s + 2 for s in self.shape)
        self.cells = int(np.prod(self.pshape))
        self.bs = int(math.ceil(math.sqrt(self.cells)))
        self.nb = int(math.ceil(self.cells / self.bs))
        self.size = self.nb * self.bs
        self.strides = np.asarray([int(np.prod(self.pshape[i + 1 :])) for i in range(self.nd)], np.int32)
        self.mv = self.movement.moves(self.nd)
        self.cost = self.movement.costs(self.nd).astype(np.float32)
        self.off = (self.mv @ self.strides).astype(np.int32)
        # bits of the position in a packed (h-rank, position) tie-break key; None: no packing
        self.pos_bits = max(int(math.ceil(math.log2(max(self.bs, self.nb, 2)))), 1)
        if int(math.ceil(math.log2(self.cells))) + self.pos_bits > 31:
            self.pos_bits = None

    def coords(self, flat):
        """Padded flat index -> cell coordinates of the unpadded map, ``[..., nd]``."""
        out = []
        for st in self.strides:
            out.append(flat // st)
            flat = flat % st
        return jnp.stack(out, -1) - 1

    def flat(self, cell):
        return jnp.sum((cell + 1) * self.strides, -1)


class _Search(NamedTuple):
    """The search state of a whole batch (flat arrays over ``B * size`` cells) and its lanes.

    g: ``float32[B*size]`` path cost; ``-1 - g`` once the cell is closed, inf when unseen.
    key: ``float32[B*size]`` open key ``f = g + h``; inf when the cell is not open.
    parent: ``int8[B*size]`` index of the move that reached the cell.
    p: ``int32[L]`` problem each lane works on (``B`` = idle lane).
    bf: ``float32[L, nb]`` f of the best open cell of every block of the lane's problem (inf
      when the block has no open cell).
    bq: ``int32[L, nb]`` h-rank of that cell (meaningless where ``bf`` is inf).
    nxt: next problem of the queue to hand to a lane.
    order: ``int32[B*size]`` expansion step of every closed cell (-1 elsewhere), or None when
      no trace is recorded.
    cnt: ``int32[L]`` expansions so far of each lane's problem, or None (no trace).
    """

    g: jax.Array
    key: jax.Array
    parent: jax.Array
    p: jax.Array
    bf: jax.Array
    bq: jax.Array
    nxt: jax.Array
    order: Optional[jax.Array] = None
    cnt: Optional[jax.Array] = None


def _start_blocks(lay: _Layout, c, p):
    """Block keys of lanes that just took problem ``p`` (all inf when its start/goal is blocked)."""
    ok = c["valid"][p] & (p < c["B"])
    sb = c["s"][p] // lay.bs
    hot = (jnp.arange(lay.nb)[None, :] == sb[:, None]) & ok[:, None]
    return jnp.where(hot, c["hs"][p][:, None], _INF), jnp.where(hot, c["qs"][p][:, None], _BIGQ)


def _lane_step(lay: _Layout, c, st: _Search) -> _Search:
    """One A* expansion on every lane; lanes that finish take the next queued problem."""
    size, bs, K = lay.size, lay.bs, len(lay.off)
    B = c["B"]
    p = st.p
    active = p < B
    ps = jnp.minimum(p, B - 1)
    base = ps * size
    drop = B * size  # out-of-range flat index: the scatter entry is dropped

    # pop: best block, then best open cell of that block
    pb = lay.pos_bits
    b, fmin, _ = _lexmin(st.bf, st.bq, pb)
    empty = fmin == _INF
    row_k = jax.vmap(lambda o: lax.dynamic_slice(st.key, (o,), (bs,)))(base + b * bs)
    gl = c["gl"][ps][:, None]
    row_q = jax.vmap(lambda o: lax.dynamic_slice(c["q"], (o,), (bs,)))(base + b * bs)
    j, _, _ = _lexmin(row_k, row_q, pb)
    u = b * bs + j
    expand = active & ~empty
    at_goal = expand & (u == c["gl"][ps])
    relax = expand & ~at_goal
    rest = jnp.where(jnp.arange(bs)[None, :] == j[:, None], _INF, row_k)  # the row without u
    _, nbf, nbq = _lexmin(rest, row_q, pb)
    lane1 = jnp.arange(p.shape[0])
    bi = jnp.where(expand, b, lay.nb)  # out of range: dropped
    bf = st.bf.at[lane1, bi].set(nbf, mode="drop")
    bq = st.bq.at[lane1, bi].set(nbq, mode="drop")

    # relax the K neighbours of u
    v = u[:, None] + jnp.asarray(lay.off)[None, :]
    gg = st.g[base[:, None] + jnp.concatenate([u[:, None], v], 1)]
    gu, gv = gg[:, 0], gg[:, 1:]
    legal = ((c["bits"][base + u][:, None] >> jnp.arange(K, dtype=jnp.int32)[None, :]) & 1) == 1
    ng = gu[:, None] + jnp.asarray(lay.cost)[None, :]
    imp = relax[:, None] & legal & (ng < gv)  # closed cells hold negative g: never improved
    tv = _offset_index(lay, v, gl)
    hv, qv = c["htab"][tv], c["qtab"][tv]
    fv = jnp.where(imp, ng + hv, _INF)
    bv = v // bs
    lane = jnp.arange(p.shape[0])[:, None]
    bf_new = bf.at[lane, bv].min(fv)
    fb = bf_new[lane, bv]
    # blocks whose f dropped forget their old h-rank (only the touched blocks: no dense pass)
    bq = bq.at[lane, jnp.where(fb < bf[lane, bv], bv, lay.nb)].set(_BIGQ, mode="drop")
    bq = bq.at[lane, bv].min(jnp.where(imp & (fv == fb), qv, _BIGQ))
    bf = bf_new

    # lanes that finished take the next problems of the queue
    finish = active & (empty | at_goal)
    newp = jnp.where(finish, st.nxt + jnp.cumsum(finish) - 1, p)
    newp = jnp.minimum(newp, B)
    loaded = finish & (newp < B)
    nps = jnp.minimum(newp, B - 1)
    load = loaded & c["valid"][nps]
    sb = jnp.where(load, c["s"][nps] // bs, lay.nb)  # the new problem's start block
    bf = jnp.where(finish[:, None], _INF, bf).at[lane1, sb].set(c["hs"][nps], mode="drop")
    bq = jnp.where(finish[:, None], _BIGQ, bq).at[lane1, sb].set(c["qs"][nps], mode="drop")
    s_new = nps * size + c["s"][nps]

    # one scatter per array: close u, open / lower the improved v, open the new start
    gi = jnp.concatenate(
        [jnp.where(expand, base + u, drop)[:, None], jnp.where(imp, base[:, None] + v, drop), jnp.where(load, s_new, drop)[:, None]], 1
    )
    gval = jnp.concatenate([(-1.0 - gu)[:, None], ng, jnp.zeros_like(gu)[:, None]], 1)
    kval = jnp.concatenate([jnp.full_like(gu, _INF)[:, None], fv, c["hs"][nps][:, None]], 1)
    g = st.g.at[gi].set(gval, mode="drop")
    key = st.key.at[gi].set(kval, mode="drop")
    parent = st.parent.at[gi[:, 1:-1]].set(jnp.broadcast_to(jnp.arange(K, dtype=jnp.int8), imp.shape), mode="drop")
    order, cnt = st.order, st.cnt
    if order is not None:  # the trace: the expansion step of u, counted per problem
        order = order.at[gi[:, 0]].set(cnt, mode="drop")
        cnt = jnp.where(finish, 0, cnt + expand.astype(jnp.int32))
    return _Search(g, key, parent, newp, bf, bq, st.nxt + jnp.sum(finish).astype(jnp.int32), order, cnt)


def _heuristic_np(d: np.ndarray, movement: MovementModel) -> np.ndarray:
    """:func:`heuristic` on the host: ``d`` is ``float32[..., nd]`` of absolute offsets.

    The same float32 operations in the same order (numpy rounds every operation to float32,
    as XLA does), so the values are bit-identical to :func:`heuristic` and to the compiled
    kernel's.
    """
    d = np.abs(np.asarray(d, np.float32))
    connectivity = movement.connectivity_for(d.shape[-1])
    if connectivity in (4, 6):
        return np.sum(d, axis=-1, dtype=np.float32)
    if movement.unit_cost:
        hi = np.max(d, axis=-1)
        if connectivity in (8, 26):
            return hi
        return np.maximum(hi, np.ceil(np.sum(d, axis=-1, dtype=np.float32) / np.float32(2)))
    if d.shape[-1] == 2:
        lo, hi = np.min(d, -1), np.max(d, -1)
        return (hi - lo) + np.float32(math.sqrt(2)) * lo
    s = np.sort(d, axis=-1)
    d1, d2, d3 = s[..., 0], s[..., 1], s[..., 2]
    return np.float32(math.sqrt(3)) * d1 + np.float32(math.sqrt(2)) * (d2 - d1) + (d3 - d2)


def _heuristic_tables(lay: _Layout):
    """Heuristic of every absolute offset within the padded map, and its rank among them.

    ``htab: float32[cells]`` and ``qtab: int32[cells]`` are indexed by the offset ``|cell - goal|``
    flattened with the padded strides. ``qtab[a] < qtab[b]`` exactly when ``htab[a] < htab[b]``,
    and ``qtab[a] == qtab[b]`` exactly when the float32 values are equal, so the h tie-break is
    done on small integers. The tables are small (one map's worth), so looking ``h`` up for
    any cell of any problem hits cache instead of a per-problem array. Computed on the host
    while tracing (constants of the compiled kernel).
    """
    grid = np.stack(np.unravel_index(np.arange(lay.cells), lay.pshape), -1).astype(np.float32)
    htab = _heuristic_np(grid, lay.movement).astype(np.float32)
    qtab = np.searchsorted(np.sort(htab), htab, side="left").astype(np.int32)
    return jnp.asarray(htab), jnp.asarray(qtab)


def _offset_index(lay: _Layout, flat, goal_flat):
    """Table index of ``|cell - goal|`` for padded flat indices ``flat`` and ``goal_flat``
    (broadcastable int32 arrays); the tail cells past ``cells`` are clipped into range."""
    t = jnp.zeros(jnp.broadcast_shapes(flat.shape, goal_flat.shape), jnp.int32)
    for st, n in zip(lay.strides, lay.pshape):
        d = jnp.minimum(jnp.abs(flat // st - goal_flat // st), n - 1)
        t = t + d * int(st)
        flat, goal_flat = flat % st, goal_flat % st
    return t


def _lane_widths(batch: int, lanes: int) -> list:
    """Lane counts of the successive phases: ``lanes``, then /4 each phase, down to 2.

    (Never 1: with a single lane XLA turns the row read into a plain dynamic slice and then
    copies the whole key array on every step to keep the following scatter in place.)
    """
    w = [max(2, min(batch, lanes))]
    while w[-1] > 2:
        w.append(max(2, w[-1] // 4))
    return w


def _search(lay: _Layout, occupancy, start, goal, lanes: int, trace: bool = False):
    """Runs A* on every problem of the batch; returns the final flat g and parent arrays
    (and, with ``trace``, the ``int32[B, size]`` expansion step of every cell, -1 if never).

    Problems are handed to ``lanes`` lanes from a queue; a lane that finishes takes the next
    problem, so the work is ``sum(expansions) / lanes`` steps instead of ``max(expansions)``.
    When the queue is empty the unfinished lanes are compacted into 4x fewer lanes, and so
    on down to one, so the slowest problem's tail costs little.
    """
    B = occupancy.shape[0]
    free = jnp.pad(~occupancy, [(0, 0)] + [(1, 1)] * lay.nd, constant_values=False)
    bits = outgoing_move_bits(free, lay.mv, lay.corner_cutting, axis=1, dtype=jnp.int32).reshape(B, -1)
    bits = jnp.pad(bits, ((0, 0), (0, lay.size - lay.cells))).reshape(-1)
    htab, qtab = _heuristic_tables(lay)
    s, gl = jax.vmap(lay.flat)(start), jax.vmap(lay.flat)(goal)
    ff = free.reshape(B, -1)
    rows = jnp.arange(B)
    valid = ff[rows, s] & ff[rows, gl]
    ts = _offset_index(lay, s, gl)
    # per-problem h-ranks, so a popped block's row of ranks is one contiguous slice
    q = qtab[_offset_index(lay, jnp.arange(lay.size, dtype=jnp.int32)[None, :], gl[:, None])].reshape(-1)
    c = dict(q=q, B=B, bits=bits, htab=htab, qtab=qtab, s=s, gl=gl, hs=htab[ts], qs=qtab[ts], valid=valid)
    key = jnp.full((B * lay.size,), _INF, jnp.float32)
    g = jnp.full((B * lay.size,), _INF, jnp.float32)
    parent = jnp.zeros((B * lay.size,), jnp.int8)

    widths = _lane_widths(B, lanes)
    L = widths[0]
    p0 = jnp.arange(L, dtype=jnp.int32)
    ok0 = valid[jnp.minimum(p0, B - 1)] & (p0 < B)
    g = g.at[jnp.where(ok0, p0 * lay.size + s[p0], B * lay.size)].set(0.0, mode="drop")
    key = key.at[jnp.where(ok0, p0 * lay.size + s[p0], B * lay.size)].set(c["hs"][p0], mode="drop")
    bf, bq = _start_blocks(lay, c, p0)
    st = _Search(g, key, parent, p0, bf, bq, jnp.int32(L))
    if trace:
        st = st._replace(order=jnp.full((B * lay.size,), -1, jnp.int32), cnt=jnp.zeros((L,), jnp.int32))
    step = functools.partial(_lane_step, lay, c)
    cap = B * (lay.cells + 1)
    for i, w in enumerate(widths):
        nxt_w = widths[i + 1] if i + 1 < len(widths) else 0

        def cond(carry, nxt_w=nxt_w):
            it, s_ = carry
            n_active = jnp.sum(s_.p < B)
            return (it < cap) & ((s_.nxt < B) | (n_active > nxt_w)) & (n_active > 0)

        _, st = lax.while_loop(cond, lambda carry: (carry[0] + 1, step(carry[1])), (jnp.int32(0), st))
        if nxt_w:
            keep = jnp.argsort(st.p >= B, stable=True)[:nxt_w]  # active lanes first
            st = st._replace(p=st.p[keep], bf=st.bf[keep], bq=st.bq[keep])
            if trace:
                st = st._replace(cnt=st.cnt[keep])
    if trace:
        return st.g.reshape(B, lay.size), st.parent.reshape(B, lay.size), st.order.reshape(B, lay.size)
    return st.g.reshape(B, lay.size), st.parent.reshape(B, lay.size)


def _trace_step(lay: _Layout, max_len: int, parent, start, carry):
    """One step back along the parent pointers of one problem; a no-op once it stops."""
    cur, n, rev, going = carry
    rev = rev.at[jnp.where(going, n, max_len)].set(cur, mode="drop")
    at_start = cur == start
    prev = cur - jnp.asarray(lay.off)[parent[cur].astype(jnp.int32)]
    cur = jnp.where(going & ~at_start, prev, cur)
    return cur, n + going.astype(jnp.int32), rev, going & ~at_start & (n + 1 < max_len)


def _astar_jax(occupancy, start, goal, *, movement: MovementModel, max_len: int, lanes: int, trace: bool = False) -> KernelOutput:
    """The JAX kernel (traced inside :func:`_astar_jit`): ``occupancy: bool[B, *S]``,
    ``start, goal: int32[B, nd]``.

    Extras: ``cost`` (float32 g of the goal, inf when unreachable) and ``truncated``; with
    ``trace`` also ``trace`` (the expansion step of every cell, module docstring).
    """
    lay = _Layout(occupancy.shape[1:], movement)
    if trace:
        g, parent, order = _search(lay, occupancy, start, goal, lanes, trace=True)
    else:
        g, parent = _search(lay, occupancy, start, goal, lanes)
    closed = g < 0
    rows = jnp.arange(occupancy.shape[0])
    found = closed[rows, jax.vmap(lay.flat)(goal)]
    st = dict(parent=parent, found=found, n=jnp.sum(closed, 1).astype(jnp.int32))

    # path by parent pointers, goal -> start (reversed), then flipped
    s_flat, g_flat = jax.vmap(lay.flat)(start), jax.vmap(lay.flat)(goal)
    b = occupancy.shape[0]
    carry = (g_flat, jnp.zeros((b,), jnp.int32), jnp.zeros((b, max_len), jnp.int32), st["found"])
    tstep = jax.vmap(functools.partial(_trace_step, lay, max_len))
    carry = lax.while_loop(lambda c: jnp.any(c[3]), lambda c: tstep(st["parent"], s_flat, c), carry)
    cur, n, rev, _ = carry
    complete = st["found"] & (cur == s_flat)  # False when the path did not fit in max_len
    n = jnp.where(complete, n, 0)
    idx = jnp.arange(max_len, dtype=jnp.int32)
    src = jnp.clip(n[:, None] - 1 - idx[None, :], 0, max_len - 1)
    cells = jnp.take_along_axis(rev, src, axis=1)
    cells = jnp.where((n > 0)[:, None], cells, s_flat[:, None])
    path = lay.coords(cells).astype(jnp.float32)
    visited = closed[:, : lay.cells].reshape((-1,) + lay.pshape)
    visited = visited[(slice(None),) + (slice(1, -1),) * lay.nd]
    cost = jnp.where(complete, -1.0 - g[rows, g_flat], jnp.inf)
    extras = {"cost": cost, "truncated": st["found"] & ~complete}
    if trace:
        order = order[:, : lay.cells].reshape((-1,) + lay.pshape)
        extras["trace"] = order[(slice(None),) + (slice(1, -1),) * lay.nd]
    return KernelOutput(path, n, visited, st["n"], extras)


# ---------------------------------------------------------------------------------------------
# the compiled kernel (CPU)

_FFI_TARGET = "pbjax_astar"
_FFI_TRACE_TARGET = "pbjax_astar_trace"  # the same search, plus the expansion step of every cell
IMPLS = ("auto", "compiled", "jax")


@functools.lru_cache(maxsize=None)
def compiled_available() -> bool:
    """Whether the compiled CPU kernel is built and registered with JAX (registers it once).

    When it is not (the extension ``pbjax.planners._astar_ffi`` failed to build or import, or
    this JAX has no ``jax.ffi``), warns once and returns False: A* then runs the JAX kernel.
    """
    return _ffi.load.__wrapped__("pbjax.planners._astar_ffi", "pbjax.planners.astar", "A* runs its JAX kernel on the CPU (slower)",
                                 what="A* kernel")


# Whether the CPU is JAX's only backend (then nothing can be lowered for another platform and
# the JAX kernel need not be traced at all); a module name so tests can pretend otherwise.
_cpu_only = _ffi.cpu_only


def _astar_compiled(occupancy, start, goal, *, movement: MovementModel, max_len: int, threads: int, heuristic: bool = True,
                    trace: bool = False) -> KernelOutput:
    """The compiled kernel: one FFI custom call for the whole batch (CPU only); with
    ``heuristic=False`` it is Dijkstra's search from the start (h = 0), stopping when the goal is
    settled. With ``trace`` it calls the trace target, which adds ``extras["trace"]``."""
    nd = start.shape[-1]
    lead = start.shape[:-1]
    out = (
        jax.ShapeDtypeStruct(lead + (max_len, nd), jnp.float32),  # path
        jax.ShapeDtypeStruct(lead, jnp.int32),  # path_len
        jax.ShapeDtypeStruct(occupancy.shape, jnp.bool_),  # visited
        jax.ShapeDtypeStruct(lead, jnp.int32),  # expansions
        jax.ShapeDtypeStruct(lead, jnp.float32),  # cost
        jax.ShapeDtypeStruct(lead, jnp.bool_),  # truncated
    )
    if trace:
        if not trace_target_available():
            raise RuntimeError("astar: trace=True needs the compiled kernel's trace target, which this build lacks; "
                               "rebuild pbjax (pip install -e .) or pass impl='jax'")
        out = out + (jax.ShapeDtypeStruct(occupancy.shape, jnp.int32),)  # the expansion step of every cell
    call = jax.ffi.ffi_call(_FFI_TRACE_TARGET if trace else _FFI_TARGET, out, vmap_method="broadcast_all")
    res = call(
        occupancy.astype(jnp.bool_),
        start.astype(jnp.int32),
        goal.astype(jnp.int32),
        connectivity=int(movement.connectivity_for(nd)),
        corner_cutting=bool(movement.corner_cutting),
        unit_cost=bool(movement.unit_cost),
        threads=int(threads),
        heuristic=bool(heuristic),
    )
    path, n, visited, expansions, cost, truncated = res[:6]
    extras = {"cost": cost, "truncated": truncated}
    if trace:
        extras["trace"] = res[6]
    return KernelOutput(path, n, visited, expansions, extras)


@functools.lru_cache(maxsize=None)
def trace_target_available() -> bool:
    """Whether the compiled extension registers the trace target (an extension built from an
    older source does not)."""
    if not compiled_available():
        return False
    ext = importlib.import_module("pbjax.planners._astar_ffi")
    return _FFI_TRACE_TARGET in ext.registrations()


@functools.partial(jax.jit, static_argnames=("movement", "max_len", "lanes", "impl", "threads", "trace"))
def _astar_jit(
    occupancy,
    start,
    goal,
    *,
    movement: MovementModel,
    max_len: int,
    lanes: int = 256,
    impl: str = "auto",
    threads: int = 1,
    trace: bool = False,
) -> KernelOutput:
    """Batched A*: ``occupancy: bool[B, *S]``, ``start, goal: int32[B, nd]``; the compiled
    kernel where the computation is lowered for the CPU, the JAX kernel elsewhere (``impl``
    ``"auto"``), or the one ``impl`` names.

    Extras: ``cost`` (float32 g of the goal, inf when unreachable) and ``truncated``; with
    ``trace`` also ``trace``.
    """
    tr = {"trace": True} if trace else {}
    run_jax = functools.partial(_astar_jax, movement=movement, max_len=max_len, lanes=lanes, **tr)
    if impl == "jax" or (impl == "auto" and not compiled_available()):
        return run_jax(occupancy, start, goal)
    if impl == "compiled" and not compiled_available():
        raise RuntimeError("astar: impl='compiled' but the compiled kernel is not available (see the warning)")
    run_compiled = functools.partial(_astar_compiled, movement=movement, max_len=max_len, threads=threads, **tr)
    if impl == "compiled" or _cpu_only():
        return run_compiled(occupancy, start, goal)
    return lax.platform_dependent(occupancy, start, goal, cpu=run_compiled, default=run_jax)


@register("astar", family="graph", backend="jax", dims=(2, 3))
def astar(
    movement: MovementModel | None = None,
    max_path_len: int | None = None,
    lanes: int = 256,
    impl: str = "auto",
    threads: int = 1,
    trace: bool = False,
) -> GridPlanner:
    """A* with the octile heuristic, batched: a compiled kernel on the CPU, JAX elsewhere.

    Args:
      movement: the movement model (None = MovingAI); ``make`` also takes its fields one by one.
      max_path_len: path buffer length ``L`` (default :func:`pbjax.grid.field.default_max_len`);
        a path that does not fit is reported as empty with ``extras["truncated"]`` set.
      lanes: how many problems the JAX kernel searches side by side (a speed knob; results do
        not depend on it).
      impl: ``"auto"`` (the compiled kernel on the CPU, the JAX kernel on accelerators),
        ``"compiled"`` (CPU only) or ``"jax"``.
      threads: CPU threads the compiled kernel splits the batch over (results do not depend
        on it).
      trace: also return ``extras["trace"]``, the expansion step of every cell (-1 = never
        expanded). Off (the default), the planner compiles exactly as without the option.

    The planner's ``plan`` returns ``visited`` = closed set, ``expansions`` = its size, and
    extras ``cost`` (float32 g of the goal, inf when unreachable) and ``truncated``.
    """
    if isinstance(lanes, bool) or not isinstance(lanes, (int, np.integer)) or int(lanes) < 1:
        raise ValueError(f"lanes: must be an integer >= 1, got {lanes!r}")
    if impl not in IMPLS:
        raise ValueError(f"impl: must be one of {IMPLS}, got {impl!r}")
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or int(threads) < 1:
        raise ValueError(f"threads: must be an integer >= 1, got {threads!r}")
    options = {"lanes": int(lanes), "impl": impl, "threads": int(threads), **trace_option(trace)}
    return make_grid_planner("astar", _astar_jit, movement, max_path_len, options=options)
