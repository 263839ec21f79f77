"""The example notebooks execute: every cell of notebooks/*.ipynb runs without error.

The notebook reads the committed results under experiments/results/ and runs a small
benchmark live; a cell that raises (or its own asserts) fails the test.
"""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs_every_cell(path):
    nbformat = pytest.importorskip("nbformat", reason="needs nbformat: pip install -e '.[dev]'")
    nbclient = pytest.importorskip("nbclient", reason="needs nbclient and ipykernel: pip install -e '.[dev]'")
    pytest.importorskip("ipykernel", reason="needs ipykernel: pip install -e '.[dev]'")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    codes = [c for c in nb.cells if c.cell_type == "code"]
    assert codes and all(c.get("execution_count") for c in codes)
    errors = [o for c in codes for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, errors
    images = [o for c in codes for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) >= 3  # the bar, violin and map pictures were drawn


def test_there_is_a_notebook():
    assert (ROOT / "notebooks" / "explore.ipynb") in NOTEBOOKS
