"""Compiled solver programs kept on disk whole, so a later process runs them without tracing.

JAX's persistent compilation cache (`sff_jax._runtime.compile_cache`) saves the XLA compile of a
program, but a new process still traces the Python code and lowers it to StableHLO to find the
program's key: for a first MPSP solve on the truth model that is ~2 s of a ~3 s warm start. A
`StoredJit` keys a program by what decides it *before* tracing — the function's name, the
static part of its arguments (solver options, model, guess kind, N: everything that is not an
array, with its values), the shapes and dtypes of the array part, and the environment (JAX and
jaxlib versions, the package's own source, `XLA_FLAGS`, the device and the CPU) — and stores
the compiled executable (`jax.experimental.serialize_executable`) with the static part of its
output. A second process with the same key loads it and runs: no trace, no lowering, no XLA.

What is stored is only what the key can vouch for, and what a fresh process can run: no program
with a custom call (LAPACK's, whose target a process registers only when it lowers one: the
finite-time SDRE's), and arguments whose Python objects are the package's own (a built-in model,
a solver object, `ScenarioParams`) or plain values. A user's own `Model` subclass (its code is
not in the key) or an argument whose description holds a memory address is compiled but not
stored, with JAX's own cache; calls under `jit`/`vmap`/`grad` (tracers) never come here
(`sff_jax._solve.solvers` runs them through `equinox.filter_jit`). The store lives in the
compilation cache's directory (`programs/` inside it), is on and off with it
(`SFF_JAX_CACHE_DIR=off`), and is safe to delete; a file that cannot be read, or whose program
does not run, is dropped and compiled afresh. The store is these programs' only cache: they
compile with JAX's own cache bypassed, because XLA:CPU cannot serialise an executable that was
itself deserialised (its copy would fail to run with "Function … not found"), and one served
from JAX's cache could never be stored.
"""

import contextlib
import dataclasses
import hashlib
import os
import pickle
import platform
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import equinox as eqx
import jax

STORE_SUBDIR = "programs"
"""The store's folder inside JAX's compilation-cache directory."""

_ENV_PREFIXES = ("JAX_", "XLA_", "EQX_", "SFF_JAX_KEEP_XLA_FLAGS")
_ENV_IGNORED = ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
                "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES")


def _package_fingerprint() -> str:
    """sha256 of every source file of the package (name and bytes): a program built from other
    code is another program."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _cpu_fingerprint() -> str:
    """The CPU model and feature flags: an executable compiled for AVX-512 must not be loaded
    where there is none (a cache directory shared between machines)."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return platform.processor() or platform.machine()
    keep = [line for line in text.splitlines()
            if line.startswith(("model name", "flags", "Features", "CPU part"))]
    return hashlib.sha256("\n".join(sorted(set(keep))).encode()).hexdigest()


_ENVIRONMENT: str | None = None


def environment_fingerprint() -> str:
    """Everything outside the arguments that decides a compiled program (computed once)."""
    global _ENVIRONMENT
    if _ENVIRONMENT is None:
        import jaxlib
        from jax.extend import backend

        devices = jax.devices()
        parts = [sys.version, jax.__version__, jaxlib.__version__, _package_fingerprint(),
                 _cpu_fingerprint(), backend.get_backend().platform_version,
                 f"{devices[0].platform}:{devices[0].device_kind}:{len(devices)}",
                 *sorted(f"{k}={v}" for k, v in os.environ.items()
                         if k.startswith(_ENV_PREFIXES) and k not in _ENV_IGNORED)]
        _ENVIRONMENT = hashlib.sha256("\n".join(parts).encode()).hexdigest()
    return _ENVIRONMENT


def _storable_types(tree) -> bool:
    """True when every object in the static part of the arguments is a plain value or one of
    the package's own (`equinox.Module`s defined outside `sff_jax` are a user's code, which the
    key does not hold)."""
    stack = [tree]
    while stack:
        x = stack.pop()
        if isinstance(x, eqx.Module):
            if not type(x).__module__.startswith("sff_jax."):
                return False
            stack.extend(getattr(x, f.name, None) for f in dataclasses.fields(x))
        elif isinstance(x, list | tuple):
            stack.extend(x)
        elif isinstance(x, dict):
            stack.extend(x.values())
        elif not isinstance(x, None | bool | int | float | str | complex):
            return False
    return True


def _is_dynamic(x) -> bool:
    """The array part of the arguments (arrays, or shapes standing for them)."""
    return eqx.is_array(x) or isinstance(x, jax.ShapeDtypeStruct)


def _split(args):
    return eqx.partition(args, _is_dynamic, is_leaf=lambda x: isinstance(x, jax.ShapeDtypeStruct))


