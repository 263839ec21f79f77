"""The map-family registry: one entry per family, registered by the family's own module.

A family is a pure JAX function ``(key, n, shape, **options) -> bool[n, *shape]`` (True =
blocked), optionally with an acceptance test whose rejected maps :func:`pbjax.maps.generate`
redraws. ``uniform``, ``block`` and ``house`` register themselves in
:mod:`pbjax.maps.uniform`, :mod:`pbjax.maps.block` and :mod:`pbjax.maps.house`; a new family
is one more file (or one :func:`register_family` call), no central switch.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Callable, Optional

import jax

from pbjax.maps._checks import DEFAULT_SHAPE, check_shape, hashable

__all__ = ["MapFamily", "register_family", "get_family", "generator_names", "map_batch"]


@dataclasses.dataclass(frozen=True, eq=False)
class MapFamily:
    """A registered map family.

    Attributes:
      name: registry name (also stored in ``Problems.families``).
      maps: ``(key, n, shape, **options) -> bool[n, *shape]``, traceable.
      accept: optional ``(occupancy, **options) -> bool[B]``; maps it rejects are redrawn.
      doc: one-line description.
    """

    name: str
    maps: Callable[..., jax.Array]
    accept: Optional[Callable[..., jax.Array]] = None
    doc: str = ""


_FAMILIES: dict[str, MapFamily] = {}


def register_family(name: str, maps: Callable[..., jax.Array], *, accept=None, doc: str = "", overwrite=False) -> MapFamily:
    """Registers a map family under ``name`` (one call per family, no central switch).

    Args:
      name: registry name.
      maps: ``(key, n, shape, **options) -> bool[n, *shape]`` (True = blocked), traceable.
      accept: optional per-map acceptance test ``(occupancy, **options) -> bool[B]``.
      doc: one-line description.
      overwrite: allow replacing an existing family.
    """
    if not overwrite and name in _FAMILIES:
        raise ValueError(f"family: {name!r} is already registered (pass overwrite=True to replace it)")
    fam = MapFamily(name=name, maps=maps, accept=accept, doc=doc)
    _FAMILIES[name] = fam
    return fam


def generator_names() -> list[str]:
    """Names of the registered map families, sorted."""
    return sorted(_FAMILIES)


def get_family(name: str) -> MapFamily:
    """The registered family ``name``; unknown names raise listing the valid ones."""
    try:
        return _FAMILIES[name]
    except (KeyError, TypeError):
        raise ValueError(f"family: unknown map family {name!r}; valid: {', '.join(generator_names())}") from None


def check_options(fam: MapFamily, options: dict) -> None:
    """Unknown option names raise listing the family's options (when its signature tells)."""
    try:
        params = inspect.signature(fam.maps).parameters
    except (TypeError, ValueError):
        return
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    valid = [k for k in params if k not in ("key", "n", "shape")]
    for k in options:
        if k not in valid:
            raise ValueError(f"{k}: not an option of map family {fam.name!r}; valid: {', '.join(valid) or 'none'}")


def map_batch(family: str, key: jax.Array, n: int, *, shape: tuple = DEFAULT_SHAPE, **options) -> jax.Array:
    """Maps only (no start/goal): ``bool[n, *shape]`` from the registered ``family``."""
    fam = get_family(family)
    check_options(fam, options)
    return fam.maps(key, int(n), check_shape(shape), **{k: hashable(v) for k, v in options.items()})
