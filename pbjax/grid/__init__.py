"""The ground floor of pbjax: grid primitives every other part builds on.

One implementation each, used by planners, metrics, labels and networks alike:

- :mod:`pbjax.grid.cells`: cell shifts (:func:`shift`, :func:`neighbours`), argument checks,
  :func:`gather_cells`, :func:`blocked_at`.
- :mod:`pbjax.grid.legal`: move legality under a :class:`pbjax.moves.MovementModel` (masks,
  packed bits, a check of given steps).
- :mod:`pbjax.grid.field`: the exact distance field (:func:`distance_field`) and path
  extraction by descent (:func:`descend`).
- :mod:`pbjax.grid.rays`: obstacle ray distances (:func:`ray_distances`,
  :func:`clipped_ray_distances`) in the :func:`ray_directions`.

The movement model itself and the plain-numpy reference checker live in :mod:`pbjax.moves`.
"""

from pbjax.grid.cells import blocked_at, check_cells, check_occupancy, gather_cells, neighbours, shift
from pbjax.grid.field import default_chunk, default_max_len, descend, distance_field
from pbjax.grid.legal import incoming_move_bits, legal_moves, move_masks, outgoing_move_bits, pack_bits, step_ok
from pbjax.grid.rays import clipped_ray_distances, ray_directions, ray_distances

__all__ = [
    "shift",
    "neighbours",
    "check_occupancy",
    "check_cells",
    "gather_cells",
    "blocked_at",
    "move_masks",
    "pack_bits",
    "outgoing_move_bits",
    "incoming_move_bits",
    "legal_moves",
    "step_ok",
    "distance_field",
    "descend",
    "default_chunk",
    "default_max_len",
    "ray_directions",
    "ray_distances",
    "clipped_ray_distances",
]
