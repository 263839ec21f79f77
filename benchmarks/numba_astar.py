"""A compiled sequential A* in numba: the CPU baseline of benchmarks/astar.py (benchmark only).

One thread, one problem after another, a binary heap with lazy deletion (a lowered key pushes
a new entry; the stale one is skipped when popped), the octile heuristic, and the movement
model of :class:`pbjax.moves.MovementModel` (4/8-connected 2D, 6/18/26-connected 3D, no corner
cutting unless asked, Euclidean or unit step costs; outside the map is blocked). Ties in ``f``
go to the lower ``h``, then the lower cell index. It does the job the planner does: for every
problem the path (``[L, nd]``, padded with the goal), its length, the closed set and the
expansion count. It shares no code with pbjax's kernels beyond the move list.

Needs the ``bench`` extra (``pip install -e '.[bench]'``).

    from benchmarks.numba_astar import NumbaAStar
    out = NumbaAStar(movement).plan(occupancy, start, goal, max_len)   # numpy in, numpy out
"""

from __future__ import annotations

import itertools
import math

import numpy as np

try:
    import numba
except ImportError as e:  # pragma: no cover - the bench extra is missing
    raise ImportError("benchmarks/numba_astar.py needs numba: pip install -e '.[bench]'") from e

from pbjax.moves import MOVINGAI, MovementModel

__all__ = ["NumbaAStar"]


@numba.njit(cache=False, inline="always")
def _before(fa, ha, ia, fb, hb, ib):
    if fa != fb:
        return fa < fb
    if ha != hb:
        return ha < hb
    return ia < ib


@numba.njit(cache=False, inline="always")
def _heuristic(ad, kind):
    """kind 0: Manhattan, 1: octile (2D/3D), 2: Chebyshev, 3: 18-connected fewest moves."""
    n = ad.shape[0]
    if kind == 0:
        return np.float32(ad.sum())
    if n == 2:
        lo = np.float32(min(ad[0], ad[1]))
        hi = np.float32(max(ad[0], ad[1]))
        if kind == 2:
            return hi
        return (hi - lo) + np.float32(math.sqrt(2.0)) * lo
    a, b, c = np.float32(ad[0]), np.float32(ad[1]), np.float32(ad[2])
    if a > b:
        a, b = b, a
    if b > c:
        b, c = c, b
    if a > b:
        a, b = b, a
    if kind == 2:
        return c
    if kind == 3:
        return max(c, np.float32(math.ceil((a + b + c) / 2.0)))
    return np.float32(math.sqrt(3.0)) * a + np.float32(math.sqrt(2.0)) * (b - a) + (c - b)


