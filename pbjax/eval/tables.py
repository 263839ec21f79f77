"""Summary tables in the paper's layout (Tables II-IV), with 95% bootstrap intervals.

Functions of the results DataFrame only. A table spec is a tuple of columns
``(label, metric, subset, scale)``: ``subset`` is ``"all"`` (every run), ``"success"`` (successful
runs only) or ``"failed"`` (failed runs only), and ``scale`` multiplies the metric (100 turns the
success flag into a rate in %).

Time and memory say what they measured: the column ``"Time (s)"`` becomes ``"Time (s, batch/B)"``
(the planning call's seconds / batch size, one figure for a whole chunk) or ``"Time (s, per
problem)"`` (each problem's own seconds), from the results' ``time_kind`` column (inferred for
results without it); ``"Max memory (MB)"`` becomes ``"Max memory (MB, compiled/B)"`` (a JAX
planner's compiled executable memory / batch size) or ``"(MB, heap per solve)"`` (a host-side
planner's heap growth during its solve; ``"worker RSS"`` in older results), from ``memory_kind``. Results that mix kinds get one column per
kind, each over the runs of that kind. A cell shows ``mean [lo, hi]`` only where the values vary;
a constant group shows its value alone.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import jax
import numpy as np
import pandas as pd

__all__ = ["TABLES", "summary_table", "to_markdown", "to_latex", "bootstrap_mean", "time_kinds", "memory_kinds", "measured_label"]

#: The paper's tables. II/III (2D): deviation, distance left if failed, time, success rate;
#: IV (3D): success, length, deviation, time, smoothness; "full": all the per-run metrics.
TABLES = {
    "II": (
        ("Path deviation (%)", "path_deviation", "success", 1.0),
        ("Distance left if failed", "distance_left", "failed", 1.0),
        ("Time (s)", "time", "success", 1.0),
        ("Success rate (%)", "success", "all", 100.0),
    ),
    "IV": (
        ("Success rate (%)", "success", "all", 100.0),
        ("Path length", "path_length", "success", 1.0),
        ("Path deviation (%)", "path_deviation", "success", 1.0),
        ("Time (s)", "time", "success", 1.0),
        ("Smoothness (deg)", "smoothness", "success", 1.0),
    ),
    "full": (
        ("Success rate (%)", "success", "all", 100.0),
        ("Path length", "path_length", "success", 1.0),
        ("Distance left if failed", "distance_left", "failed", 1.0),
        ("Time (s)", "time", "success", 1.0),
        ("Path deviation (%)", "path_deviation", "success", 1.0),
        ("Search space (%)", "search_space", "success", 1.0),
        ("Max memory (MB)", "max_memory", "success", 1.0),
        ("Obstacle clearance", "obstacle_clearance", "success", 1.0),
        ("Smoothness (deg)", "smoothness", "success", 1.0),
    ),
}
TABLES["III"] = TABLES["II"]

# the base labels that get what was measured appended, and the column that says it
_KIND_OF = {("time", "Time (s)"): "time_kind", ("max_memory", "Max memory (MB)"): "memory_kind"}


def time_kinds(df: pd.DataFrame) -> Optional[pd.Series]:
    """What each row's ``time`` holds: ``"batch/B"`` or ``"per problem"`` (the ``time_kind``
    column; for results without it, ``"batch/B"`` where ``time`` equals ``batch_time_s /
    batch_size`` up to float32 rounding). None when neither can be read."""
    known = df["time_kind"] if "time_kind" in df.columns else pd.Series(np.nan, index=df.index, dtype=object)
    if not {"time", "batch_time_s", "batch_size"} <= set(df.columns):
        return known if known.notna().all() else None
    amortised = df["batch_time_s"].astype(np.float64) / df["batch_size"].astype(np.float64)
    same = np.isclose(df["time"].astype(np.float64), amortised, rtol=1e-6, atol=0.0)
    return known.where(known.notna(), np.where(same, "batch/B", "per problem"))


def memory_kinds(df: pd.DataFrame) -> Optional[pd.Series]:
    """What each row's ``max_memory`` holds (the ``memory_kind`` column: ``"compiled/B"``,
    ``"heap per solve"``, ``"worker RSS"`` or ``"none"``), or None for results without it."""
    if "memory_kind" not in df.columns:
        return None
    return df["memory_kind"].fillna("none").astype(str)


def measured_label(df: pd.DataFrame, metric: str, label: str) -> str:
    """``label`` with what ``df``'s ``metric`` measured: ``"Time (s)"`` -> ``"Time (s, batch/B)"``,
    ``"Max memory (MB)"`` -> ``"Max memory (MB, compiled/B)"``; kinds joined by "or" where the
    rows mix them; ``label`` unchanged for other metrics and labels, or when unknown."""
    kinds = _kinds(df, metric, label)
    if not kinds:
        return label
    return f"{label[:-1]}, {' or '.join(kinds)})"


def _kinds(df: pd.DataFrame, metric: str, label: str) -> list:
    if (metric, label) not in _KIND_OF:
        return []
    series = time_kinds(df) if metric == "time" else memory_kinds(df)
    if series is None:
        return []
    return [k for k in dict.fromkeys(series) if isinstance(k, str) and k and k != "none"]


def _measured_spec(df: pd.DataFrame, spec: tuple) -> list:
    """``[(label, metric, subset, scale, rows)]``: each time / memory column relabelled with what
    it measured, one column per kind where the results mix them (``rows``: a boolean row mask
    of that kind, or None for every row)."""
    out = []
    for label, metric, subset, scale in spec:
        kinds = _kinds(df, metric, label)
        if len(kinds) <= 1:
            out.append((measured_label(df, metric, label), metric, subset, scale, None))
            continue
        series = (time_kinds if metric == "time" else memory_kinds)(df)
        for k in kinds:
            out.append((f"{label[:-1]}, {k})", metric, subset, scale, (series == k).to_numpy()))
    return out


def bootstrap_mean(values, key, *, n_boot: int = 1000, ci: float = 0.95) -> tuple:
    """``(mean, lo, hi)``: the mean and its percentile bootstrap interval (NaNs dropped).

    Args:
      values: 1-D numbers.
      key: JAX PRNG key for the resampling.
      n_boot: bootstrap resamples.
      ci: interval coverage (0.95 = 2.5th to 97.5th percentile).
    """
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (math.nan, math.nan, math.nan)
    if v.size == 1 or np.all(v == v[0]):
        return (float(v[0]), float(v[0]), float(v[0]))
    # draw for a power-of-two width and keep the first v.size columns: one compiled sampler
    # serves many group sizes (each entry is still uniform over the v.size values)
    width = 1 << max(0, math.ceil(math.log2(v.size)))
    idx = np.asarray(jax.random.randint(key, (int(n_boot), width), 0, v.size))[:, : v.size]
    means = v[idx].mean(axis=1)
    a = (1.0 - ci) / 2.0
    lo, hi = np.quantile(means, [a, 1.0 - a])
    return (float(v.mean()), float(lo), float(hi))


def summary_table(
    df: pd.DataFrame,
    table: str | Sequence = "II",
    *,
    by: Sequence[str] | str = ("planner",),
    n_boot: int = 1000,
    ci: float = 0.95,
    seed: int = 0,
) -> pd.DataFrame:
    """Means with bootstrap intervals per group, in the layout of one of :data:`TABLES`.

    Args:
      df: results of :func:`pbjax.eval.benchmark`.
      table: ``"II"``, ``"III"``, ``"IV"``, ``"full"`` or a spec tuple (see module docstring).
      by: grouping columns (e.g. ``("family", "planner")``); groups keep first-appearance order.
      n_boot, ci, seed: bootstrap resamples, coverage, and the seed of its PRNG key.

    Returns:
      DataFrame indexed by ``by`` with ``runs`` and, per table column, ``label``,
      ``label lo`` and ``label hi``; time and memory labels say what was measured (module
      docstring), e.g. ``"Time (s, batch/B)"``.
    """
    if isinstance(table, str) and table not in TABLES:
        raise KeyError(f"table: unknown table {table!r}; choose from {sorted(TABLES)}")
    spec = TABLES[table] if isinstance(table, str) else tuple(table)
    by = [by] if isinstance(by, str) else list(by)
    missing = [c for c in by + [m for _, m, _, _ in spec] + ["success"] if c not in df.columns]
    if missing:
        raise KeyError(f"df: missing columns {missing}")
    key = jax.random.key(seed)
    spec = _measured_spec(df, spec)
    rows, index = [], []
    for gi, (name, g) in enumerate(df.assign(_row=np.arange(len(df))).groupby(by, sort=False)):
        ok = g["success"].astype(bool).to_numpy()
        at = g["_row"].to_numpy()  # the group's row positions in df
        row = {"runs": len(g)}
        for ci_, (label, metric, subset, scale, mask) in enumerate(spec):
            v = g[metric].astype(np.float64).to_numpy() * scale
            keep = np.ones(len(g), bool) if mask is None else mask[at]
            if subset == "success":
                keep &= ok
            elif subset == "failed":
                keep &= ~ok
            v = v[keep]
            m, lo, hi = bootstrap_mean(v, jax.random.fold_in(jax.random.fold_in(key, gi), ci_), n_boot=n_boot, ci=ci)
            row[label], row[f"{label} lo"], row[f"{label} hi"] = m, lo, hi
        rows.append(row)
        index.append(name if isinstance(name, tuple) else (name,))
    out = pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=by) if len(by) > 1 else pd.Index([i[0] for i in index], name=by[0]))
    out.attrs["labels"] = [label for label, *_ in spec]
    return out


def _labels(table: pd.DataFrame) -> list:
    return table.attrs.get("labels") or [c for c in table.columns if c != "runs" and not c.endswith((" lo", " hi"))]


def _fmt(x: float, digits: int) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    if abs(x) != 0 and (abs(x) < 10 ** (-digits) or abs(x) >= 1e6):
        return f"{x:.{digits}e}"
    return f"{x:.{digits}f}"


def _cells(table: pd.DataFrame, digits: int, sep: str) -> tuple:
    labels = _labels(table)
    names = list(table.index.names)
    header = [n or "" for n in names] + ["runs"] + labels
    body = []
    for idx, row in table.iterrows():
        idx = idx if isinstance(idx, tuple) else (idx,)
        cells = [str(i) for i in idx] + [str(int(row["runs"]))]
        for lab in labels:
            m, lo, hi = row[lab], row[f"{lab} lo"], row[f"{lab} hi"]
            if not np.isfinite(m):
                cells.append("-")
            elif lo == hi:  # the values do not vary: no interval
                cells.append(_fmt(m, digits))
            else:
                cells.append(f"{_fmt(m, digits)}{sep}{_fmt(lo, digits)}, {_fmt(hi, digits)}]")
        body.append(cells)
    return header, body


def to_markdown(table: pd.DataFrame, *, digits: int = 2) -> str:
    """A GitHub Markdown table, each cell ``mean [lo, hi]`` (``mean`` alone where the values do
    not vary)."""
    header, body = _cells(table, digits, " [")
    widths = [max(len(r[j]) for r in [header] + body) for j in range(len(header))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(header), rule] + [line(r) for r in body]) + "\n"


def _tex(s: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"), ("$", r"\$")):
        s = s.replace(a, b)
    return s


def to_latex(table: pd.DataFrame, *, digits: int = 2, caption: Optional[str] = None, label: Optional[str] = None) -> str:
    """A booktabs LaTeX table, each cell ``mean [lo, hi]`` (the interval in small type; ``mean``
    alone where the values do not vary)."""
    header, body = _cells(table, digits, "\x00")
    n_idx = len(table.index.names)
    lines = [r"\begin{table}[t]", r"\centering"]
    if caption:
        lines.append(r"\caption{" + _tex(caption) + "}")
    if label:
        lines.append(r"\label{" + label + "}")
    lines += [r"\begin{tabular}{" + "l" * n_idx + "r" * (len(header) - n_idx) + "}", r"\toprule"]
    lines.append(" & ".join(_tex(h) for h in header) + r" \\")
    lines.append(r"\midrule")
    for r in body:
        cells = []
        for c in r:
            if "\x00" in c:
                m, rest = c.split("\x00")
                cells.append(f"{m} {{\\scriptsize [{rest}}}")
            else:
                cells.append(_tex(c))
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"
