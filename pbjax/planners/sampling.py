"""The paper's two sampling planners that OMPL has no class for: sPRM and RT.

Both run on the OMPL side path behind the same adapter as the OMPL planners
(:mod:`pbjax.planners.ompl`): same options (time limit, iteration budget, executor, seeds,
interpolation), same exact grid collision checks, same ``PlanResult``. Their random numbers
come from an ``ompl.util.RNG`` seeded with the problem's seed, so a seed fixes the result
exactly (both are single-threaded).

- ``sprm``: simplified PRM (Kavraki et al. 1996, as named by Karaman & Frazzoli 2011): draw
  ``n_samples`` valid uniform samples, connect every pair closer than a fixed ``radius`` whose
  segment is free, then take the shortest roadmap path from start to goal (Dijkstra).
- ``rt``: random tree: grow a tree from the start by picking a *uniformly random* tree
  vertex (RRT picks the nearest one) and stepping at most ``range`` towards a uniform sample
  (the goal with probability ``goal_bias``); a new vertex within ``range`` of the goal that
  sees it with a free segment connects to it.

Each "iteration" (the unit of ``max_iterations``) is one sample drawn, plus, for sPRM, one
edge check.

This module imports numpy only (the OMPL workers load it without JAX);
:mod:`pbjax.planners.ompl` registers the planners of :data:`SIDE_PLANNERS`.
"""

from __future__ import annotations

import heapq
import math
from typing import NamedTuple

import numpy as np

__all__ = ["SIDE_PLANNERS", "SideSolution", "sprm", "random_tree", "prm_star_radius"]


class SideSolution(NamedTuple):
    """What a Python side-path planner returns for one problem.

    Attributes:
      path: ``float64[L, nd]`` start to goal (``L = 0`` when nothing was found).
      exact: whether ``path`` reaches the goal.
      vertices: ``float64[V, nd]`` tree / roadmap vertices.
      edges: ``int64[E, 2]`` vertex index pairs of the tree / roadmap edges.
    """

    path: np.ndarray
    exact: bool
    vertices: np.ndarray
    edges: np.ndarray


def _uniform(rng, hi: np.ndarray) -> np.ndarray:
    return np.asarray([rng.uniformReal(-0.5, float(h) - 0.5) for h in hi])


def prm_star_radius(n: int, free_volume: float, nd: int) -> float:
    """The PRM* connection radius of Karaman & Frazzoli (2011) for ``n`` samples.

    ``2 (1 + 1/d)^(1/d) (free_volume / unit_ball_volume)^(1/d) (log n / n)^(1/d)``.
    """
    unit_ball = math.pi ** (nd / 2) / math.gamma(nd / 2 + 1)
    n = max(n, 2)
    return 2.0 * (1 + 1 / nd) ** (1 / nd) * (free_volume / unit_ball) ** (1 / nd) * (math.log(n) / n) ** (1 / nd)


def sprm(grid, start, goal, rng, stop, *, extent, goal_threshold, n_samples: int = 500, radius: float | None = None) -> SideSolution:
    """Simplified PRM on one problem (see module docstring).

    Args:
      grid: :class:`~pbjax.planners._grid.ExactGrid`.
      start, goal: ``float64[nd]``.
      rng: ``ompl.util.RNG``.
      stop: budget callback, one call per sample drawn and per edge checked.
      extent: ``float64[nd]`` map extent (sampling box ``[-0.5, extent - 0.5]``).
      goal_threshold: unused (the goal is a roadmap vertex).
      n_samples: valid samples to draw (besides start and goal).
      radius: connection radius in cells; default the PRM* radius for ``n_samples`` and the
        map's free volume.
    """
    del goal_threshold
    if n_samples < 1:
        raise ValueError(f"sprm: n_samples must be >= 1, got {n_samples}")
    nd = grid.ndim
    nodes = [np.asarray(start, np.float64), np.asarray(goal, np.float64)]
    stopped = False
    while len(nodes) < n_samples + 2:
        if stop():
            stopped = True
            break
        q = _uniform(rng, extent)
        if grid.point_free(q):
            nodes.append(q)
    pts = np.stack(nodes)
    if radius is None:
        sl = tuple(slice(0, int(e)) for e in extent)
        radius = prm_star_radius(len(pts) - 2, float((~grid.occupancy[sl]).sum()), nd)
    elif radius <= 0:
        raise ValueError(f"sprm: radius must be > 0, got {radius}")
    adj = [[] for _ in range(len(pts))]
    edges = []
    for i in range(len(pts)):
        if stopped:
            break
        d = np.linalg.norm(pts[i + 1 :] - pts[i], axis=1)
        for off in np.flatnonzero(d <= radius):
            if stop():
                stopped = True
                break
            j = i + 1 + int(off)
            if grid.segment_free(pts[i], pts[j]):
                adj[i].append((j, float(d[off])))
                adj[j].append((i, float(d[off])))
                edges.append((i, j))
    path_idx = _dijkstra(adj, 0, 1)
    path = pts[path_idx] if path_idx else np.zeros((0, nd))
    return SideSolution(path, bool(path_idx), pts, np.asarray(edges, np.int64).reshape(-1, 2))


