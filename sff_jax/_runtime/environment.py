"""What a run was measured on: device, dtype, package versions, core count and the XLA flags
in force (recorded by `sff-jax bench` and in a sweep's metadata)."""

import os
from importlib.metadata import PackageNotFoundError, version

import jax
import jax.numpy as jnp

PACKAGES = ("jax", "jaxlib", "diffrax", "equinox", "numpy")


def environment() -> dict:
    """Device (kind and backend), device count, default float dtype, versions, CPU cores, and
    `XLA_FLAGS` (with the options `sff_jax` adds at import, `sff_jax._runtime.xla_flags`)."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return {"device": f"{jax.devices()[0].device_kind} ({jax.default_backend()})",
            "devices": len(jax.devices()), "dtype": str(jnp.zeros(()).dtype),
            "versions": versions, "cores": os.cpu_count(),
            "xla_flags": os.environ.get("XLA_FLAGS", "")}