@numba.njit(cache=False)
def _plan_batch(occ, start, goal, pdims, pstride, nbr, off, mv, cost, need, kind, path, path_len, visited, expansions):
    B = occ.shape[0]
    nd = start.shape[1]
    cells = occ.shape[1]
    pcells = 1
    for a in range(nd):
        pcells *= pdims[a]
    L = path.shape[1]
    K = off.shape[0]
    state = np.zeros(pcells, np.uint8)  # 1 free, 2 seen, 4 closed
    g = np.zeros(pcells, np.float32)
    parent = np.zeros(pcells, np.int8)
    cap = 16
    hf = np.empty(cap, np.float32)
    hh = np.empty(cap, np.float32)
    hi = np.empty(cap, np.int32)
    trace = np.empty(min(L, cells), np.int32)
    cu = np.empty(nd, np.int64)
    ad = np.empty(nd, np.int64)
    dims = np.empty(nd, np.int64)
    for a in range(nd):
        dims[a] = pdims[a] - 2
    for b in range(B):
        state[:] = 0
        cu[:] = 0
        p = 0
        for a in range(nd):
            p += pstride[a]
        for i in range(cells):  # unpadded flat i at padded flat p, coordinates cu
            if not occ[b, i]:
                state[p] = 1
            a = nd - 1
            cu[a] += 1
            p += 1
            while a > 0 and cu[a] == dims[a]:  # carry into the next axis
                cu[a] = 0
                p += pstride[a - 1] - dims[a] * pstride[a]
                a -= 1
                cu[a] += 1
        visited[b, :] = False
        ok = True
        for a in range(nd):
            if start[b, a] < 0 or start[b, a] >= dims[a] or goal[b, a] < 0 or goal[b, a] >= dims[a]:
                ok = False
        sflat = 0
        gflat = 0
        for a in range(nd):
            sflat += (start[b, a] + 1) * pstride[a]
            gflat += (goal[b, a] + 1) * pstride[a]
        if ok:
            ok = state[sflat] == 1 and state[gflat] == 1
        n_exp = 0
        found = False
        if ok:
            for a in range(nd):
                ad[a] = abs(start[b, a] - goal[b, a])
            h0 = _heuristic(ad, kind)
            g[sflat] = 0.0
            state[sflat] |= 2
            size = 1
            hf[0] = h0
            hh[0] = h0
            hi[0] = sflat
            while size > 0:
                u = hi[0]
                # pop the root
                size -= 1
                lf, lh, li = hf[size], hh[size], hi[size]
                j = 0
                while True:
                    c = 2 * j + 1
                    if c >= size:
                        break
                    if c + 1 < size and _before(hf[c + 1], hh[c + 1], hi[c + 1], hf[c], hh[c], hi[c]):
                        c += 1
                    if not _before(hf[c], hh[c], hi[c], lf, lh, li):
                        break
                    hf[j], hh[j], hi[j] = hf[c], hh[c], hi[c]
                    j = c
                if size > 0:
                    hf[j], hh[j], hi[j] = lf, lh, li
                if state[u] & 4:
                    continue
                state[u] |= 4
                n_exp += 1
                r = u
                vi = 0
                for a in range(nd):
                    q = r // pstride[a]
                    r -= q * pstride[a]
                    cu[a] = q - 1
                    vi = vi * dims[a] + cu[a]
                visited[b, vi] = True
                if u == gflat:
                    found = True
                    break
                mask = 0
                for i in range(nbr.shape[0]):
                    if state[u + nbr[i]] & 1:
                        mask |= 1 << i
                gu = g[u]
                for k in range(K):
                    if (mask & need[k]) != need[k]:
                        continue
                    v = u + off[k]
                    sv = state[v]
                    if sv & 4:
                        continue
                    ng = gu + cost[k]
                    if (sv & 2) and not (ng < g[v]):
                        continue
                    g[v] = ng
                    parent[v] = k
                    state[v] = sv | 2
                    for a in range(nd):
                        ad[a] = abs(cu[a] + mv[k, a] - goal[b, a])
                    h = _heuristic(ad, kind)
                    f = ng + h
                    if size == cap:  # grow the heap
                        cap *= 2
                        nf = np.empty(cap, np.float32)
                        nh = np.empty(cap, np.float32)
                        ni = np.empty(cap, np.int32)
                        nf[:size] = hf[:size]
                        nh[:size] = hh[:size]
                        ni[:size] = hi[:size]
                        hf, hh, hi = nf, nh, ni
                    j = size
                    size += 1
                    while j > 0:
                        pj = (j - 1) >> 1
                        if not _before(f, h, v, hf[pj], hh[pj], hi[pj]):
                            break
                        hf[j], hh[j], hi[j] = hf[pj], hh[pj], hi[pj]
                        j = pj
                    hf[j], hh[j], hi[j] = f, h, v
        expansions[b] = n_exp
        n = 0
        complete = False
        if found:
            cur = gflat
            while n < trace.shape[0]:
                trace[n] = cur
                n += 1
                if cur == sflat:
                    complete = True
                    break
                cur -= off[parent[cur]]
        if complete:
            path_len[b] = n
            for i in range(n):
                r = trace[n - 1 - i]
                for a in range(nd):
                    q = r // pstride[a]
                    r -= q * pstride[a]
                    path[b, i, a] = q - 1
            for i in range(n, L):
                for a in range(nd):
                    path[b, i, a] = goal[b, a]
        else:
            path_len[b] = 0
            for i in range(L):
                for a in range(nd):
                    path[b, i, a] = start[b, a]


class NumbaAStar:
    """Sequential compiled A* over a batch under one movement model (see the module docstring)."""

    def __init__(self, movement: MovementModel = MOVINGAI):
        self.movement = movement

    def tables(self, shape):
        nd = len(shape)
        m = self.movement.resolve(nd)
        pdims = np.asarray([s + 2 for s in shape], np.int64)
        pstride = np.asarray([int(np.prod(pdims[a + 1 :])) for a in range(nd)], np.int64)
        hood = [d for d in itertools.product((-1, 0, 1), repeat=nd) if any(d)]
        nbr = np.asarray([np.dot(d, pstride) for d in hood], np.int64)
        mv = m.moves(nd).astype(np.int64)
        off = (mv @ pstride).astype(np.int64)
        cost = m.costs(nd).astype(np.float32)
        need = []
        for d in mv:
            if m.corner_cutting:
                cells = [tuple(d)]
            else:
                cells = [c for c in hood if all(ci == 0 or ci == di for ci, di in zip(c, d))]
            need.append(sum(1 << hood.index(tuple(c)) for c in cells))
        conn = m.connectivity
        if conn in (4, 6):
            kind = 0
        elif m.unit_cost:
            kind = 2 if conn in (8, 26) else 3
        else:
            kind = 1
        return pdims, pstride, nbr, off, mv, cost, np.asarray(need, np.int64), kind

    def plan(self, occupancy, start, goal, max_len: int):
        """``occupancy: bool[B, *S]``, ``start, goal: int[B, nd]`` (numpy) -> dict of numpy arrays
        ``path float32[B, L, nd]``, ``path_len``, ``visited bool[B, *S]``, ``expansions``."""
        occ = np.ascontiguousarray(occupancy, bool)
        b, shape = occ.shape[0], occ.shape[1:]
        nd = len(shape)
        path = np.empty((b, max_len, nd), np.float32)
        path_len = np.empty(b, np.int32)
        visited = np.empty((b, int(np.prod(shape))), bool)
        expansions = np.empty(b, np.int32)
        _plan_batch(
            occ.reshape(b, -1),
            np.asarray(start, np.int64),
            np.asarray(goal, np.int64),
            *self.tables(shape),
            path,
            path_len,
            visited,
            expansions,
        )
        return {"path": path, "path_len": path_len, "visited": visited.reshape(occ.shape), "expansions": expansions}
