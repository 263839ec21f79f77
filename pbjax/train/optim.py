"""The optimisers a training config can name: one table, ``name -> factory``."""

from __future__ import annotations

from typing import Callable

import optax

__all__ = ["OPTIMIZERS", "make_optimizer"]

# factory(learning rate or schedule, OptimConfig) -> the optax optimiser
OPTIMIZERS: dict[str, Callable] = {
    "adam": lambda lr, o: optax.adam(lr),
    "adamw": lambda lr, o: optax.adamw(lr, weight_decay=o.weight_decay),
    "sgd": lambda lr, o: optax.sgd(lr, momentum=o.momentum or None),
    "rmsprop": lambda lr, o: optax.rmsprop(lr, momentum=o.momentum),
}


def make_optimizer(optim) -> optax.GradientTransformation:
    """The optax optimiser of an :class:`pbjax.train.config.OptimConfig`: ``OPTIMIZERS[name]``
    behind a global-norm clip when ``grad_clip > 0``, with a cosine learning-rate decay to 0
    over ``decay_steps`` when that is > 0."""
    lr = optax.cosine_decay_schedule(optim.learning_rate, optim.decay_steps) if optim.decay_steps else optim.learning_rate
    tx = OPTIMIZERS[optim.name](lr, optim)
    return optax.chain(optax.clip_by_global_norm(optim.grad_clip), tx) if optim.grad_clip > 0 else tx
