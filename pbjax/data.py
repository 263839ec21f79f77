"""Where the external benchmark data lives.

The real maps are never copied into the repository. They are read from ``$PBJAX_DATA`` when
set, else from ``../shared/data`` next to the project root (the layout of a pbjax checkout).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["data_dir"]


def data_dir(required: bool = False) -> Path:
    """The folder holding ``movingai/``, ``voxel3d/``, ``ros_maps/`` and ``houseexpo/``.

    Args:
      required: raise ``FileNotFoundError`` with instructions when the folder is missing.
    """
    env = os.environ.get("PBJAX_DATA")
    path = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"
    if required and not path.is_dir():
        raise FileNotFoundError(
            f"benchmark data folder {str(path)!r} not found; set PBJAX_DATA to the folder that holds "
            "movingai/, voxel3d/, ros_maps/ and houseexpo/"
        )
    return path
