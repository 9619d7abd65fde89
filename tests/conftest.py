"""Test configuration: float64 everywhere (importing sff_jax turns it on; checked here)."""

import jax
import pytest

import sff_jax  # noqa: F401  (enables jax_enable_x64)


@pytest.fixture(autouse=True, scope="session")
def _float64():
    assert jax.config.jax_enable_x64, "sff_jax must run in float64"
    yield
