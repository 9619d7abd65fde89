"""Test configuration: float64 everywhere (importing sff_jax turns it on; checked here), and
one persistent compilation cache shared by every process of this run.

The suite runs in two pytest-xdist workers, and the notebooks and a few CLI checks run in
processes of their own; many of them compile the same solver programs (the thesis presets at
N = 2000, say). The controlling process makes one fresh cache directory before any worker or
kernel starts (they inherit `JAX_COMPILATION_CACHE_DIR`) and deletes it at the end, so a run
never reads programs compiled by an earlier one. A `JAX_COMPILATION_CACHE_DIR` you set yourself
is used as it is and left in place.
"""

import os
import shutil
import tempfile

_IS_WORKER = "PYTEST_XDIST_WORKER" in os.environ
_OWN_CACHE = None
if not _IS_WORKER and not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    _OWN_CACHE = tempfile.mkdtemp(prefix="sff_jax_test_xla_cache_")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _OWN_CACHE

import jax  # noqa: E402  (after the cache directory is in the environment)
import pytest  # noqa: E402

import sff_jax  # noqa: E402, F401  (enables jax_enable_x64)


@pytest.fixture(autouse=True, scope="session")
def _float64():
    assert jax.config.jax_enable_x64, "sff_jax must run in float64"
    yield


def pytest_unconfigure(config):
    if _OWN_CACHE is not None:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)
