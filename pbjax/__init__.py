"""pbjax: JAX-vectorised path-planning benchmark (PathBench, rebuilt for batches)."""

__version__ = "0.1.0"

from pbjax.types import PlanResult, Problems, make_problems  # noqa: E402

__all__ = ["PlanResult", "Problems", "make_problems", "__version__"]
