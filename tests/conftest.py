"""Test configuration: float64 everywhere (importing sff_jax turns it on; checked here), and
one persistent compilation cache shared by every process of this run.

The suite runs in two pytest-xdist workers, and the notebooks and a few CLI checks run in
processes of their own; many of them compile the same solver programs (the thesis presets at
N = 2000, say). The controlling process makes one fresh cache directory before any worker or
kernel starts (they inherit `JAX_COMPILATION_CACHE_DIR`) and deletes it at the end, so a run
never reads programs compiled by an earlier one. A `JAX_COMPILATION_CACHE_DIR` you set yourself
is used as it is and left in place.

The suite compiles with XLA's backend optimisation level 0 (`TEST_XLA_FLAG`, added to
`XLA_FLAGS` before JAX starts, inherited by the workers, the CLI subprocesses and the notebook
kernels, except those of the run-bound notebooks in tests/test_notebooks.py): the suite is
dominated by compiling many programs once each, and level 0 halves compile time here (an
MPSP-RK4 solve on the truth plant: 15.4 s -> 7.7 s; it then runs ~2.5x slower) while leaving
the arithmetic the same. `tests/test_compile_options.py` checks, in a subprocess with the
shipped flags alone, that solves agree with the suite's flags to rounding. Set
`SFF_JAX_TEST_SHIPPED_XLA=1` to run the whole suite with the shipped flags instead.

The suite also leaves out XLA:CPU's LLVM alias metadata (the three `xla_llvm_enable_*_metadata`
flags in `TEST_XLA_FLAG`): on the large programs of a solve or its implicit derivative LLVM
spends much of its compile time re-uniquing that metadata as it inlines kernels (a J2
MPSP-RK4 gradient at level 0: 16.5 s -> 11.9 s to compile, bit for bit the same gradient). It
is not shipped: at the shipped level it makes the batch-last bench kernels 2.6-3.9x slower to
run (MPSP-RK4 and MPSP-Euler at batch 1024), so only the suite, which compiles far more than it
runs, uses it.

Every process of the suite that inherits its `XLA_FLAGS`, run-bound work included, also compiles
fused kernels with XLA:CPU's older loop emitters (`TEST_EMITTER_FLAG`,
`xla_cpu_use_fusion_emitters=false`): on the Intel Xeon VM (2026-12-18) they compile an MPSP-RK4
solve on the truth plant in 1.9 s instead of 3.4 s at level 0 (5.2 s -> 3.4 s at the shipped
level) and the notebooks run 8-19 % faster (06: 102 s -> 85 s at the shipped level). Not shipped
either: they run MPSP's batch-last kernels slower (batch 64, ms per iteration per scenario:
MPSP-RK4 0.87 -> 1.07, +22 %; MPSP-Euler +18 %).

Level 0 is a bad trade for the few tests whose time is spent running rather than compiling:
an infinite-time SDRE, which re-solves a CARE every step, runs ~13x slower at level 0 (the
thesis-sdre-inf closed loop: 6.6 s against 0.5 s) for a compile only ~1.5x faster. Those tests
compile their solves with `shipped_jit` (JAX's `compiler_options` for that one program: XLA's
default level 3, what users run, with the suite's older emitters below), and the rest of the
suite keeps level 0.

Tests marked `slow` (over a minute each here) and the notebooks start first, shared between the
workers: with `--dist worksteal` the workers then end on short tests and finish together,
instead of one idling while the other runs a long test that happened to be collected last.
"""

import os
import shutil
import tempfile

_IS_WORKER = "PYTEST_XDIST_WORKER" in os.environ
TEST_XLA_FLAG = ("--xla_backend_optimization_level=0 --xla_llvm_enable_alias_scope_metadata=false"
                 " --xla_llvm_enable_noalias_metadata=false"
                 " --xla_llvm_enable_invariant_load_metadata=false")
