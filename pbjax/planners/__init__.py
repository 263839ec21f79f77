"""Planners behind one interface: ``make(name, **options).plan(key, problems) -> PlanResult``.

Every module of this package registers its planners on import; this file imports them all,
so there is no central list to edit when a planner is added.
"""

import importlib
import pkgutil

from pbjax.planners.registry import Planner, PlannerInfo, info, make, movement_of, names, register, unregister

__all__ = ["Planner", "PlannerInfo", "info", "make", "movement_of", "names", "register", "unregister"]

for _m in pkgutil.iter_modules(__path__):
    if _m.name != "registry" and not _m.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_m.name}")
del _m
