"""Provenance records for results files (the OMPL benchmark-log standard) and atomic writes."""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import socket
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any, Optional

import jax

from pbjax.fileio import atomic_write_text

__all__ = ["provenance", "git_commit", "write_json"]


def _version(dist: str) -> Optional[str]:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def git_commit(path: Optional[Path] = None) -> dict:
    """``{"commit": sha or None, "dirty": bool or None}`` of the pbjax source checkout."""
    path = Path(path or Path(__file__).resolve().parents[2])
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=path, capture_output=True, text=True, timeout=10)
        if sha.returncode != 0:
            return {"commit": None, "dirty": None}
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=path, capture_output=True, text=True, timeout=10
        )
        return {"commit": sha.stdout.strip(), "dirty": bool(status.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def _cpu() -> str:
    info = Path("/proc/cpuinfo")  # Linux; elsewhere platform's (coarser) answer
    lines = info.read_text().splitlines() if info.is_file() else []
    for line in lines:
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def provenance(*, seeds: Any = None, generator: Any = None, extra: Optional[dict] = None) -> dict:
    """Everything needed to say where a results file came from.

    Args:
      seeds: the PRNG seed(s) of the run.
      generator: the map generator / loader settings (family, n, shape, files, ...).
      extra: further JSON-able entries (planner options, chunk size, limits, ...).

    Returns:
      A JSON-able dict: pbjax version and git commit, jax / jaxlib / ompl / numpy versions,
      devices, host, CPU, seeds, generator settings and the UTC date.
    """
    import pbjax

    devices = jax.devices()
    rec = {
        "pbjax_version": pbjax.__version__,
        "git": git_commit(),
        "versions": {
            "python": platform.python_version(),
            "jax": jax.__version__,
            "jaxlib": _version("jaxlib"),
            "ompl": _version("ompl"),
            "numpy": _version("numpy"),
            "pandas": _version("pandas"),
        },
        "device": {
            "platform": devices[0].platform,
            "kind": devices[0].device_kind,
            "count": len(devices),
            "devices": [str(d) for d in devices],
            "process_count": jax.process_count(),
        },
        "host": {"hostname": socket.gethostname(), "cpu": _cpu(), "cpu_count": os.cpu_count(), "os": platform.platform()},
        "seeds": seeds,
        "generator": generator,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    if extra:
        rec.update(extra)
    return rec


def write_json(path, obj) -> Path:
    """Atomic JSON write (``default=str`` for numpy scalars, paths, ...)."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")
