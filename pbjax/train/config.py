"""The training configuration: one frozen, validated dataclass per run.

A config is written as TOML or JSON (a flat table of the fields below) and read with
:func:`load_config`; every field is checked on construction and a wrong one raises a
``ValueError`` naming the field, its value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

__all__ = ["TrainConfig", "load_config", "MODELS", "OPTIMIZERS", "VAL_METRICS"]

MODELS = ("vin", "gppn")
OPTIMIZERS = ("adam", "adamw", "sgd", "rmsprop")
VAL_METRICS = ("accuracy", "loss")
VIN_INITS = ("bellman", "shift", "random")  # pbjax.nets.vin.INITS (kept light: no jax import here)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of one training run.

    Attributes:
      model: ``"vin"`` or ``"gppn"``.
      k: recurrence iterations of the network.
      channels: VIN ``h`` channels / GPPN hidden channels.
      q_channels: VIN ``q`` channels (ignored by GPPN).
      kernel: VIN ``q`` kernel / GPPN recurrence kernel ``F`` (odd).
      vin_init: VIN initialisation, one of ``pbjax.nets.vin.INITS`` (``"bellman"``: the value
        iteration structure including the rewards, walls cost ``wall_cost``; ``"shift"``:
        the structure without the rewards, this library's default before; ``"random"``: the
        textbook start; see ``pbjax.nets.VIN``). It only sets the initialisation, so it is
        not part of the architecture that ``init_from`` checks (ignored by GPPN).
      lstm_inputs: GPPN recurrence-conv channels, the LSTM's input (the paper: 1; ignored by
        VIN).
      policy_kernel: GPPN policy-head conv side, odd (the paper: 1, per cell; 3 also reads
        the neighbouring cells; ignored by VIN).
      forget_bias: GPPN initial bias of the LSTM forget gate (1: cells start out keeping their
        state; 0 is the value this library used before; ignored by VIN). It only sets the
        initialisation, so it is not part of the architecture that ``init_from`` checks.
      goal_every_step: GPPN recurrence conv also reads the goal at every step (the paper's
        does not; ignored by VIN).
      value_head: GPPN move logits from a learned cost to go read from each cell's LSTM state
        ``[h, c]``: the greedy step ``-(beta * |a| + d(s + a))`` (``pbjax.nets.GPPN``), in
        place of the policy conv (``policy_kernel`` must be 1; gppn only).
      mask_blocked: GPPN blocked cells hold a zero LSTM state at every step, so nothing
        passes through walls (``pbjax.nets.GPPN``; gppn only).
      goal_step: a legal move into the goal wins at every cell next to it (always optimal
        under the movement model; ``pbjax.nets.common.take_goal_step``). It has no
        parameters, so it is not part of the architecture that ``init_from`` checks: a model
        trained without it may go on with it. A GPPN's learned cost to go can put the goal
        above its neighbours: on 28x28 uniform maps whose goal has a single legal move into
        it, every path of such a model looped beside the goal (11 of the 14 such maps among
        300, and no other map failed).
      legal_reads: GPPN recurrence conv reads a diagonal neighbour only through a legal move
        (no corner cut; ``pbjax.nets.GPPN``): gppn only, with ``kernel`` 3, ``mask_blocked``
        and ``corner_cutting`` False. No parameters, so not part of the architecture that
        ``init_from`` checks.
      deep_every: GPPN deep supervision: 0 off; n > 0 also scores the policy after every n-th
        recurrence step before ``k`` (the mean of those losses is added to the final one). At
        step ``s`` only the cells within cost ``deep_speed * s`` of the goal are scored, so the
        recurrence learns to settle cells outward from the goal, as a wavefront, and to keep
        them settled. A training setting: it does not change the architecture. The history's
        train loss then includes the intermediate terms; validation scores the final step.
      deep_speed: cost-to-goal added to the scored disc per step (> 0). It cannot usefully
        exceed the recurrence's reach, ``(kernel - 1) / 2`` cells per step.
      connectivity: 4 or 8 moves (labels, masks and the policy head).
      corner_cutting: movement model of labels and rollouts.
      unit_cost: every move costs 1, so an optimal path is one with the fewest moves: the
        movement model of the GPPN paper's results (its 8-connected "Moore" moves also cut
        corners, ``corner_cutting`` True). False (default): a move costs its Euclidean
        length, MovingAI's model. Labels, rollout optimality and a GPPN value head's step
        costs follow it.
      optimizer: one of ``adam, adamw, sgd, rmsprop``.
      learning_rate: > 0.
      decay_steps: 0 keeps ``learning_rate`` constant; > 0 decays it along a cosine to 0 over
        this many steps (then stays at 0). Learned costs must be precise for far cells, where
        routes of nearly equal length compete, and a decaying rate sharpens them.
      weight_decay: >= 0 (adamw only; must be 0 otherwise).
      momentum: sgd momentum in [0, 1).
      grad_clip: global-norm clip; 0 disables it.
      batch_size: maps per step.
      epochs: passes over the training split.
      seed: seeds the split, the initialisation and the batch order.
      split: train / validation / test fractions (sum 1).
      val_metric: ``"accuracy"`` (higher is better) or ``"loss"`` (lower is better) keeps
        the best model.
      checkpoint_every: also checkpoint every this many steps (0: only at epoch ends).
      max_to_keep: checkpoints kept (the best model is kept separately).
      dataset: path of a saved dataset (``.npz``); empty to generate one from the fields below.
      families: map families to generate (``pbjax.maps.generate``).
      n_maps: maps per family to generate.
      shape: generated map shape ``(H, W)``.
      max_steps_factor: learned-planner rollout cap as a multiple of ``H + W`` (not of the
        optimal path).
      init_from: a saved model (a :func:`pbjax.train.save_model` folder or a training
        workdir) whose parameters start this run instead of a random initialisation: fine-
        tuning, or a curriculum from small maps to large ones. Its architecture (model,
        channels, q_channels, kernel, lstm_inputs, policy_kernel, goal_every_step,
        value_head, mask_blocked, connectivity) must match;
        ``k`` and ``shape`` may differ.
    """

    model: str = "vin"
    k: int = 40
    channels: int = 150
    q_channels: int = 10
    kernel: int = 3
    vin_init: str = "bellman"
    lstm_inputs: int = 1
    policy_kernel: int = 1
    forget_bias: float = 1.0
    goal_every_step: bool = False
    value_head: bool = False
    mask_blocked: bool = False
    goal_step: bool = False
    legal_reads: bool = False
    deep_every: int = 0
    deep_speed: float = 2.0
    connectivity: int = 8
    corner_cutting: bool = False
    unit_cost: bool = False
    optimizer: str = "adam"
    learning_rate: float = 1e-3
    decay_steps: int = 0
    weight_decay: float = 0.0
    momentum: float = 0.0
    grad_clip: float = 1.0
    batch_size: int = 32
    epochs: int = 10
    seed: int = 0
    split: tuple = (0.6, 0.2, 0.2)
    val_metric: str = "accuracy"
    checkpoint_every: int = 0
    max_to_keep: int = 2
    dataset: str = ""
    families: tuple = ("uniform",)
    n_maps: int = 1000
    shape: tuple = (64, 64)
    max_steps_factor: float = 8.0
    init_from: str = ""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type == "tuple" and isinstance(v, list):
                object.__setattr__(self, f.name, tuple(v))
        self._validate()

    def _validate(self):
        def bad(name, allowed):
            raise ValueError(f"config field {name!r}: got {getattr(self, name)!r}; expected {allowed}")

        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            want = {"int": int, "float": (int, float), "bool": bool, "str": str, "tuple": tuple}[f.type]
            if f.type in ("int", "float") and isinstance(v, bool) or not isinstance(v, want):
                bad(f.name, f"a value of type {f.type}")
        if self.model not in MODELS:
            bad("model", f"one of {MODELS}")
        if self.optimizer not in OPTIMIZERS:
            bad("optimizer", f"one of {OPTIMIZERS}")
        if self.val_metric not in VAL_METRICS:
            bad("val_metric", f"one of {VAL_METRICS}")
        if self.connectivity not in (4, 8):
            bad("connectivity", "4 or 8 (2D maps)")
        for name in ("k", "channels", "q_channels", "lstm_inputs", "batch_size", "epochs", "max_to_keep", "n_maps"):
            if getattr(self, name) < 1:
                bad(name, "an integer >= 1")
        for name in ("kernel", "policy_kernel"):
            if getattr(self, name) < 1 or getattr(self, name) % 2 == 0:
                bad(name, "a positive odd integer")
        if not self.learning_rate > 0:
            bad("learning_rate", "a number > 0")
        if self.weight_decay < 0 or (self.weight_decay > 0 and self.optimizer != "adamw"):
            bad("weight_decay", ">= 0, and > 0 only with optimizer 'adamw'")
        if not 0 <= self.momentum < 1:
            bad("momentum", "a number in [0, 1)")
        if self.grad_clip < 0:
            bad("grad_clip", "a number >= 0 (0 disables clipping)")
        if self.decay_steps < 0:
            bad("decay_steps", "an integer >= 0 (0: constant learning rate)")
        if self.checkpoint_every < 0 or self.seed < 0:
            bad("checkpoint_every" if self.checkpoint_every < 0 else "seed", "an integer >= 0")
        if len(self.split) != 3 or any(not isinstance(x, (int, float)) or x < 0 for x in self.split) or abs(sum(self.split) - 1) > 1e-6:
            bad("split", "three non-negative fractions (train, validation, test) summing to 1")
        if self.split[0] == 0 or self.split[1] == 0:
            bad("split", "non-zero train and validation fractions")
        if len(self.shape) != 2 or any(not isinstance(x, int) or x < 2 for x in self.shape):
            bad("shape", "two integers >= 2, (H, W)")
        if not self.families or any(not isinstance(x, str) for x in self.families):
            bad("families", "a non-empty list of family names")
        if self.value_head and (self.model != "gppn" or self.policy_kernel != 1):
            bad("value_head", "False, or True for model 'gppn' with policy_kernel 1 (it replaces the policy head)")
        if self.mask_blocked and self.model != "gppn":
            bad("mask_blocked", "False, or True for model 'gppn'")
        if self.legal_reads and (self.model != "gppn" or self.kernel != 3 or not self.mask_blocked or self.corner_cutting):
            bad("legal_reads", "False, or True for model 'gppn' with kernel 3, mask_blocked True and corner_cutting False")
        if self.vin_init not in VIN_INITS:
            bad("vin_init", f"one of {', '.join(map(repr, VIN_INITS))}")
        if not math.isfinite(self.forget_bias):
            bad("forget_bias", "a finite number")
        if self.deep_every < 0 or (self.deep_every and (self.model != "gppn" or self.deep_every >= self.k)):
            bad("deep_every", f"0 (off), or for model 'gppn' an integer in 1..k-1 (k={self.k})")
        if not (self.deep_speed > 0 and math.isfinite(self.deep_speed)):
            bad("deep_speed", "a finite number > 0")
        if not self.max_steps_factor > 0:
            bad("max_steps_factor", "a number > 0")

    def replace(self, **kw) -> "TrainConfig":
        """A copy with fields changed (validated)."""
        return dataclasses.replace(self, **kw)

    def with_cosine_decay(self, n_maps_total: int | None = None) -> "TrainConfig":
        """A copy whose learning rate decays along a cosine over the whole run: ``decay_steps``
        = train steps per epoch x ``epochs``, for a dataset of ``n_maps_total`` maps (default:
        the generated one, ``n_maps`` per family) split by ``split`` as
        :func:`pbjax.train.split_indices` does."""
        n = self.n_maps * len(self.families) if n_maps_total is None else int(n_maps_total)
        return self.replace(decay_steps=(int(round(self.split[0] * n)) // self.batch_size) * self.epochs)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, source: str = "config") -> "TrainConfig":
        """Builds a config from a flat dict, rejecting unknown keys by name."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"{source}: unknown config field(s) {unknown}; valid fields: {', '.join(sorted(names))}")
        return cls(**d)


def load_config(path, **overrides) -> TrainConfig:
    """Reads a TOML (``.toml``) or JSON (``.json``) config file; ``overrides`` win.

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
    d.update(overrides)
    try:
        return TrainConfig.from_dict(d, source=str(path))
    except (TypeError, ValueError) as e:
        msg = str(e)
        raise ValueError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
