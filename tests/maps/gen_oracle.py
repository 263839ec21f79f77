"""Independent connectivity oracle for the generator tests: scipy on the explicit move graph."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from pbjax.moves import moves, sweep_offsets


def _sl(d: int, s: int, n: int) -> slice:
    """Cells ``x + s`` for every ``x`` whose move by ``d`` stays inside ``[0, n)``."""
    return slice(max(0, -d) + s, n - max(0, d) + s)


def move_graph_labels(occ: np.ndarray, connectivity: int | None = None, corner_cutting: bool = False) -> np.ndarray:
    """Component label of every cell under the legal-move graph (-1 for blocked cells).

    Edges are built move by move from DESIGN.md §3: source and target free and, without
    corner cutting, every cell of the move's sub-box free. Components by
    ``scipy.sparse.csgraph.connected_components``.
    """
    occ = np.asarray(occ, bool)
    shape, nd = occ.shape, occ.ndim
    free = ~occ
    idx = np.arange(occ.size).reshape(shape)
    rows, cols = [], []
    for d in moves(nd, connectivity):
        src = tuple(_sl(int(di), 0, n) for di, n in zip(d, shape))
        dst = tuple(_sl(int(di), int(di), n) for di, n in zip(d, shape))
        legal = free[src] & free[dst]
        if not corner_cutting:
            for s in sweep_offsets(d):
                legal &= free[tuple(_sl(int(di), int(si), n) for di, si, n in zip(d, s, shape))]
        rows.append(idx[src][legal])
        cols.append(idx[dst][legal])
    r, c = np.concatenate(rows), np.concatenate(cols)
    g = coo_matrix((np.ones(r.size, np.int8), (r, c)), shape=(occ.size, occ.size))
    _, labels = connected_components(g, directed=False)
    labels = labels.reshape(shape)
    return np.where(free, labels, -1)
