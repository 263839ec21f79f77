"""Bar and violin plots per metric (PNG and PDF), and the picture of one (planner, problem).

Plots are functions of the results DataFrame only. Figures are built with
``matplotlib.figure.Figure`` on the Agg canvas, so nothing here touches pyplot's global backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import jax
import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pbjax.eval.tables import bootstrap_mean, measured_label
from pbjax.types import PlanResult, Problems

__all__ = ["PLOT_METRICS", "bar_plot", "violin_plot", "plot_metrics", "plot_run", "save_figure"]

#: (metric, axis label, subset) plotted by :func:`plot_metrics`; subset as in the tables. The time
#: and memory labels get what was measured appended (:func:`pbjax.eval.tables.measured_label`).
PLOT_METRICS = (
    ("success", "Success rate (%)", "all"),
    ("path_length", "Path length", "success"),
    ("distance_left", "Distance left if failed", "failed"),
    ("time", "Time (s)", "success"),
    ("path_deviation", "Path deviation (%)", "success"),
    ("search_space", "Search space (%)", "success"),
    ("max_memory", "Max memory (MB)", "success"),
    ("obstacle_clearance", "Obstacle clearance", "success"),
    ("smoothness", "Smoothness (deg)", "success"),
)
_COLORS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3", "#8c8c8c", "#ccb974", "#64b5cd")


def _figure(w: float = 5.0, h: float = 3.4) -> Figure:
    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, stem, formats: Sequence[str] = ("png", "pdf"), *, dpi: int = 150) -> list:
    """Saves ``fig`` as ``stem.png`` and ``stem.pdf`` (folders created). Returns the paths."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in formats:
        p = stem.with_suffix(f".{fmt}")
        fig.savefig(p, dpi=dpi)  # tight_layout is applied when the figure is built
        paths.append(p)
    return paths


def _values(g: pd.DataFrame, metric: str, subset: str) -> np.ndarray:
    ok = g["success"].astype(bool).to_numpy()
    v = g[metric].astype(np.float64).to_numpy() * (100.0 if metric == "success" else 1.0)
    v = v[ok] if subset == "success" else v[~ok] if subset == "failed" else v
    return v[np.isfinite(v)]


def _groups(df: pd.DataFrame, by: str, hue: Optional[str]):
    xs = list(dict.fromkeys(df[by]))
    hs = list(dict.fromkeys(df[hue])) if hue else [None]
    return xs, hs


def bar_plot(df: pd.DataFrame, metric: str, *, subset: str = "success", label: Optional[str] = None, by: str = "planner", hue: Optional[str] = "family", n_boot: int = 1000, seed: int = 0) -> Figure:
    """Mean per ``by`` (grouped by ``hue``) with 95% bootstrap error bars."""
    if hue is not None and (hue not in df.columns or df[hue].nunique() < 2):
        hue = None
    xs, hs = _groups(df, by, hue)
    fig = _figure(max(4.0, 1.0 + 0.9 * len(xs) * max(1, len(hs)) ** 0.5), 3.4)
    ax = fig.add_subplot()
    width = 0.8 / len(hs)
    key = jax.random.key(seed)
    for j, h in enumerate(hs):
        sub = df if h is None else df[df[hue] == h]
        means, err = [], [[], []]
        for i, x in enumerate(xs):
            m, lo, hi = bootstrap_mean(_values(sub[sub[by] == x], metric, subset), jax.random.fold_in(key, i * 997 + j), n_boot=n_boot)
            means.append(m)
            err[0].append(0.0 if not np.isfinite(m) else m - lo)
            err[1].append(0.0 if not np.isfinite(m) else hi - m)
        pos = np.arange(len(xs)) - 0.4 + width * (j + 0.5)
        ax.bar(pos, np.nan_to_num(means), width, yerr=err, capsize=3, color=_COLORS[j % len(_COLORS)], label=None if h is None else str(h))
    ax.set_xticks(np.arange(len(xs)), [str(x) for x in xs], rotation=20 if len(xs) > 4 else 0)
    ax.set_ylabel(label or metric)
    ax.grid(axis="y", alpha=0.3)
    if hue is not None:
        ax.legend(fontsize=7, title=hue, title_fontsize=7)
    fig.tight_layout()
    return fig


def violin_plot(df: pd.DataFrame, metric: str, *, subset: str = "success", label: Optional[str] = None, by: str = "planner") -> Figure:
    """Distribution of ``metric`` per ``by`` (empty groups are left blank)."""
    xs = list(dict.fromkeys(df[by]))
    fig = _figure(max(4.0, 1.0 + 0.9 * len(xs)), 3.4)
    ax = fig.add_subplot()
    data = [_values(df[df[by] == x], metric, subset) for x in xs]
    spread = [i for i, d in enumerate(data) if d.size > 1 and np.ptp(d) > 0]
    if spread:  # a kernel density needs some spread
        parts = ax.violinplot([data[i] for i in spread], positions=spread, showmeans=True, showextrema=True)
        for k, body in enumerate(parts["bodies"]):
            body.set_facecolor(_COLORS[spread[k] % len(_COLORS)])
            body.set_alpha(0.6)
    for i, d in enumerate(data):  # constant groups: a single line at their value
        if d.size > 0 and i not in spread:
            ax.hlines(d[0], i - 0.3, i + 0.3, color=_COLORS[i % len(_COLORS)], lw=2)
    ax.set_xticks(np.arange(len(xs)), [str(x) for x in xs], rotation=20 if len(xs) > 4 else 0)
    ax.set_xlim(-0.6, len(xs) - 0.4)
    ax.set_ylabel(label or metric)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


def plot_metrics(df: pd.DataFrame, out, *, metrics: Optional[Sequence[str]] = None, by: str = "planner", hue: Optional[str] = "family", formats: Sequence[str] = ("png", "pdf"), dpi: int = 150) -> list:
    """A bar plot and a violin plot per metric under ``out`` (``bar_<metric>.png/pdf``, ...),
    raster formats at ``dpi``.

    Metrics whose values are all missing (e.g. search space for planners without one) are
    skipped. Returns the written paths.
    """
    out = Path(out)
    paths = []
    for metric, label, subset in PLOT_METRICS:
        if metrics is not None and metric not in metrics:
            continue
        if metric not in df.columns or not np.isfinite(df[metric].astype(np.float64)).any():
            continue
        label = measured_label(df, metric, label)
        paths += save_figure(bar_plot(df, metric, subset=subset, label=label, by=by, hue=hue), out / f"bar_{metric}", formats, dpi=dpi)
        if metric != "success":
            paths += save_figure(violin_plot(df, metric, subset=subset, label=label, by=by), out / f"violin_{metric}", formats, dpi=dpi)
    return paths


def plot_run(problems: Problems, result: PlanResult, i: int = 0, *, title: Optional[str] = None, size: float = 4.5) -> Figure:
    """Picture of problem ``i`` with the planner's path and search space (``visited``)."""
    from pbjax import viz

    fig = _figure(size, size)
    ax = fig.add_subplot(projection="3d" if problems.ndim == 3 else None)
    viz.draw(ax, problems, i, result=result, title=title)
    fig.tight_layout()
    return fig
