"""Evaluation: the nine metrics, the batched benchmark runner, analyses, tables and plots.

    df = pbjax.eval.benchmark(["astar", "dijkstra"], problems, key=0, out="results/")
    table = pbjax.eval.summary_table(df, "II")
    print(pbjax.eval.to_markdown(table))
    pbjax.eval.plot_metrics(df, "results/plots")
"""

from pbjax.eval.analyses import (
    complex_analysis,
    generate_families,
    random_pairs,
    simple_analysis,
    summarise_dataset,
    training_dataset_analysis,
)
from pbjax.eval.benchmark import RESULT_COLUMNS, Progress, benchmark, resolve_planners
from pbjax.eval.metrics import METRICS, clearance_field, metrics, optimal_lengths
from pbjax.eval.ompl_log import to_ompl_log
from pbjax.eval.plots import bar_plot, plot_metrics, plot_run, save_figure, violin_plot
from pbjax.eval.provenance import provenance
from pbjax.eval.tables import TABLES, bootstrap_mean, summary_table, to_latex, to_markdown
from pbjax.timing import time_planner

__all__ = [
    "METRICS",
    "RESULT_COLUMNS",
    "TABLES",
    "Progress",
    "bar_plot",
    "benchmark",
    "bootstrap_mean",
    "clearance_field",
    "complex_analysis",
    "generate_families",
    "metrics",
    "optimal_lengths",
    "plot_metrics",
    "plot_run",
    "provenance",
    "random_pairs",
    "resolve_planners",
    "save_figure",
    "simple_analysis",
    "summarise_dataset",
    "summary_table",
    "time_planner",
    "to_latex",
    "to_markdown",
    "to_ompl_log",
    "training_dataset_analysis",
    "violin_plot",
]
