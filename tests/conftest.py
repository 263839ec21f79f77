import os
import shutil
import tempfile

# Tests run on the CPU; keep XLA from grabbing every core for one compile.
os.environ.setdefault("JAX_PLATFORMS", "cpu")

# One persistent XLA compilation cache per test run, shared by the xdist workers and by the
# subprocesses the CLI tests start (they inherit the environment): most of the suite's time is
# compiling the same small kernels in several processes. The first process of a run (the xdist
# controller) makes an empty folder and removes it at the end, so a run never reuses an old
# compile; set PBJAX_TEST_JAX_CACHE to a folder of your own to keep one between runs.
_OWN_CACHE = "PBJAX_TEST_JAX_CACHE" not in os.environ
if _OWN_CACHE:
    os.environ["PBJAX_TEST_JAX_CACHE"] = tempfile.mkdtemp(prefix="pbjax-test-xla-")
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


def pytest_sessionfinish(session, exitstatus):
    """The process that made the run's cache folder removes it."""
    if _OWN_CACHE:
        shutil.rmtree(_CACHE, ignore_errors=True)


@pytest.fixture(scope="session")
def data():
    """The shared external data folder (../shared/data or $PBJAX_DATA); the tests need it."""
    return data_dir(required=True)
