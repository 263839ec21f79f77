"""Loading the package's compiled CPU kernels (XLA FFI handlers built by ``pip install``)."""

from __future__ import annotations

import functools
import importlib
import warnings

import jax
import jaxlib


def _version(v: str) -> tuple:
    """``"0.10.2"`` -> ``(0, 10, 2)``; anything unparsable -> ``()`` (compares as oldest)."""
    try:
        return tuple(int(x) for x in v.split(".")[:3])
    except ValueError:
        return ()


@functools.lru_cache(maxsize=None)
def load(module: str, who: str, fallback: str, what: str = "kernel") -> bool:
    """Imports extension ``module`` and registers its FFI targets for the CPU, once; whether
    that worked.

    Where it does not (the extension failed to build or import, or this JAX has no
    ``jax.ffi``), warns once, naming ``who``, the ``what`` that is missing and what runs
    instead (``fallback``), and returns False. Warns too when the extension was built against a newer jaxlib than the running one.
    """
    try:
        ext = importlib.import_module(module)
        for name, capsule in ext.registrations().items():
            jax.ffi.register_ffi_target(name, capsule, platform="cpu")
    except (ImportError, AttributeError) as e:
        warnings.warn(
            f"{who}: the compiled {what} is not available ({e}); {fallback}. Reinstall pbjax with a "
            "C++17 compiler (pip install -e .) to build it.",
            RuntimeWarning,
            stacklevel=3,
        )
        return False
    built, running = getattr(ext, "jaxlib_version", "unknown"), getattr(jaxlib, "__version__", "unknown")
    if _version(built) > _version(running):
        warnings.warn(
            f"{who}: the compiled {what} was built against jaxlib {built} but jaxlib {running} is "
            "running; if it fails, reinstall pbjax (pip install -e .) to rebuild it.",
            RuntimeWarning,
            stacklevel=3,
        )
    return True


@functools.lru_cache(maxsize=None)
def cpu_only() -> bool:
    """Whether the CPU is JAX's only backend in this process."""
    try:
        from jax.extend import backend

        return set(backend.backends()) == {"cpu"}
    except Exception:  # an older JAX without jax.extend.backend
        return False
