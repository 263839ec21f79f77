"""Argument checks shared by the map families and :func:`pbjax.maps.generate`.

Each raises ``ValueError`` / ``TypeError`` naming the argument, so a bad call fails at entry
with a message the caller can act on, before anything is traced.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

DEFAULT_SHAPE = (64, 64)


def check_shape(shape) -> tuple:
    """``shape`` as a tuple of 2 or 3 positive ints."""
    try:
        s = tuple(int(x) for x in shape)
    except TypeError:
        raise ValueError(f"shape: expected a tuple of 2 or 3 positive ints, got {shape!r}") from None
    if len(s) not in (2, 3) or min(s) < 1:
        raise ValueError(f"shape: expected a tuple of 2 or 3 positive ints, got {shape!r}")
    return s


def check_key(key) -> None:
    """Accepts one typed key (``jax.random.key``) or one legacy ``uint32[2]`` key."""
    dtype = getattr(key, "dtype", None)
    if dtype is not None and jnp.issubdtype(dtype, jax.dtypes.prng_key):
        if key.ndim == 0:
            return
    elif dtype is not None and key.shape == (2,) and np.dtype(dtype) == np.uint32:
        return
    raise TypeError(f"key: expected one PRNG key such as jax.random.key(0), got {type(key).__name__} {getattr(key, 'shape', '')}")


def check_range(name: str, value, *, lo: float | None = None, hi: float | None = None, integer=False) -> tuple:
    """A ``(low, high)`` pair with ``lo <= low <= high <= hi``, as ints or floats."""
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a (low, high) pair, got {value!r}") from None
    if integer and (int(a) != a or int(b) != b):
        raise ValueError(f"{name}: expected integers, got {value!r}")
    if a > b or (lo is not None and a < lo) or (hi is not None and b > hi):
        raise ValueError(f"{name}: expected low <= high within [{lo}, {hi}], got {value!r}")
    return (int(a), int(b)) if integer else (float(a), float(b))


def count_range(name: str, fill, n_cells: int) -> tuple[int, int]:
    """Blocked-cell counts allowed by a fill-rate range on ``n_cells`` cells."""
    lo, hi = check_range(name, fill, lo=0.0, hi=1.0)
    kmin, kmax = math.ceil(lo * n_cells - 1e-9), math.floor(hi * n_cells + 1e-9)
    if kmin > kmax:
        raise ValueError(f"{name}: the range {fill!r} holds no whole number of blocked cells on {n_cells} cells")
    return kmin, kmax


def hashable(v):
    """Lists (nested) as tuples, so family options can be static jit arguments and cache keys."""
    if isinstance(v, (list, tuple)):
        return tuple(hashable(x) for x in v)
    return v
