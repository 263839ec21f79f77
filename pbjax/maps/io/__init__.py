"""External map formats and the dataset file format.

* MovingAI 2D ``.map`` / ``.map.scen`` (:mod:`~pbjax.maps.io.movingai`),
* MovingAI 3D Warframe ``.3dmap`` / ``.3dmap.3dscen`` (:mod:`~pbjax.maps.io.voxel`),
* ROS ``map_server`` YAML + PGM/PNG (:mod:`~pbjax.maps.io.ros`),
* HouseExpo JSON floor plans (:mod:`~pbjax.maps.io.houseexpo`),
* padding to bucketed shapes and stacking (:mod:`~pbjax.maps.io.common`),
* the versioned ``.npz`` dataset file (:mod:`~pbjax.maps.io.dataset`).

Every reader raises :class:`MapFormatError` (a ``ValueError``) naming the file and line. The
readers that size a grid from the file's own numbers (a ``.3dmap`` header, a HouseExpo plan's
extent) refuse a map of more than :data:`MAX_CELLS` cells (2**30) before allocating it; their
``max_cells=`` keyword raises or lowers the cap.
"""

from pbjax.maps.io.common import (
    MAX_CELLS,
    MapFormatError,
    check_map_size,
    bucket_shape,
    pad_occupancy,
    pad_problems,
    problems_on_map,
    sample_problems_on_map,
    stack_problems,
)
from pbjax.maps.io.dataset import DATASET_FORMAT, DATASET_VERSION, load_problems, save_problems
from pbjax.maps.io.houseexpo import load_houseexpo_problems, rasterize_polygon, read_houseexpo
from pbjax.maps.io.movingai import (
    MOVINGAI_PASSABLE,
    MOVINGAI_TERRAIN,
    MovingAIChunks,
    Scenario,
    check_scenario,
    iter_movingai,
    load_movingai,
    movingai_files,
    read_movingai_map,
    read_movingai_scen,
)
from pbjax.maps.io.ros import (
    load_ros,
    load_ros_problems,
    parse_map_yaml,
    read_map_image,
    read_pgm,
    ros_cell_to_world,
    ros_values,
    ros_world_to_cell,
)
from pbjax.maps.io.voxel import load_voxel, read_voxel_header, read_voxel_map, read_voxel_scen

__all__ = [
    "MAX_CELLS",
    "MapFormatError",
    "check_map_size",
    "bucket_shape",
    "pad_occupancy",
    "pad_problems",
    "problems_on_map",
    "sample_problems_on_map",
    "stack_problems",
    "DATASET_FORMAT",
    "DATASET_VERSION",
    "save_problems",
    "load_problems",
    "read_houseexpo",
    "rasterize_polygon",
    "load_houseexpo_problems",
    "MOVINGAI_PASSABLE",
    "MOVINGAI_TERRAIN",
    "Scenario",
    "check_scenario",
    "load_movingai",
    "iter_movingai",
    "MovingAIChunks",
    "movingai_files",
    "read_movingai_map",
    "read_movingai_scen",
    "load_ros",
    "load_ros_problems",
    "parse_map_yaml",
    "read_map_image",
    "read_pgm",
    "ros_cell_to_world",
    "ros_values",
    "ros_world_to_cell",
    "load_voxel",
    "read_voxel_header",
    "read_voxel_map",
    "read_voxel_scen",
]