def _dijkstra(adj, source: int, target: int) -> list:
    dist = {source: 0.0}
    parent = {source: -1}
    heap = [(0.0, source)]
    done = set()
    while heap:
        du, u = heapq.heappop(heap)
        if u in done:
            continue
        if u == target:
            out = [u]
            while parent[out[-1]] != -1:
                out.append(parent[out[-1]])
            return out[::-1]
        done.add(u)
        for v, w in adj[u]:
            nd_ = du + w
            if nd_ < dist.get(v, math.inf):
                dist[v] = nd_
                parent[v] = u
                heapq.heappush(heap, (nd_, v))
    return []


def random_tree(grid, start, goal, rng, stop, *, extent, goal_threshold, range: float | None = None, goal_bias: float = 0.05) -> SideSolution:
    """Random tree on one problem (see module docstring).

    Args:
      grid, start, goal, rng, stop, extent: as for :func:`sprm` (one ``stop()`` per sample).
      goal_threshold: a vertex this close to the goal counts as reaching it.
      range: longest tree edge in cells; default 0.2 x the diagonal of the map (OMPL's default).
      goal_bias: probability of steering towards the goal.
    """
    nd = grid.ndim
    start = np.asarray(start, np.float64)
    goal = np.asarray(goal, np.float64)
    if range is None:
        range = 0.2 * float(np.linalg.norm(np.asarray(extent, np.float64)))
    if range <= 0:
        raise ValueError(f"rt: range must be > 0, got {range}")
    if not 0.0 <= goal_bias <= 1.0:
        raise ValueError(f"rt: goal_bias must lie in [0, 1], got {goal_bias}")
    verts = [start]
    parent = [-1]

    def chain(i):
        out = [i]
        while parent[out[-1]] != -1:
            out.append(parent[out[-1]])
        return np.stack([verts[k] for k in out[::-1]])

    found = -1
    if np.linalg.norm(start - goal) <= goal_threshold:
        found = 0
    while found < 0 and not stop():
        q = goal if rng.uniform01() < goal_bias else _uniform(rng, extent)
        v = rng.uniformInt(0, len(verts) - 1)
        step = q - verts[v]
        dist = float(np.linalg.norm(step))
        if dist == 0.0:
            continue
        new = verts[v] + step * min(1.0, range / dist)
        if not grid.segment_free(verts[v], new):
            continue
        verts.append(new)
        parent.append(v)
        gd = float(np.linalg.norm(goal - new))
        if gd <= goal_threshold:
            found = len(verts) - 1
        elif gd <= range and grid.segment_free(new, goal):
            verts.append(goal)
            parent.append(len(verts) - 2)
            found = len(verts) - 1
    vs = np.stack(verts)
    edges = np.asarray([(parent[i], i) for i in np.arange(1, len(verts))], np.int64).reshape(-1, 2)
    path = chain(found) if found >= 0 else np.zeros((0, nd))
    return SideSolution(path, found >= 0, vs, edges)


# id -> (function, {parameter: type}, description), registered by pbjax.planners.ompl
SIDE_PLANNERS = {
    "sprm": (
        sprm,
        {"n_samples": int, "radius": float},
        "simplified PRM: n uniform samples, fixed connection radius, Dijkstra (Python, OMPL RNG)",
    ),
    "rt": (
        random_tree,
        {"range": float, "goal_bias": float},
        "random tree: extend a uniformly random vertex towards a sample (Python, OMPL RNG)",
    ),
}
