"""What a run was measured on: device, dtype, package versions, core count and the XLA flags
in force (recorded by `sff-jax bench` and in a sweep's metadata)."""

import os
import platform
from importlib.metadata import PackageNotFoundError, version

import jax
import jax.numpy as jnp

PACKAGES = ("jax", "jaxlib", "diffrax", "equinox", "numpy")


def cpu_model() -> str:
    """The CPU's model name (Linux `/proc/cpuinfo`, else `platform.processor()`)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def environment() -> dict:
    """Device (kind and backend), device count, default float dtype, versions, CPU model and
    cores, and `XLA_FLAGS` (with the options `sff_jax` adds at import,
    `sff_jax._runtime.xla_flags`)."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return {"device": f"{jax.devices()[0].device_kind} ({jax.default_backend()})",
            "devices": len(jax.devices()), "dtype": str(jnp.zeros(()).dtype),
            "versions": versions, "cpu": cpu_model(), "cores": os.cpu_count(),
            "xla_flags": os.environ.get("XLA_FLAGS", "")}
