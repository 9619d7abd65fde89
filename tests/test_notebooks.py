"""Notebook harness: every notebook in notebooks/ runs top to bottom without an error.

Later notebooks plug in by being added to the folder. Set SFF_JAX_SKIP_NOTEBOOKS=1 to skip them
locally; CI runs them.
"""

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


@pytest.mark.notebook
@pytest.mark.skipif(os.environ.get("SFF_JAX_SKIP_NOTEBOOKS") == "1",
                    reason="SFF_JAX_SKIP_NOTEBOOKS=1")
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path):
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=900, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors


def test_there_is_a_notebook_to_run():
    assert any(p.name == "01_dynamics.ipynb" for p in NOTEBOOKS)
