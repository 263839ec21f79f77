"""Rendering of maps, start/goal, paths and search space to matplotlib figures and PNG files.

2D maps are drawn as images (blocked = dark), with an optional search-space overlay and path.
3D maps are drawn as voxels (small maps) or as a scatter of blocked voxel centres (large maps).
All functions take a :class:`pbjax.Problems` batch and an index; nothing here is traced.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from pbjax.types import PlanResult, Problems

__all__ = ["draw", "render", "render_grid", "save_png"]

_FREE = np.array([1.0, 1.0, 1.0])
_BLOCKED = np.array([0.15, 0.15, 0.2])
_VISITED = np.array([0.62, 0.80, 0.97])
_VOXEL_LIMIT = 40**3  # above this many cells, 3D maps are drawn as a point scatter


def _plt():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg") and not _interactive():
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _interactive() -> bool:
    try:
        from IPython import get_ipython  # noqa: F401

        return get_ipython() is not None
    except Exception:
        return False


def _index(problems: Problems, i: int) -> int:
    if not isinstance(problems, Problems):
        raise TypeError(f"problems: expected pbjax.Problems, got {type(problems).__name__}")
    b = problems.batch_size
    if not -b <= i < b:
        raise IndexError(f"index: problem {i} out of range for a batch of {b}")
    return i % b


def _path_of(result: Optional[PlanResult], i: int) -> Optional[np.ndarray]:
    if result is None:
        return None
    n = int(np.asarray(result.path_len[i]))
    return np.asarray(result.path[i, :n], dtype=np.float64)


def draw(
    ax,
    problems: Problems,
    i: int = 0,
    *,
    result: Optional[PlanResult] = None,
    path=None,
    visited=None,
    title: Optional[str] = None,
    crop: bool = True,
):
    """Draws problem ``i`` on a matplotlib axes (a 3D axes for 3D maps).

    Args:
      ax: a matplotlib ``Axes`` (``projection="3d"`` for 3D problems).
      problems: the batch.
      i: which problem.
      result: optional planner result; its path and visited cells are drawn.
      path: ``[L, nd]`` waypoints to draw instead of ``result``'s.
      visited: ``bool[*S]`` search space to shade instead of ``result``'s.
      title: axes title; default the family and map name.
      crop: draw only the original extent of padded maps.

    Returns:
      The axes.
    """
    i = _index(problems, i)
    occ = np.asarray(problems.map_of(i))
    start = np.asarray(problems.start[i])
    goal = np.asarray(problems.goal[i])
    if path is None:
        path = _path_of(result, i)
    if visited is None and result is not None and result.visited is not None:
        visited = np.asarray(result.visited[i])
    if crop:
        ext = tuple(int(e) for e in np.asarray(problems.extent[i]))
        sl = tuple(slice(0, e) for e in ext)
        occ = occ[sl]
        visited = None if visited is None else np.asarray(visited)[sl]
    if title is None:
        fam = problems.family_of(i)
        title = f"{fam} {problems.map_name_of(i)}".strip()
    if occ.ndim == 2:
        _draw2d(ax, occ, start, goal, path, visited)
    else:
        _draw3d(ax, occ, start, goal, path)
    ax.set_title(title, fontsize=8)
    return ax


def _draw2d(ax, occ, start, goal, path, visited):
    img = np.where(occ[..., None], _BLOCKED, _FREE)
    if visited is not None:
        img = np.where((np.asarray(visited) & ~occ)[..., None], _VISITED, img)
    h, w = occ.shape
    ax.imshow(img, interpolation="nearest", extent=(-0.5, w - 0.5, h - 0.5, -0.5))
    if path is not None and len(path):
        ax.plot(path[:, 1], path[:, 0], "-", color="#d62728", lw=1.2)
    ax.plot(start[1], start[0], "o", color="#2ca02c", ms=5, mec="k", mew=0.5, label="start")
    ax.plot(goal[1], goal[0], "*", color="#ff7f0e", ms=8, mec="k", mew=0.5, label="goal")
    ax.set_xticks([])
    ax.set_yticks([])


def _draw3d(ax, occ, start, goal, path):
    if not hasattr(ax, "voxels"):
        raise ValueError("ax: 3D problems need a 3D axes (fig.add_subplot(projection='3d'))")
    # array axes (z, y, x) -> plot axes (x, y, z)
    if occ.size <= _VOXEL_LIMIT:
        ax.voxels(np.transpose(occ, (2, 1, 0)), facecolors=(0.3, 0.3, 0.4, 0.25), edgecolor=(0, 0, 0, 0.05))
        off = 0.5  # voxels span [i, i+1]
    else:
        z, y, x = np.nonzero(occ)
        step = max(1, len(z) // 20000)
        ax.scatter(x[::step], y[::step], z[::step], s=1, c="#333344", alpha=0.2)
        off = 0.0
    ax.scatter([start[2] + off], [start[1] + off], [start[0] + off], c="#2ca02c", s=40, edgecolors="k")
    ax.scatter([goal[2] + off], [goal[1] + off], [goal[0] + off], c="#ff7f0e", s=60, marker="*", edgecolors="k")
    if path is not None and len(path):
        ax.plot(path[:, 2] + off, path[:, 1] + off, path[:, 0] + off, "-", color="#d62728", lw=1.5)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")


def render(problems: Problems, i: int = 0, *, result: Optional[PlanResult] = None, size: float = 4.0, **kw):
    """A new figure with problem ``i`` (see :func:`draw`). Returns the figure."""
    plt = _plt()
    fig = plt.figure(figsize=(size, size))
    ax = fig.add_subplot(projection="3d" if problems.ndim == 3 else None)
    draw(ax, problems, i, result=result, **kw)
    fig.tight_layout()
    return fig


def render_grid(
    problems: Problems,
    indices: Optional[Sequence[int]] = None,
    *,
    n: int = 16,
    cols: Optional[int] = None,
    result: Optional[PlanResult] = None,
    size: float = 2.2,
):
    """A figure with a grid of problems (the first ``n``, or ``indices``). Returns the figure."""
    plt = _plt()
    if indices is None:
        indices = range(min(n, problems.batch_size))
    indices = [_index(problems, int(j)) for j in indices]
    if not indices:
        raise ValueError("indices: nothing to draw (empty batch or empty index list)")
    cols = cols or int(math.ceil(math.sqrt(len(indices))))
    rows = int(math.ceil(len(indices) / cols))
    fig = plt.figure(figsize=(size * cols, size * rows))
    for k, j in enumerate(indices):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d" if problems.ndim == 3 else None)
        draw(ax, problems, j, result=result)
    fig.tight_layout()
    return fig


def save_png(fig, path, *, dpi: int = 120) -> Path:
    """Saves a figure to ``path`` (parent folders created) and closes it. Returns the path."""
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


from pbjax.viz.animate import animate  # noqa: E402  (uses the helpers above)

__all__ += ["animate"]
