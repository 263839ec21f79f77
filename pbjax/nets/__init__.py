"""Flax (nnx) networks for learned planners; modules only (training lives in pbjax.train)."""

from pbjax.nets.common import grid_inputs
from pbjax.nets.gppn import GPPN
from pbjax.nets.vin import VIN

__all__ = ["VIN", "GPPN", "grid_inputs"]
