"""Independent oracles for the grid-planner tests: explicit legal-move graphs for scipy, and
small random maps (own numpy generator, so these tests do not lean on pbjax.maps).

The legality rule is re-implemented here from DESIGN.md §3 (not taken from pbjax): a move
``c -> c + m`` (entries of ``m`` in -1..1, at most ``max_nonzero`` non-zero) is legal when
every cell of the box spanned by ``c`` and ``c + m`` is free, or with corner cutting when both
end cells are free.
"""

import itertools

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

MAX_NONZERO = {4: 1, 8: 2, 6: 1, 18: 2, 26: 3}


def legal_moves(nd, connectivity):
    return [m for m in itertools.product((-1, 0, 1), repeat=nd) if 0 < sum(map(abs, m)) <= MAX_NONZERO[connectivity]]


def move_graph(occ, connectivity, corner_cutting=False, unit_cost=False):
    """``csr_matrix`` of every legal move on ``occ`` (``bool[*S]``, True = blocked)."""
    occ = np.asarray(occ, bool)
    shape = occ.shape
    nd = occ.ndim
    free = np.pad(~occ, 1, constant_values=False)
    idx = np.arange(occ.size).reshape(shape)
    rows, cols, w = [], [], []
    core = tuple(slice(1, 1 + n) for n in shape)
    for m in legal_moves(nd, connectivity):
        ok = free[core].copy()
        box = [(0, a) if a else (0,) for a in m]
        cells = [c for c in itertools.product(*box) if any(c)]
        if corner_cutting:
            cells = [tuple(m)]
        for c in cells:
            ok &= free[tuple(slice(1 + o, 1 + o + n) for o, n in zip(c, shape))]
        src = np.nonzero(ok)
        dst = tuple(s + o for s, o in zip(src, m))
        rows.append(idx[src])
        cols.append(idx[dst])
        w.append(np.full(len(src[0]), 1.0 if unit_cost else float(np.sqrt(np.sum(np.square(m))))))
    rows, cols, w = map(np.concatenate, (rows, cols, w))
    return csr_matrix((w, (rows, cols)), shape=(occ.size, occ.size))


def scipy_field(occ, source, connectivity, corner_cutting=False, unit_cost=False):
    """float64 shortest-path costs from ``source`` on ``occ``; inf for blocked / unreachable."""
    occ = np.asarray(occ, bool)
    g = move_graph(occ, connectivity, corner_cutting, unit_cost)
    s = int(np.ravel_multi_index(tuple(source), occ.shape))
    d = dijkstra(g, indices=s).reshape(occ.shape)
    d[occ] = np.inf
    return d


def random_maps(seed, n, shape, kind="mixed"):
    """``bool[n, *shape]`` maps (True = blocked): uniform noise, boxes, or walls with doors, plus
    one free source cell per map (returned as ``int32[n, nd]``)."""
    rng = np.random.default_rng(seed)
    nd = len(shape)
    maps = np.zeros((n,) + tuple(shape), bool)
    kinds = ["uniform", "block", "rooms"]
    for i in range(n):
        k = kinds[i % 3] if kind == "mixed" else kind
        m = maps[i]
        if k == "uniform":
            m |= rng.random(shape) < rng.uniform(0.1, 0.35)
        elif k == "block":
            for _ in range(rng.integers(2, 8)):
                lo = [rng.integers(0, s) for s in shape]
                hi = [min(s, l + rng.integers(1, max(2, s // 3))) for l, s in zip(lo, shape)]
                m[tuple(slice(a, b) for a, b in zip(lo, hi))] = True
        else:  # walls across one axis with a few one-cell doors
            for _ in range(rng.integers(1, 4)):
                ax = int(rng.integers(0, nd))
                pos = int(rng.integers(1, shape[ax] - 1))
                sl = [slice(None)] * nd
                sl[ax] = pos
                m[tuple(sl)] = True
                for _ in range(rng.integers(1, 4)):
                    door = [int(rng.integers(0, s)) for s in shape]
                    door[ax] = pos
                    m[tuple(door)] = False
    src = np.zeros((n, nd), np.int32)
    for i in range(n):
        free = np.argwhere(~maps[i])
        if len(free) == 0:
            maps[i].flat[0] = False
            free = np.zeros((1, nd), int)
        src[i] = free[rng.integers(0, len(free))]
    return maps, src
