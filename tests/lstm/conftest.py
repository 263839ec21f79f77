"""Shared small fixtures of the LSTM-planner tests."""

import jax
import numpy as np
import pytest


@pytest.fixture(scope="module")
def small_problems():
    """Six 16x16 problems: two of each generated family."""
    from pbjax import maps

    batches = [maps.generate(f, jax.random.fold_in(jax.random.key(7), i), 2, shape=(16, 16)) for i, f in enumerate(("uniform", "block", "house"))]
    return maps.stack_problems(batches)


def legal_path_oracle(occ: np.ndarray, start, goal, path: np.ndarray, n: int) -> tuple[bool, str]:
    """Straightforward re-check of a grid path: starts at ``start``, every step is one of the 8
    moves into a free in-bounds cell, and a diagonal step has both orthogonal neighbours free
    (no corner cutting). Returns ``(ok, why)``; reaching the goal is not required."""
    h, w = occ.shape
    p = [tuple(int(v) for v in path[i]) for i in range(n)]
    if n < 1 or p[0] != tuple(int(v) for v in start):
        return False, f"does not start at {tuple(start)}: {p[:1]}"
    for i, (r, c) in enumerate(p):
        if not (0 <= r < h and 0 <= c < w) or occ[r, c]:
            return False, f"waypoint {i} {(r, c)} is off the map or blocked"
    for i in range(n - 1):
        (r0, c0), (r1, c1) = p[i], p[i + 1]
        dr, dc = r1 - r0, c1 - c0
        if max(abs(dr), abs(dc)) != 1:
            return False, f"step {i} {p[i]}->{p[i + 1]} is not one move"
        if dr and dc and (occ[r0 + dr, c0] or occ[r0, c0 + dc]):
            return False, f"step {i} {p[i]}->{p[i + 1]} cuts a corner"
    return True, ""
