"""JAX's persistent compilation cache, on by default for every process that imports `sff_jax`.

Every solver is one XLA program per (method, model, N, batch); compiling it takes 3–10 s on a
2-core CPU, more than most single solves take to run. JAX can keep compiled programs on disk,
keyed by the program, the JAX/XLA versions and the flags, so a second process that builds the
same program loads it instead (a fraction of a second). The solvers are written so their
programs can be stored: no host callbacks inside them (see `Integrator.solve_interval`). An
eager solve's programs are also kept whole, untraced (`sff_jax._runtime.program_store`).

`import sff_jax` turns the cache on (`default_compilation_cache`, JAX-free: before JAX is
imported it only sets `JAX_COMPILATION_CACHE_DIR`); `enable_compilation_cache()` turns it on
for a directory of your choice, and the CLI calls it for every command except `bench` (which
measures compile time and so runs with the cache off). Where the cache lives:
`JAX_COMPILATION_CACHE_DIR` if you set it (JAX reads it itself; yours wins), else
`SFF_JAX_CACHE_DIR`, else `~/.cache/sff_jax/xla`; `SFF_JAX_CACHE_DIR=off` turns it off. The
directory grows with every new program shape; deleting it is always safe. JAX stores only
programs that took at least `jax_persistent_cache_min_compile_time_secs` (1 s) to compile
(docs/runtime.md, compiled programs are kept on disk).
"""

import contextlib
import os
import sys
from pathlib import Path

OFF_VALUES = ("", "0", "off", "none")


def compilation_cache_dir(environ=os.environ) -> str | None:
    """The directory `enable_compilation_cache` would use, or None when it is turned off."""
    if environ.get("JAX_COMPILATION_CACHE_DIR"):
        return environ["JAX_COMPILATION_CACHE_DIR"]
    chosen = environ.get("SFF_JAX_CACHE_DIR")
    if chosen is None:
        return str(Path.home() / ".cache" / "sff_jax" / "xla")
    return None if chosen.strip().lower() in OFF_VALUES else chosen


def default_compilation_cache(environ=os.environ) -> str | None:
    """Turn the cache on at `import sff_jax` unless `SFF_JAX_CACHE_DIR=off`: through
    `JAX_COMPILATION_CACHE_DIR` when JAX is not imported yet (it reads it when it is, and the
    process's subprocesses inherit it), else `enable_compilation_cache`. Imports nothing
    heavy. **Returns:** the directory, or None (off, or it cannot be created)."""
    directory = compilation_cache_dir(environ)
    if directory is None:
        return None
    if "jax" in sys.modules:
        return enable_compilation_cache(directory)
    try:
        Path(directory).mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    environ["JAX_COMPILATION_CACHE_DIR"] = directory
    return directory


def enable_compilation_cache(path: str | os.PathLike | None = None) -> str | None:
    """Store and reuse compiled programs in `path` (default: `compilation_cache_dir()`).

    Covers the programs compiled after the call. **Returns:** the
    directory in use, or None when the cache is turned off (`SFF_JAX_CACHE_DIR=off`) or the
    directory cannot be created (then nothing changes: programs compile as before).
    """
    directory = compilation_cache_dir() if path is None else os.fspath(path)
    if directory is None:
        return None
    try:
        Path(directory).mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    import jax
    from jax.experimental.compilation_cache.compilation_cache import reset_cache

    jax.config.update("jax_compilation_cache_dir", directory)
    jax.config.update("jax_enable_compilation_cache", True)
    reset_cache()  # JAX decides once per process whether to use it; decide again now
    return directory


@contextlib.contextmanager
def compilation_cache_off():
    """Compile everything afresh inside the block (for timing compiles); the cache setting
    from before is restored after it."""
    import jax
    from jax.experimental.compilation_cache.compilation_cache import reset_cache

    was_on = jax.config.jax_enable_compilation_cache
    disable_compilation_cache()
    try:
        yield
    finally:
        if was_on:
            jax.config.update("jax_enable_compilation_cache", True)
            reset_cache()


def disable_compilation_cache() -> None:
    """Compile everything afresh from here on (for timing compiles)."""
    import jax
    from jax.experimental.compilation_cache.compilation_cache import reset_cache

    jax.config.update("jax_enable_compilation_cache", False)
    reset_cache()
