"""`traced_once`: a model kernel that a solver's trace builds once per argument shape.

A solver's program calls its model's vector field many times over: every RK stage loop, the
sensitivities' Jacobians, the truth re-simulation, each guided re-plan. Written as plain JAX,
every one of those calls re-runs the field's Python, and under `vmap` each of its `jax.numpy`
operations goes through a batching rule of its own: tracing, not XLA, was most of the compile
time of a guided flight. Wrapped in `jax.jit`, the kernel is one call in the program; JAX traces
and batches its body once per argument shape and transformation and reuses it, and XLA inlines
the calls before it optimises, so the compiled program and its arithmetic are the same, bit for
bit (tests/test_compile_cache.py; measurements in docs/performance.md, a first solve's compile).
"""

from collections.abc import Callable
from typing import TypeVar

import jax

F = TypeVar("F", bound=Callable)


def traced_once(fn: F) -> F:
    """`fn` under `jax.jit` (which keeps its name, docstring and signature, `__wrapped__`)."""
    return jax.jit(fn)
