"""sff_jax: a JAX-accelerated, differentiable trajectory optimiser for satellite formation flying.

Importing `sff_jax` turns on JAX's float64 mode (`jax_enable_x64`): every computation in this
package is float64 and position errors of 1e-9 km must be representable. This is announced here
and in docs/runtime.md because it is process-wide. It also asks XLA:CPU to compile small loops as
single functions and to prefer 512-bit vectors (opt out with `SFF_JAX_KEEP_XLA_FLAGS=1`), and
turns on JAX's persistent compilation cache in `~/.cache/sff_jax/xla`, so a second process
loads the programs the first compiled (`SFF_JAX_CACHE_DIR=DIR` moves it, `SFF_JAX_CACHE_DIR=off`
turns it off; docs/runtime.md, compiled programs are kept on disk).

The public API is what `__all__` lists, grouped as docs/api.md groups it: solving, models and
simulation, scenarios, orbits and constants, control building blocks, gradients, sweeps. The
implementation lives in private subpackages (`_dynamics`, `_scenario`, `_scoring`, `_control`,
`_static_programming`, `_solve`, `_autodiff`, `_batch`, `_cli`), re-exported here. Two public
submodules sit beside it: `sff_jax.experiments` (the thesis' studies) and `sff_jax.figures`
(the figure helpers the notebooks use; needs matplotlib).

Names are imported on first use (PEP 562): `sff_jax/__init__.pyi`, the package's type stub, says
where each one lives, and this module reads it. So `import sff_jax` alone, and the CLI's
`--help`, `--version` and `scenarios`, start without importing JAX; float64 still holds for
everything the process runs afterwards (see `_enable_float64`).
"""
import ast as _ast
import os as _os
import sys as _sys
from importlib import import_module as _import_module
from pathlib import Path as _Path

from sff_jax._runtime.compile_cache import default_compilation_cache as _default_cache
from sff_jax._runtime.xla_flags import configure_xla_flags as _configure_xla_flags
from sff_jax._version import __version__ as __version__


def _enable_float64() -> None:
    """Turn on `jax_enable_x64` for the process: now if JAX is already imported, else through
    `JAX_ENABLE_X64`, which JAX reads when it is imported (so it holds for the process's
    subprocesses too)."""
    if "jax" in _sys.modules:
        _sys.modules["jax"].config.update("jax_enable_x64", True)
    else:
        _os.environ["JAX_ENABLE_X64"] = "1"


def _read_stub() -> tuple[dict[str, tuple[str, str]], list[str]]:
    """From `__init__.pyi`: {public name: (module, name there)} and `__all__`."""
    tree = _ast.parse((_Path(__file__).with_suffix(".pyi")).read_text(encoding="utf-8"))
    where, names = {}, []
    for node in tree.body:
        if isinstance(node, _ast.ImportFrom):
            for alias in node.names:
                where[alias.asname or alias.name] = (node.module, alias.name)
        elif isinstance(node, _ast.Assign) and node.targets[0].id == "__all__":
            names = _ast.literal_eval(node.value)
    return where, names


_configure_xla_flags()
_enable_float64()
_default_cache()
_WHERE, __all__ = _read_stub()


_SUBMODULES = ("experiments", "figures")
"""The public submodules, imported on first use like the names (`sj.experiments.…` needs no
`import sff_jax.experiments`)."""


def __getattr__(name: str):
    if name in _SUBMODULES:
        return _import_module(f"sff_jax.{name}")  # the import binds it as an attribute
    if name not in _WHERE:
        raise AttributeError(f"module 'sff_jax' has no attribute {name!r}")
    module, attribute = _WHERE[name]
    value = getattr(_import_module(module), attribute)
    globals()[name] = value  # the next use is a plain lookup
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE) | set(_SUBMODULES))
