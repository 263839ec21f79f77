"""Evaluation: the nine metrics, the batched benchmark runner, analyses, tables and plots."""

from pbjax.eval.metrics import METRICS, clearance_field, metrics, optimal_lengths

__all__ = ["METRICS", "clearance_field", "metrics", "optimal_lengths"]