def store_directory() -> Path | None:
    """Where programs are stored: `programs/` in the compilation-cache directory, or None when
    the cache is off (then nothing is stored or loaded)."""
    with _BYPASS_LOCK:  # JAX's cache is off while stored programs compile, the store is not
        on = (_jax_cache_bypassed.was_on if _BYPASS_DEPTH
              else jax.config.jax_enable_compilation_cache)
    if not on:
        return None
    directory = jax.config.jax_compilation_cache_dir
    return Path(directory) / STORE_SUBDIR if directory else None


@dataclasses.dataclass
class Program:
    """One compiled program of a `StoredJit` for one key: `run(*args)` calls it."""

    executable: Callable
    output_static: object

    def run(self, args):
        dynamic, _ = _split(args)
        out = self.executable(*jax.tree.leaves(dynamic))
        return eqx.combine(out, self.output_static)


@dataclasses.dataclass
class Pending:
    """A program traced and lowered but not yet compiled (`StoredJit.prepare`): `compile()`
    runs XLA (thread-safe: several compile at once, `compile_all`)."""

    stored: "StoredJit"
    key: str
    lowered: object
    output_static: dict
    path: Path | None
    future: Future | None = None

    def start(self) -> "Pending":
        """Begin compiling on a thread of its own, so the caller traces the next program while
        XLA compiles this one (XLA releases the interpreter); `compile()` then waits for it."""
        with _START_LOCK:
            if self.future is None:
                self.future = _compile_pool().submit(self._compile)
        return self

    def compile(self) -> Program:
        """The compiled program: the started compile's, or compiled now."""
        if self.future is not None:
            return self.future.result()
        return self._compile()

    def _compile(self) -> Program:
        options = self.stored.compiler_options
        _JAX_CACHE_HITS.seen = False
        with _jax_cache_bypassed() if self.path is not None else contextlib.nullcontext():
            executable = _compiled(self.lowered, options)
        program = Program(executable, self.output_static["value"])
        # Only a program XLA compiled here is stored (JAX's cache is bypassed, and this guards
        # it): XLA:CPU cannot serialise a deserialised executable again.
        if self.path is not None and not _JAX_CACHE_HITS.seen:
            _write(self.path, executable, program.output_static)
        return program


def _compiled(lowered, options: dict | None):
    """`lowered` compiled with XLA `options`, or without them where this jaxlib's XLA does not
    know one (they only ever trade compile time for run time)."""
    if options:
        try:
            return lowered.compile(compiler_options=options)
        except jax.errors.JaxRuntimeError as error:
            if "No such compile option" not in str(error):
                raise
    return lowered.compile()


_START_LOCK = threading.Lock()
_POOL: ThreadPoolExecutor | None = None


def _compile_pool() -> ThreadPoolExecutor:
    """The threads started compiles run on (`Pending.start`, under `_START_LOCK`): one per
    core, at least two."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max(2, os.cpu_count() or 2),
                                   thread_name_prefix="sff-jax-compile")
    return _POOL


_BYPASS_LOCK = threading.Lock()
_BYPASS_DEPTH = 0


@contextlib.contextmanager
def _jax_cache_bypassed():
    """JAX's persistent cache off while the block compiles stored programs (the store is their
    cache), and back on after it; nested and concurrent blocks share one switch."""
    global _BYPASS_DEPTH
    from jax.experimental.compilation_cache.compilation_cache import reset_cache

    with _BYPASS_LOCK:
        if _BYPASS_DEPTH == 0:
            _jax_cache_bypassed.was_on = jax.config.jax_enable_compilation_cache
            if _jax_cache_bypassed.was_on:
                jax.config.update("jax_enable_compilation_cache", False)
                reset_cache()
        _BYPASS_DEPTH += 1
    try:
        yield
    finally:
        with _BYPASS_LOCK:
            _BYPASS_DEPTH -= 1
            if _BYPASS_DEPTH == 0 and _jax_cache_bypassed.was_on:
                jax.config.update("jax_enable_compilation_cache", True)
                reset_cache()


_JAX_CACHE_HITS = threading.local()
"""Per thread: whether JAX's persistent cache served a compile since the flag was cleared."""


def _listen_for_cache_hits(event: str, **_) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _JAX_CACHE_HITS.seen = True


jax.monitoring.register_event_listener(_listen_for_cache_hits)


def _has_custom_calls(lowered) -> bool:
    """Whether the lowered program calls a custom call target (LAPACK's, from `jnp.linalg`):
    those are registered when JAX lowers a program that uses them, so a process that only
    loads the program would call a target it never registered (a crash). Such programs are
    not stored (JAX's own cache keeps them: that process lowers them first)."""
    try:
        return "custom_call" in lowered.as_text()
    except Exception:
        return True


