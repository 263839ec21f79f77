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
