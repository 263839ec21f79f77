"""The planner registry: ``make(name, **options)``, ``names()``, ``register``.

A planner is any object with ``name`` and ``plan(key, problems) -> PlanResult``, and should expose
the movement model its paths follow as ``movement`` (:func:`movement_of` reads it, MovingAI when
absent). A new planner is one module that calls :func:`register` at import time; the modules of
this package are imported automatically, a user's own module registers itself when the user
imports it.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
from typing import Any, Callable, Protocol, runtime_checkable

import jax

from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.planners.budget import resolve_budget_mb
from pbjax.types import PlanResult, Problems

__all__ = ["Planner", "PlannerInfo", "register", "make", "names", "info", "unregister", "movement_of", "MOVEMENT_FIELDS"]

# the fields of a MovementModel, which make() also takes one by one (``make("astar", connectivity=4)``)
MOVEMENT_FIELDS = tuple(f.name for f in dataclasses.fields(MovementModel))


@runtime_checkable
class Planner(Protocol):
    """The planner interface (DESIGN.md §4). Planners should also have ``movement``
    (a :class:`pbjax.moves.MovementModel`): the model their paths follow and are judged under."""

    name: str

    def plan(self, key: jax.Array, problems: Problems) -> PlanResult:
        """Plans every problem of the batch; deterministic planners ignore ``key``."""
        ...


@dataclasses.dataclass(frozen=True)
class PlannerInfo:
    name: str
    factory: Callable[..., Planner]
    family: str  # "graph", "sensor", "potential", "sampling", "learned"
    backend: str  # "jax" or "ompl"
    dims: tuple  # supported spatial dimensions
    description: str


_REGISTRY: dict[str, PlannerInfo] = {}


def register(
    name: str,
    factory: Callable[..., Planner] | None = None,
    *,
    family: str = "graph",
    backend: str = "jax",
    dims: tuple = (2, 3),
    description: str = "",
    overwrite: bool = False,
):
    """Registers ``factory(**options) -> Planner`` under ``name``; usable as a decorator.

    Example::

        @pbjax.planners.register("greedy", family="graph", dims=(2,))
        def make_greedy(connectivity=8):
            return GreedyPlanner(connectivity)
    """

    def deco(f):
        if name in _REGISTRY and not overwrite and _REGISTRY[name].factory is not f:
            raise ValueError(f"planner {name!r} is already registered (pass overwrite=True to replace it)")
        doc = description or ((f.__doc__ or "").strip().splitlines() or [""])[0]
        _REGISTRY[name] = PlannerInfo(name, f, family, backend, tuple(dims), doc)
        return f

    return deco(factory) if factory is not None else deco


def unregister(name: str) -> None:
    _REGISTRY.pop(name, None)


def _lookup(name: str) -> PlannerInfo:
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, list(_REGISTRY), n=3)
        hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
        raise KeyError(f"unknown planner {name!r}.{hint} Registered planners: {', '.join(names())}")
    return _REGISTRY[name]


def make(name: str, **options: Any) -> Planner:
    """Builds the planner registered as ``name`` with static ``options``.

    A factory with a ``movement`` parameter also takes the movement model's fields as loose
    options (``connectivity``, ``corner_cutting``, ``unit_cost``); they are folded into one
    :class:`pbjax.moves.MovementModel` before the factory sees them. ``memory_budget_mb``
    (MB) sets the budget of a planner that has one (the grid planners,
    :mod:`pbjax.planners.budget`).

    Raises:
      KeyError: for an unknown name (the message lists the registered ones).
      TypeError: for an option the planner does not take.
      ValueError: for a bad movement-model field (naming it).
    """
    entry = _lookup(name)
    try:
        params = inspect.signature(entry.factory).parameters
    except (TypeError, ValueError):  # builtins and the like: pass options through unchanged
        params = {}
    if "movement" in params and not any(f in params for f in MOVEMENT_FIELDS):
        loose = {f: options.pop(f) for f in MOVEMENT_FIELDS if f in options}
        if loose or "movement" in options:
            options["movement"] = as_movement(options.pop("movement", None), where=f"planner {name!r}: movement", **loose)
    budget = options.pop("memory_budget_mb", None) if "memory_budget_mb" not in params else None
    try:
        planner = entry.factory(**options)
    except TypeError as e:
        if "unexpected keyword argument" in str(e):
            raise TypeError(f"planner {name!r}: {e}") from None
        raise
    if budget is not None:
        if not (dataclasses.is_dataclass(planner) and "memory_budget_mb" in {f.name for f in dataclasses.fields(planner)}):
            raise TypeError(f"planner {name!r}: takes no memory_budget_mb (only the grid planners plan in budgeted chunks)")
        planner = dataclasses.replace(planner, memory_budget_mb=resolve_budget_mb(budget, where=f"planner {name!r}: memory_budget_mb"))
    return planner


def movement_of(planner) -> MovementModel:
    """The movement model ``planner`` follows: its ``movement`` attribute, MovingAI when it has none."""
    m = getattr(planner, "movement", None)
    if m is None:
        return MOVINGAI
    if not isinstance(m, MovementModel):
        raise TypeError(f"planner {getattr(planner, 'name', planner)!r}: movement must be a MovementModel, got {m!r}")
    return m


def info(name: str) -> PlannerInfo:
    return _lookup(name)


def names(*, backend: str | None = None, family: str | None = None) -> list[str]:
    """Sorted names of the registered planners, optionally filtered."""
    return sorted(
        n for n, e in _REGISTRY.items() if (backend is None or e.backend == backend) and (family is None or e.family == family)
    )