TEST_EMITTER_FLAG = "--xla_cpu_use_fusion_emitters=false"
"""XLA:CPU's older loop emitters for fused kernels: the whole suite, run-bound work included."""
if os.environ.get("SFF_JAX_TEST_SHIPPED_XLA") != "1":
    if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAG}".strip()
    if "xla_cpu_use_fusion_emitters" not in os.environ["XLA_FLAGS"]:
        os.environ["XLA_FLAGS"] = f"{os.environ['XLA_FLAGS']} {TEST_EMITTER_FLAG}".strip()
_OWN_CACHE = None
if not _IS_WORKER and not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    _OWN_CACHE = tempfile.mkdtemp(prefix="sff_jax_test_xla_cache_")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _OWN_CACHE

import jax  # noqa: E402  (after the cache directory is in the environment)
import pytest  # noqa: E402

import sff_jax  # noqa: E402, F401  (enables jax_enable_x64)

SHIPPED_OPTIMISATION = {"xla_backend_optimization_level": 3,
                        "xla_llvm_enable_alias_scope_metadata": True,
                        "xla_llvm_enable_noalias_metadata": True,
                        "xla_llvm_enable_invariant_load_metadata": True}
"""XLA's own defaults for what `TEST_XLA_FLAG` changes (the shipped optimisation level;
`TEST_EMITTER_FLAG` still applies)."""


def run_bound_xla_flags(flags: str | None = None) -> str:
    """`flags` (default: this process's `XLA_FLAGS`) without `TEST_XLA_FLAG`: what a
    subprocess or notebook kernel whose time is spent running code compiles with (the
    shipped optimisation level; `TEST_EMITTER_FLAG` stays)."""
    flags = os.environ.get("XLA_FLAGS", "") if flags is None else flags
    return " ".join(flags.replace(TEST_XLA_FLAG, "").split())


def shipped_xla_flags(flags: str | None = None) -> str:
    """`flags` (default: this process's `XLA_FLAGS`) without anything the suite adds: what a
    user's `sff_jax` compiles with."""
    return " ".join(run_bound_xla_flags(flags).replace(TEST_EMITTER_FLAG, "").split())


def shipped_jit(fn, **jit_options):
    """`jax.jit(fn, **jit_options)` compiled at the shipped optimisation level, not the suite's
    level 0 without alias metadata (for run-bound tests: module doc)."""
    return jax.jit(fn, compiler_options=SHIPPED_OPTIMISATION, **jit_options)


@pytest.fixture(autouse=True, scope="session")
def _float64():
    assert jax.config.jax_enable_x64, "sff_jax must run in float64"
    yield


def _heavy(item) -> bool:
    return item.get_closest_marker("slow") is not None or \
        item.get_closest_marker("notebook") is not None


def _module_fixtures(item) -> set[str]:
    defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
    return {name for name, d in defs.items() if d and d[-1].scope == "module"}


def pytest_collection_modifyitems(config, items):
    """Order for `--dist worksteal`, which hands worker i the i-th contiguous share of the list
    and later lets an idle worker take tests from the end of a busy one's share: the long
    tests are dealt round-robin to the front of each share (tests of one module with a
    module-scoped fixture stay together), the short ones fill the shares up."""
    workers = max(int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")), 1)
    heavy = [it for it in items if _heavy(it)]
    light = [it for it in items if not _heavy(it)]
    groups = []
    for item in heavy:
        if groups and _module_fixtures(item) & _module_fixtures(groups[-1][-1]):
            groups[-1].append(item)  # one set-up of the fixture they share
        else:
            groups.append([item])
    shares = [[] for _ in range(workers)]
    for i, group in enumerate(groups):
        shares[i % workers].extend(group)
    size = -(-len(items) // workers)
    ordered = []
    for share in shares:
        take = max(size - len(share), 0)
        ordered += share + light[:take]
        light = light[take:]
    items[:] = ordered + light


def pytest_unconfigure(config):
    if _OWN_CACHE is not None:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)
