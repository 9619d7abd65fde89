"""The Python on the docs pages runs as pasted: each page's ```python blocks, in order, as one
script in a fresh process (the blocks of a page build on each other, as a reader pastes them). A
page whose Python reads a sweep directory first runs the page's own `sff-jax sweep` command.
Blocks that include a file (`--8<--`) are left out: the included examples are tested on their
own (tests/test_user_model.py)."""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_bound_xla_flags

DOCS = Path(__file__).resolve().parents[1] / "docs"
BLOCK = re.compile(r"^```(python|bash)\n(.*?)^```", re.S | re.M)
RUN_BOUND = {"methods/sdre.md"}
"""Pages whose Python spends its time running (infinite-time SDREs re-solve a CARE every step):
run at the shipped optimisation level, not the suite's level 0 (tests/conftest.py; the suite's
older fused-kernel emitters still apply): 24 s against 59 s."""


def _blocks(page: Path, kind: str) -> list[str]:
    return [body for k, body in BLOCK.findall(page.read_text(encoding="utf-8")) if k == kind]


PAGES = sorted(str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")
               if any("--8<--" not in b for b in _blocks(p, "python")))


def _sweep_command(page: Path) -> list[str] | None:
    """The page's first `sff-jax sweep` command, as argv (None if it has none)."""
    for body in _blocks(page, "bash"):
        command = body.replace("\\\n", " ").strip().splitlines()[0]
        if command.startswith("sff-jax sweep"):
            return shlex.split(command)[1:]
    return None


def test_the_pages_with_python_are_found():
    assert {"getting-started.md", "gradients.md", "sweeps.md", "user-models.md",
            "methods/mpsp.md", "methods/gmpsp.md"} <= set(PAGES)


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES)
def test_the_python_on_a_docs_page_runs_as_pasted(page, tmp_path):
    path = DOCS / page
    script = "\n".join(b for b in _blocks(path, "python") if "--8<--" not in b)
    if (argv := _sweep_command(path)) is not None:
        done = subprocess.run([sys.executable, "-m", "sff_jax", *argv, "--quiet"],
                              cwd=tmp_path, capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, done.stderr[-3000:]
    env = dict(os.environ, MPLBACKEND="Agg")
    if page in RUN_BOUND:
        env["XLA_FLAGS"] = run_bound_xla_flags()
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, timeout=900, env=env)
    assert done.returncode == 0, f"{page}:\n{done.stderr[-3000:]}"

