"""Evaluation: the nine metrics, the batched benchmark runner, analyses, tables and plots."""

from pbjax.eval.benchmark import RESULT_COLUMNS, benchmark, resolve_planners, time_planner
from pbjax.eval.metrics import METRICS, clearance_field, metrics, optimal_lengths
from pbjax.eval.provenance import provenance

__all__ = [
    "METRICS",
    "RESULT_COLUMNS",
    "benchmark",
    "clearance_field",
    "metrics",
    "optimal_lengths",
    "provenance",
    "resolve_planners",
    "time_planner",
]
