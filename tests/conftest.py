import contextlib
import os
import shutil
import tempfile

# Tests run on the CPU; keep XLA from grabbing every core for one compile.
os.environ.setdefault("JAX_PLATFORMS", "cpu")

# One persistent XLA compilation cache, shared by the xdist workers and by the subprocesses the
# CLI tests start (they inherit the environment): most of the suite's time is compiling small
# kernels. By default the cache is kept between runs in the user's cache folder
# (~/.cache/pbjax/test-xla-<jaxlib version>; past 2 GB the oldest entries go at the end of a
# run, down to 1 GB), so a
# run after a change recompiles only the kernels whose program changed: XLA keys an entry by the
# whole compiled program, the compile options and the jaxlib version, so a kept entry is never
# stale. PBJAX_TEST_JAX_CACHE=fresh gives a run its own empty folder, removed at the end (what a
# fresh machine sees); PBJAX_TEST_JAX_CACHE=<folder> uses that folder.
_SETTING = os.environ.get("PBJAX_TEST_JAX_CACHE", "")
_OWN_CACHE = _SETTING == "fresh"
if _OWN_CACHE:
    os.environ["PBJAX_TEST_JAX_CACHE"] = tempfile.mkdtemp(prefix="pbjax-test-xla-")
elif not _SETTING:
    from importlib.metadata import version as _version

    _base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    os.environ["PBJAX_TEST_JAX_CACHE"] = os.path.join(_base, "pbjax", f"test-xla-{_version('jaxlib')}")
    os.makedirs(os.environ["PBJAX_TEST_JAX_CACHE"], exist_ok=True)
_CACHE = os.environ["PBJAX_TEST_JAX_CACHE"]
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _CACHE)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

# Compile at LLVM -O1 rather than XLA's default -O2: about 60 % of the suite's CPU time is
# compiling small kernels that then run for milliseconds, and -O1 compiles them 2-5x faster
# (the suite runs in about 80 % of the time). XLA builds the same HLO at either level: maps,
# VIN / GPPN logits, eight planners' paths and their metrics on 16 house maps came out
# bit-identical at both, apart from one sPRM path deviation in the last float32 bit. Set
# PBJAX_TEST_XLA_OPT=default to test at the default level.
if os.environ.get("PBJAX_TEST_XLA_OPT", "1") != "default" and "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=1").strip()

import pytest  # noqa: E402

from pbjax.data import data_dir  # noqa: E402


def _prune(folder: str, high: int = 2 << 30, low: int = 1 << 30) -> None:
    """Deletes the oldest files of ``folder`` (by modification time) down to ``low`` bytes once
    it holds more than ``high``."""
    files = [(e.stat().st_mtime, e.stat().st_size, e.path) for e in os.scandir(folder) if e.is_file()]
    total = sum(size for _, size, _ in files)
    if total <= high:
        return
    for _, size, path in sorted(files):
        if total <= low:
            break
        with contextlib.suppress(FileNotFoundError):  # another run pruned it first: already gone
            os.remove(path)
        total -= size


def pytest_sessionfinish(session, exitstatus):
    """The run's first process removes the cache folder it made (PBJAX_TEST_JAX_CACHE=fresh)
    or keeps the kept one under 2 GB."""
    if hasattr(session.config, "workerinput"):
        return  # an xdist worker: the controller does this once
    if _OWN_CACHE:
        shutil.rmtree(_CACHE, ignore_errors=True)
    elif os.path.isdir(_CACHE):
        _prune(_CACHE)


@pytest.fixture(scope="session")
def data():
    """The shared external data folder (../shared/data or $PBJAX_DATA); the tests need it."""
    return data_dir(required=True)
