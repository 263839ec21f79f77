"""Frozen, validated configuration parts; the base of every network's config.

A part is a frozen dataclass whose fields are typed ``int``, ``float``, ``bool``, ``str`` or
``tuple``: the types are checked on construction (lists become tuples), then the part's own
rules (:meth:`ConfigPart.validate`). A wrong value raises a ``ValueError`` naming the field as
``part.field`` (``model.k``), its value and what is allowed.

A network's config (:class:`ModelConfig`) is one part, registered with its builder in
:mod:`pbjax.nets.registry`. Its fields fix the parameters' shapes unless marked with
:func:`init_only` (they set only the initialisation, the number of steps, or a parameter-free
rule), so a saved model's architecture is derived from the fields, not kept in a list.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Mapping

__all__ = ["ConfigPart", "ModelConfig", "init_only"]

_TYPES = {"int": int, "float": (int, float), "bool": bool, "str": str, "tuple": tuple}


def init_only(default: Any) -> Any:
    """A model config field that does not change the parameters' shapes (the number of
    recurrence steps, an initialisation, a rule without parameters): left out of
    :meth:`ModelConfig.architecture`, so a model trained with one value may go on with another."""
    return dataclasses.field(default=default, metadata={"arch": False})


def _type_name(t) -> str:
    return t if isinstance(t, str) else t.__name__


@dataclasses.dataclass(frozen=True)
class ConfigPart:
    """Base of the frozen parts of a config; ``part`` (a class attribute) names it in errors."""

    part: ClassVar[str] = ""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            t = _type_name(f.type)
            v = getattr(self, f.name)
            if t == "tuple" and isinstance(v, list):
                object.__setattr__(self, f.name, tuple(v))
                v = getattr(self, f.name)
            if t in ("int", "float") and isinstance(v, bool) or not isinstance(v, _TYPES[t]):
                self.bad(f.name, f"a value of type {t}")
        self.validate()

    def validate(self) -> None:
        """The part's own rules; a broken one raises through :meth:`bad`."""

    @classmethod
    def qualified(cls, name: str) -> str:
        """``part.name``, the field's name in errors and in dotted overrides."""
        return f"{cls.part}.{name}" if cls.part else name

    def bad(self, name: str, allowed: str):
        """Raises the ``ValueError`` of field ``name``: its value and what ``allowed`` is."""
        raise ValueError(f"config field {self.qualified(name)!r}: got {getattr(self, name)!r}; expected {allowed}")

    def replace(self, **changes) -> "ConfigPart":
        """A copy with fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict of the fields (tuples become lists)."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v for f in dataclasses.fields(self)}

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, where: str = "config") -> "ConfigPart":
        """Builds the part from a dict of its fields, rejecting unknown keys by name."""
        names = cls.field_names()
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"{where}: unknown config field(s) {[cls.qualified(u) for u in unknown]}; "
                             f"valid fields of {cls.part!r}: {', '.join(names)}")
        return cls(**d)


@dataclasses.dataclass(frozen=True)
class ModelConfig(ConfigPart):
    """Base of a network's config; ``name`` (a class attribute) is its registry name."""

    part: ClassVar[str] = "model"
    name: ClassVar[str] = ""

    def deep_supervision(self) -> tuple[tuple[int, float], ...]:
        """Deep supervision as ``(step, radius)`` pairs: the policy after recurrence step
        ``step`` (before the last, ``k``) is also scored, at the cells within cost ``radius``
        of the goal; the network then takes ``model(occupancy, goal, steps=(..., k))``.
        ``()``: off."""
        return ()

    def check_movement(self, movement) -> None:
        """Rules that join this config and the movement model it trains under."""

    def architecture(self) -> dict[str, Any]:
        """``name`` and the fields that fix the parameters' shapes (not :func:`init_only`)."""
        return {"name": self.name, **{f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.metadata.get("arch", True)}}

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **super().to_dict()}
