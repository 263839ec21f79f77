"""The training configuration: one frozen, validated dataclass per run, in parts.

A config is written as TOML or JSON with one table per part (``[model]``, ``[optim]``,
``[data]``, ``[schedule]``, ``[movement]``) and read with :func:`load_config`; the one-table
form of older files (every field at the top level) still loads. Every field is checked on
construction and a wrong one raises a ``ValueError`` naming it (``model.k``), its value and
what is allowed.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, ClassVar, Iterable, Mapping

from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.nets.config import ConfigPart, ModelConfig
from pbjax.nets.registry import config_class, model_config_from_dict, model_field_names
from pbjax.nets.saved import NetworkConfig
from pbjax.nets.vin import VINConfig
from pbjax.train.optim import OPTIMIZERS

__all__ = ["TrainConfig", "OptimConfig", "DataConfig", "ScheduleConfig", "load_config", "nest_config", "VAL_METRICS", "PARTS"]

VAL_METRICS = ("accuracy", "loss")
PARTS = ("model", "optim", "data", "schedule", "movement")
_MOVEMENT_KEYS = tuple(f.name for f in dataclasses.fields(MovementModel))
# keys of the one-table form named otherwise in the parts
_RENAMED = {"model": ("model", "name"), "optimizer": ("optim", "name")}


@dataclasses.dataclass(frozen=True)
class OptimConfig(ConfigPart):
    """The optimiser.

    Attributes:
      name: one of :data:`pbjax.train.optim.OPTIMIZERS` (``adam, adamw, sgd, rmsprop``).
      learning_rate: > 0.
      decay_steps: 0 keeps ``learning_rate`` constant; > 0 decays it along a cosine to 0 over
        this many steps (then stays at 0). Learned costs must be precise for far cells, where
        routes of nearly equal length compete, and a decaying rate sharpens them.
      weight_decay: >= 0 (adamw only; must be 0 otherwise).
      momentum: sgd / rmsprop momentum in [0, 1).
      grad_clip: global-norm clip; 0 disables it.
    """

    part: ClassVar[str] = "optim"
    name: str = "adam"
    learning_rate: float = 1e-3
    decay_steps: int = 0
    weight_decay: float = 0.0
    momentum: float = 0.0
    grad_clip: float = 1.0

    def validate(self):
        if self.name not in OPTIMIZERS:
            self.bad("name", f"one of {tuple(OPTIMIZERS)}")
        if not self.learning_rate > 0:
            self.bad("learning_rate", "a number > 0")
        if self.weight_decay < 0 or (self.weight_decay > 0 and self.name != "adamw"):
            self.bad("weight_decay", ">= 0, and > 0 only with optim.name 'adamw'")
        if not 0 <= self.momentum < 1:
            self.bad("momentum", "a number in [0, 1)")
        if self.grad_clip < 0:
            self.bad("grad_clip", "a number >= 0 (0 disables clipping)")
        if self.decay_steps < 0:
            self.bad("decay_steps", "an integer >= 0 (0: constant learning rate)")


@dataclasses.dataclass(frozen=True)
class DataConfig(ConfigPart):
    """The dataset and its split.

    Attributes:
      dataset: path of a saved dataset (``.npz``); empty to generate one from the fields below.
      families: map families to generate (``pbjax.maps.generate``).
      n_maps: maps per family to generate.
      shape: generated map shape ``(H, W)``.
      split: train / validation / test fractions (sum 1).
    """

    part: ClassVar[str] = "data"
    dataset: str = ""
    families: tuple = ("uniform",)
    n_maps: int = 1000
    shape: tuple = (64, 64)
    split: tuple = (0.6, 0.2, 0.2)

    def validate(self):
        if self.n_maps < 1:
            self.bad("n_maps", "an integer >= 1")
        s = self.split
        if len(s) != 3 or any(isinstance(x, bool) or not isinstance(x, (int, float)) or x < 0 for x in s) or abs(sum(s) - 1) > 1e-6:
            self.bad("split", "three non-negative fractions (train, validation, test) summing to 1")
        if s[0] == 0 or s[1] == 0:
            self.bad("split", "non-zero train and validation fractions")
        if len(self.shape) != 2 or any(isinstance(x, bool) or not isinstance(x, int) or x < 2 for x in self.shape):
            self.bad("shape", "two integers >= 2, (H, W)")
        if not self.families or any(not isinstance(x, str) for x in self.families):
            self.bad("families", "a non-empty list of family names")


@dataclasses.dataclass(frozen=True)
class ScheduleConfig(ConfigPart):
    """How the run goes: batches, epochs, seeds, which model is kept, checkpoints.

    Attributes:
      batch_size: maps per step.
      epochs: passes over the training split.
      seed: seeds the split, the initialisation and the batch order.
      val_metric: ``"accuracy"`` (higher is better) or ``"loss"`` (lower is better) keeps
        the best model.
      checkpoint_every: also checkpoint every this many steps (0: only at epoch ends).
      max_to_keep: checkpoints kept (the best model is kept separately).
      init_from: a saved model (a :func:`pbjax.train.save_model` folder or a training
        workdir) whose parameters start this run instead of a random initialisation: fine-
        tuning, or a curriculum from small maps to large ones. Its architecture
        (:func:`pbjax.nets.architecture`: the model's fields that fix the parameters' shapes
        and ``movement.connectivity``) must match; ``model.k`` and ``data.shape`` may differ.
      dagger_epochs: DAgger rounds after the fit, sequence models only (Online LSTM,
        CAE-LSTM): round ``r`` rolls the newest model out on the training maps, adds its
        labelled rollouts to the training split and fine-tunes for ``dagger_epochs[r]`` epochs
        (:func:`pbjax.train.seq.dagger`); empty (the default): none.
      dagger_learning_rate: the rounds' peak learning rate (cosine decay over each round).
    """

    part: ClassVar[str] = "schedule"
    batch_size: int = 32
    epochs: int = 10
    seed: int = 0
    val_metric: str = "accuracy"
    checkpoint_every: int = 0
    max_to_keep: int = 2
    init_from: str = ""
    dagger_epochs: tuple = ()
    dagger_learning_rate: float = 1e-3

    def validate(self):
        if any(isinstance(x, bool) or not isinstance(x, int) or x < 1 for x in self.dagger_epochs):
            self.bad("dagger_epochs", "a list of integers >= 1 (epochs per DAgger round; empty: no rounds)")
        if isinstance(self.dagger_learning_rate, bool) or not self.dagger_learning_rate > 0:
            self.bad("dagger_learning_rate", "a number > 0")
        for name in ("batch_size", "epochs", "max_to_keep"):
            if getattr(self, name) < 1:
                self.bad(name, "an integer >= 1")
        for name in ("checkpoint_every", "seed"):
            if getattr(self, name) < 0:
                self.bad(name, "an integer >= 0")
        if self.val_metric not in VAL_METRICS:
            self.bad("val_metric", f"one of {VAL_METRICS}")


_CLASSES = {"optim": OptimConfig, "data": DataConfig, "schedule": ScheduleConfig}


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything one training run depends on.

    Attributes:
      model: the network's config (:class:`pbjax.nets.VINConfig`, :class:`pbjax.nets.GPPNConfig`,
        or any registered one; a name or a dict of its fields is converted).
      optim: :class:`OptimConfig`.
      data: :class:`DataConfig`.
      schedule: :class:`ScheduleConfig`.
      movement: the movement model of labels, legal-move masks, the policy head and rollouts
        (:class:`pbjax.moves.MovementModel`, 4- or 8-connected: the networks are 2D; held with
        a concrete connectivity). ``unit_cost`` makes every move cost 1, so an optimal path is
        one with the fewest moves: the GPPN paper's model (its 8-connected "Moore" moves also
        cut corners, ``corner_cutting``).
      max_steps_factor: learned-planner rollout cap as a multiple of ``H + W`` (not of the
        optimal path).

    The compiled training functions depend on ``model``, ``optim`` and ``movement`` only
    (:data:`COMPILE_PARTS`).
    """

    model: ModelConfig = dataclasses.field(default_factory=VINConfig)
    optim: OptimConfig = dataclasses.field(default_factory=OptimConfig)
    data: DataConfig = dataclasses.field(default_factory=DataConfig)
    schedule: ScheduleConfig = dataclasses.field(default_factory=ScheduleConfig)
    movement: MovementModel = MOVINGAI
    max_steps_factor: float = 8.0

    COMPILE_PARTS: ClassVar[tuple] = ("model", "optim", "movement")

    def __post_init__(self):
        m = self.model
        if isinstance(m, str):
            m = config_class(m)()
        elif isinstance(m, Mapping):
            m = model_config_from_dict(m)
        if not isinstance(m, ModelConfig):
            raise TypeError(f"config field 'model': expected a network config (pbjax.nets.VINConfig, ...), got {m!r}")
        object.__setattr__(self, "model", m)
        for name, cls in _CLASSES.items():
            v = getattr(self, name)
            if isinstance(v, Mapping):
                v = cls.from_dict(v)
            if not isinstance(v, cls):
                raise TypeError(f"config field {name!r}: expected a {cls.__name__}, got {v!r}")
            object.__setattr__(self, name, v)
        try:
            mv = as_movement(self.movement, where="config field 'movement'")
        except (TypeError, ValueError) as e:
            raise ValueError(f"config field 'movement': {e}") from None
        if mv.connectivity not in (None, 4, 8):
            raise ValueError(f"config field 'movement.connectivity': got {mv.connectivity!r}; expected 4 or 8 (2D maps)")
        object.__setattr__(self, "movement", mv.resolve(2))
        v = self.max_steps_factor
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            raise ValueError(f"config field 'max_steps_factor': got {v!r}; expected a number > 0")
        self.model.check_movement(self.movement)

    @property
    def network(self) -> NetworkConfig:
        """What a planner runs of this config: the model, the movement model, the step cap."""
        return NetworkConfig(self.model, self.movement, self.max_steps_factor)

    def replace(self, **changes) -> "TrainConfig":
        """A copy with parts changed (validated): a part's value replaces it, a dict of its
        fields changes those (``cfg.replace(model=dict(k=3), schedule=dict(epochs=2))``; a
        ``model`` dict with another ``name`` starts from that network's defaults)."""
        new = {}
        for k, v in changes.items():
            cur = getattr(self, k, None) if k in PARTS else None
            if isinstance(v, Mapping) and cur is not None:
                if k == "model":
                    v = model_config_from_dict({**cur.to_dict(), **v} if v.get("name", cur.name) == cur.name else v)
                elif k == "movement":
                    v = dataclasses.replace(cur, **v)
                else:
                    v = cur.replace(**v)
            new[k] = v
        return dataclasses.replace(self, **new)

    def with_cosine_decay(self, n_maps_total: int | None = None, n_train: int | None = None) -> "TrainConfig":
        """A copy whose learning rate decays along a cosine over the whole run:
        ``optim.decay_steps`` = train steps per epoch x ``schedule.epochs``, for ``n_train``
        training maps, by default those of a dataset of ``n_maps_total`` maps (default: the
        generated one, ``data.n_maps`` per family) split by ``data.split`` as
        :func:`pbjax.train.split_indices` does."""
        d, s = self.data, self.schedule
        if n_train is None:
            n = d.n_maps * len(d.families) if n_maps_total is None else int(n_maps_total)
            n_train = int(round(d.split[0] * n))
        return self.replace(optim=dict(decay_steps=(int(n_train) // s.batch_size) * s.epochs))

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable nested dict, one entry per part (tuples become lists)."""
        return {**{p: getattr(self, p).to_dict() for p in PARTS}, "max_steps_factor": self.max_steps_factor}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | Iterable[tuple[str, Any]], *, source: str = "config") -> "TrainConfig":
        """Builds a config from a dict in any form :func:`nest_config` reads (nested, dotted
        keys, or the one-table form), rejecting unknown keys by name."""
        n = nest_config(d, where=source)
        return cls(model=model_config_from_dict(n["model"], where=source),
                   **{p: c.from_dict(n[p], where=source) for p, c in _CLASSES.items()},
                   movement=n["movement"], **({"max_steps_factor": n["max_steps_factor"]} if "max_steps_factor" in n else {}))


def _flat_keys() -> dict[str, tuple[str, str]]:
    """Each key of the one-table form -> ``(part, field)``."""
    table = dict(_RENAMED)
    table.update({f: ("model", f) for f in model_field_names()})
    for part, c in _CLASSES.items():
        table.update({f: (part, f) for f in c.field_names() if f != "name"})
    table.update({f: ("movement", f) for f in _MOVEMENT_KEYS})
    return table


def nest_config(d: Mapping[str, Any] | Iterable[tuple[str, Any]], *, where: str = "config") -> dict[str, Any]:
    """Sorts a config's entries into its parts: ``{"model": {...}, ..., "movement": {...}}``
    (and ``max_steps_factor`` when given).

    Reads, in order (a later entry wins): part tables (``"model": {"name": "vin", "k": 40}``),
    dotted keys (``"model.k": 40``) and the keys of the one-table form of older files
    (``"model": "vin"``, ``"k": 40``, ``"optimizer": "adam"``, ``"connectivity": 8``, ...).

    Raises:
      ValueError: for a key that is none of these, naming it.
    """
    table = _flat_keys()
    out: dict[str, Any] = {p: {} for p in PARTS}
    unknown = []
    for key, v in d.items() if isinstance(d, Mapping) else d:
        if key in PARTS and isinstance(v, Mapping):
            out[key].update(v)
        elif key == "max_steps_factor":
            out[key] = v
        elif "." in key and key.partition(".")[0] in PARTS:
            part, _, field = key.partition(".")
            out[part][field] = v
        elif key in table:
            part, field = table[key]
            out[part][field] = v
        else:
            unknown.append(key)
    if unknown:
        raise ValueError(f"{where}: unknown config field(s) {sorted(unknown)}; valid fields: {', '.join(sorted(table))} "
                         f"(or tables / dotted keys of the parts {', '.join(PARTS)})")
    return out


def load_config(path, **overrides) -> TrainConfig:
    """Reads a TOML (``.toml``) or JSON (``.json``) config file; ``overrides`` win (part
    tables, dotted keys written ``**{"model.k": 12}``, or one-table keys such as ``epochs=3``).

    Raises:
      FileNotFoundError: when ``path`` does not exist.
      ValueError: for a parse error, an unknown field or an invalid value (naming the file).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file {str(path)!r} not found")
    text = path.read_text()
    try:
        if path.suffix == ".toml":
            import tomllib

            d = tomllib.loads(text)
        elif path.suffix == ".json":
            d = json.loads(text)
        else:
            raise ValueError(f"{path}: config files must end in .toml or .json")
    except (ValueError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: cannot parse config: {e}") from None
    try:
        return TrainConfig.from_dict([*d.items(), *overrides.items()], source=str(path))
    except (TypeError, ValueError) as e:
        msg = str(e)
        raise ValueError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None

