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


def time_compiled(fn, *args, repeats: int):
    """(compile s, median s, min s, max s): `fn` (a jitted function) is compiled ahead of
    time (`lower(...).compile()`, so compile time excludes any run), then timed."""
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    return (compile_s, *time_call(compiled, *args, repeats=repeats, compile_first=False)[1:])