def _write(path: Path, executable, output_static) -> None:
    """Store the executable atomically (a crash leaves no half file); failures are silent: the
    store is an optimisation."""
    from jax.experimental import serialize_executable

    with contextlib.suppress(Exception):
        payload, _, out_tree = serialize_executable.serialize(executable)
        skeleton = jax.tree.unflatten(out_tree, [0] * out_tree.num_leaves)
        blob = pickle.dumps((payload, skeleton, output_static), protocol=pickle.HIGHEST_PROTOCOL)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)


def _read(path: Path, leaves) -> Program | None:
    from jax.experimental import serialize_executable

    try:
        payload, skeleton, output_static = pickle.loads(path.read_bytes())
        in_tree = jax.tree.structure((tuple(leaves), {}))
        out_tree = jax.tree.structure(skeleton)
        executable = serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
    except FileNotFoundError:
        return None
    except Exception:  # written by another version, truncated, …: compile afresh
        with contextlib.suppress(OSError):
            path.unlink()
        return None
    return Program(executable, output_static)


class StoredJit:
    """A function whose eager calls are compiled once per key and kept on disk (module
    docstring): `prepare(*args)` finds the program or traces and lowers it, `Pending.compile`
    compiles it, `Program.run` runs it. Calls under a trace take `equinox.filter_jit` instead
    (`sff_jax._solve.solvers`). `compiler_options`: XLA options for this program's compile."""

    def __init__(self, fn: Callable, name: str, compiler_options: dict | None = None):
        self.fn = fn
        self.name = name
        self.compiler_options = compiler_options or None
        self._memory: dict[str, Program] = {}
        self._pending: dict[str, Pending] = {}
        self._lock = threading.Lock()

    def forget(self, *args) -> None:
        """Drop the program for `args` from this process and from the store."""
        key, _ = self._key(args)
        with self._lock:
            self._memory.pop(key, None)
        directory = store_directory()
        if directory is not None:
            with contextlib.suppress(OSError):
                (directory / key).unlink()

    def _key(self, args) -> tuple[str, bool]:
        dynamic, static = _split(args)
        leaves = jax.tree.leaves(dynamic)
        text = "\n".join([
            self.name, repr(self.compiler_options), str(jax.tree.structure(static)),
            repr(jax.tree.leaves(static)), str(jax.tree.structure(dynamic)),
            repr([(leaf.shape, str(leaf.dtype), bool(getattr(leaf, "weak_type", False)))
                  for leaf in leaves])])
        storable = " at 0x" not in text and _storable_types(static)
        digest = hashlib.sha256((text + environment_fingerprint()).encode()).hexdigest()
        return f"{self.name}-{digest[:40]}", storable

    def prepare(self, *args) -> Program | Pending:
        """The program for `args` (this process's, or the store's), or, when there is none
        yet, its traced and lowered form to compile (`Pending.compile`, `Pending.start`, or
        several at once with `compile_all`)."""
        key, storable = self._key(args)
        with self._lock:
            if key in self._memory:
                return self._memory[key]
            if key in self._pending:  # prepared already, not compiled yet (shared)
                return self._pending[key]
        directory = store_directory()
        if storable and directory is not None:
            program = _read(directory / key, jax.tree.leaves(_split(args)[0]))
            if program is not None:
                with self._lock:
                    self._memory[key] = program
                return program
        dynamic, static = _split(args)
        tree = jax.tree.structure(dynamic)
        output_static = {}

        def flat(*leaves):
            out = self.fn(*eqx.combine(jax.tree.unflatten(tree, leaves), static))
            out_dynamic, output_static["value"] = eqx.partition(out, eqx.is_array)
            return out_dynamic

        flat.__name__ = self.name.replace("-", "_")  # names the XLA program
        lowered = jax.jit(flat).lower(*jax.tree.leaves(dynamic))
        directory = store_directory()
        path = directory / key if storable and directory is not None else None
        if path is not None and _has_custom_calls(lowered):
            path = None
        pending = Pending(self, key, lowered, output_static, path)
        with self._lock:
            self._pending[key] = pending
        return pending

    def remember(self, pending: Pending, program: Program) -> Program:
        with self._lock:
            self._memory[pending.key] = program
            self._pending.pop(pending.key, None)
        return program


def compile_all(prepared: Sequence[Program | Pending]) -> list[Program]:
    """Compile the pending programs of `prepared` at once, side by side on the machine's cores
    (`Pending.start`); those already compiled pass through."""
    pending = list({id(p): p for p in prepared if isinstance(p, Pending)}.values())
    for p in pending:
        p.start()
    done = {id(p): p.compile() for p in pending}
    return [p.stored.remember(p, done[id(p)]) if isinstance(p, Pending) else p
            for p in prepared]
