import os

# Tests run on the CPU; keep XLA from grabbing every core for one compile.
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import pytest  # noqa: E402

from pbjax.data import data_dir  # noqa: E402


@pytest.fixture(scope="session")
def data():
    """The shared external data folder (../shared/data or $PBJAX_DATA); the tests need it."""
    return data_dir(required=True)
