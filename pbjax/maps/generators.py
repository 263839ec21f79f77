"""Batched map generators (filled in by the generators work)."""

__all__: list = []
