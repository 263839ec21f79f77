"""Maps: batched generators (2D/3D) and external formats, all producing ``Problems``."""

from pbjax.maps.generators import *  # noqa: F401,F403
from pbjax.maps.generators import __all__ as _gen_all
from pbjax.maps.io import *  # noqa: F401,F403
from pbjax.maps.io import __all__ as _io_all

__all__ = list(_gen_all) + list(_io_all)
