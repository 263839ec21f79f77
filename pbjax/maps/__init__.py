"""Maps: batched generators (2D/3D) and external formats, all producing ``Problems``.

- :mod:`~pbjax.maps.family`: the family registry (:func:`register_family`, :func:`get_family`,
  :func:`generator_names`, :func:`map_batch`).
- one module per family, each registering itself: :mod:`~pbjax.maps.uniform`,
  :mod:`~pbjax.maps.block`, :mod:`~pbjax.maps.house`.
- :mod:`~pbjax.maps.generation`: :func:`generate` (maps plus connected start/goal pairs in
  one compiled call) and :func:`modify`.
- :mod:`~pbjax.maps.connectivity` (reachability), :mod:`~pbjax.maps.sampling` (start/goal
  draws), :mod:`~pbjax.maps.pointcloud`, and the file formats in :mod:`pbjax.maps.io`.
"""

from pbjax.maps.block import block_maps
from pbjax.maps.connectivity import connected, reachable
from pbjax.maps.family import MapFamily, generator_names, get_family, map_batch, register_family
from pbjax.maps.generation import generate, modify
from pbjax.maps.house import house_maps
from pbjax.maps.io import *  # noqa: F401,F403
from pbjax.maps.io import __all__ as _io_all
from pbjax.maps.pointcloud import to_point_cloud
from pbjax.maps.sampling import sample_start_goal
from pbjax.maps.uniform import uniform_maps

__all__ = [
    "MapFamily",
    "generate",
    "generator_names",
    "register_family",
    "get_family",
    "map_batch",
    "uniform_maps",
    "block_maps",
    "house_maps",
    "modify",
    "to_point_cloud",
    "reachable",
    "connected",
    "sample_start_goal",
] + list(_io_all)
