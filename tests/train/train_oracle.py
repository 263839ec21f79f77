"""Plain numpy/heapq references for the training tests (independent of pbjax.train)."""

import heapq
import itertools

import numpy as np

from pbjax.moves import MovementModel, step_is_legal


def unit_moves(nd, connectivity):
    lim = {4: 1, 8: 2, 6: 1, 18: 2, 26: 3}[connectivity]
    return [d for d in itertools.product((-1, 0, 1), repeat=nd) if 0 < sum(map(abs, d)) <= lim]


def dijkstra(occ, goal, connectivity, corner_cutting=False, unit_cost=False):
    """float64 cost-to-go to ``goal`` on one map, by heapq Dijkstra over step_is_legal moves
    (each costing its Euclidean length, or 1 with ``unit_cost``)."""
    occ = np.asarray(occ, bool)
    dist = np.full(occ.shape, np.inf)
    goal = tuple(int(g) for g in goal)
    if occ[goal]:
        return dist
    dist[goal] = 0.0
    heap = [(0.0, goal)]
    mv = unit_moves(occ.ndim, connectivity)
    while heap:
        d, c = heapq.heappop(heap)
        if d > dist[c]:
            continue
        for m in mv:
            n = tuple(a + b for a, b in zip(c, m))
            if step_is_legal(occ, c, n, movement=MovementModel(connectivity, corner_cutting)):
                nd = d + (1.0 if unit_cost else float(np.sqrt(np.sum(np.square(m)))))
                if nd < dist[n] - 1e-12:
                    dist[n] = nd
                    heapq.heappush(heap, (nd, n))
    return dist


def optimal_moves(occ, dist, connectivity, corner_cutting=False, tol=1e-9, unit_cost=False):
    """bool[*S, K] optimal-move sets from an oracle distance field."""
    occ = np.asarray(occ, bool)
    mv = unit_moves(occ.ndim, connectivity)
    out = np.zeros(occ.shape + (len(mv),), bool)
    for c in np.ndindex(occ.shape):
        if not np.isfinite(dist[c]):
            continue
        for k, m in enumerate(mv):
            n = tuple(a + b for a, b in zip(c, m))
            if step_is_legal(occ, c, n, movement=MovementModel(connectivity, corner_cutting)):
                step = 1.0 if unit_cost else np.sqrt(np.sum(np.square(m)))
                out[c + (k,)] = abs(step + dist[n] - dist[c]) < tol
    return out


def random_maps(seed, n, shape, fill=0.25):
    """Random-fill maps with a free start and goal each (test data only)."""
    rng = np.random.default_rng(seed)
    occ = rng.random((n,) + tuple(shape)) < fill
    start = np.zeros((n, len(shape)), np.int32)
    goal = np.zeros((n, len(shape)), np.int32)
    for i in range(n):
        free = np.argwhere(~occ[i])
        a, b = rng.choice(len(free), 2, replace=False)
        start[i], goal[i] = free[a], free[b]
    return occ, start, goal
