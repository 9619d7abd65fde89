"""Shared timing helper of the benchmark scripts: compile apart, then the timed repeats."""

import statistics
import time

import jax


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
