"""Notebook harness: every notebook in notebooks/ runs top to bottom without an error.

The notebooks are stored without outputs, so every table and figure a reader sees comes from
running the code on main (here, and in CI); their cells assert the claims their prose makes,
and the numbers the prose states are recomputed by tests/test_thesis_tables.py. Later
notebooks plug in by being added to the folder. Set SFF_JAX_SKIP_NOTEBOOKS=1 to skip them
locally; CI runs them.
"""

import os
from pathlib import Path

import nbformat
import pytest
from conftest import run_bound_xla_flags
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))

RUN_BOUND = {"02_lqr_sdre", "04_sweeps", "06_lqr_nn"}
"""Notebooks whose time is spent running compiled code (SDREs re-solving a CARE every step,
sweeps, the chapter-8 closed loops) rather than compiling it: their kernels get the shipped
optimisation level, without the suite's level 0 (tests/conftest.py), which would slow them 2–5×
here (the suite's older fused-kernel emitters still apply). 03 and 05 run SDREs and an Adam loop
too, and run faster with the shipped flags alone (146 s / 135 s, 132 s / 113 s), but not in the
suite, where two workers compile at once (level 0: 153 s, 119 s; shipped: 158 s, 138 s): they
keep level 0."""

KERNEL_ENV = {"04_sweeps": {"SFF_JAX_STUDY_SAMPLES": "16"},
              "06_lqr_nn": {"SFF_JAX_LQRNN_SAMPLES": "2"},
              "09_guidance": {"SFF_JAX_GUIDE_RUNS": "8", "SFF_JAX_GUIDE_STEPS": "3"}}
"""The size knobs the notebooks document, turned down for the suite: its run checks that every
cell executes and that the claims the cells assert hold; the Monte-Carlo populations a reader
runs by default (64 scenarios in 04, 6 draws in 06, 32 runs and 8 Adam steps in 09) cost
minutes here and check nothing more."""


@pytest.mark.notebook
@pytest.mark.skipif(os.environ.get("SFF_JAX_SKIP_NOTEBOOKS") == "1",
                    reason="SFF_JAX_SKIP_NOTEBOOKS=1")
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, monkeypatch, tmp_path):
    for name, value in KERNEL_ENV.get(path.stem, {}).items():
        monkeypatch.setenv(name, value)  # the kernel inherits the environment
    # the sweep directories 04 and 06 make with `tempfile.mkdtemp` go where pytest cleans up
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=900, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    flags = os.environ.get("XLA_FLAGS")
    if path.stem in RUN_BOUND and flags is not None:  # the kernel inherits the environment
        os.environ["XLA_FLAGS"] = run_bound_xla_flags(flags)
    try:
        client.execute()
    finally:
        if flags is not None:
            os.environ["XLA_FLAGS"] = flags
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    stale = [i for i, c in enumerate(nb.cells)
             if c.cell_type == "code" and (c.get("outputs") or c.get("execution_count"))]
    assert not stale, f"{path.name}: cells {stale} carry outputs; clear them before committing"


def test_there_is_a_notebook_to_run():
    assert any(p.name == "01_dynamics.ipynb" for p in NOTEBOOKS)
