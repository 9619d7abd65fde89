"""Shared helpers of the benchmark scripts: arguments, the environment line, and timing with
compile apart from the timed repeats."""

import argparse
import os
import statistics
import time

import jax
import jax.numpy as jnp


def time_call(fn, *args, repeats: int, compile_first: bool = True):
    """(first-call s, median s, min s, max s) of `fn(*args)`, each call blocked until ready.
    With `compile_first`, the first call (trace + compile + run) is timed apart."""
    compile_s = float("nan")
    if compile_first:
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        compile_s = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t0)
    return compile_s, statistics.median(runs), min(runs), max(runs)


def time_compiled(fn, *args, repeats: int):
    """(compile s, median s, min s, max s): `fn` (a jitted function) is compiled ahead of
    time (`lower(...).compile()`, so compile time excludes any run), then timed."""
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    return (compile_s, *time_call(compiled, *args, repeats=repeats, compile_first=False)[1:])


def repeats_and_batch(doc: str) -> argparse.Namespace:
    """`--repeats` (default 5) and `--batch` (default 16), then the device/dtype line."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batch", type=int, default=16)
    args = parser.parse_args()
    print(f"device {jax.devices()[0].device_kind} ({jax.default_backend()}), "
          f"dtype {jnp.zeros(()).dtype}, jax {jax.__version__}, cores {os.cpu_count()}")
    return args
