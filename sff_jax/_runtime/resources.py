"""Memory a run will need, estimated before anything is compiled, and the limit it must fit.

A solve's memory grows linearly with the number of steps N and the batch G (one compiled program
holds the whole control history, the trajectories on the model and the truth plant, and for
MPSP/G-MPSP the per-step sensitivities). The per-step byte counts below are upper bounds of what
XLA reports for the compiled programs (`Compiled.memory_analysis()`: arguments, outputs and
temporaries), measured over every model at N = 100 and 200 (one scenario, and batches of 8 and
64) and checked against XLA's figure (`sff_jax._batch.memory.compiled_bytes`, by
`tests/test_bad_inputs.py`); a fixed allowance covers the
program itself, JAX's runtime and the Python process. A
sweep keeps its input table on the host and reads every row's results back for its summary.

The limit is the memory the operating system reports as available (`MemAvailable` in
/proc/meminfo; the physical memory elsewhere). `SFF_JAX_MEMORY_LIMIT_GB` sets it explicitly
(for a machine shared with other jobs, or a cgroup limit the OS figure does not show).
"""

import math
import os

BYTES_PER_STEP = {
    # method: (one scenario, per scenario of a vmapped batch)
    "lqr": (1_000, 1_000),
    "sdre": (1_000, 1_000),
    "fsdre": (1_000, 1_000),
    "mpsp": (16_000, 2_000),
    "gmpsp": (3_000, 3_000),
    "lqr-nn": (1_000, 1_000),
    "ipopt": (40_000, 40_000),
    "fatrop": (40_000, 40_000),
}
"""Upper bounds of the bytes one step of one scenario needs, per method (all models and
schemes): for one solve, and per scenario of a batch under `vmap` (MPSP's batch-last kernels
keep far less per scenario than its one-scenario program). The peers' are CasADi's and their
solvers' own (IPOPT's sparse KKT factorisation, fatrop's Riccati factors), an allowance
rather than a measurement."""

ONE_AT_A_TIME = ("ipopt", "fatrop")
"""Methods that run a batch one scenario after another on the host (the CasADi peers,
`sff_jax._solve.timed.PEERS`): a batch of them needs one scenario's memory."""

FIXED_BYTES = 512 * 2**20
"""Allowance for the compiled program, JAX's runtime and the Python process (bytes)."""

HOST_BYTES_PER_ROW = 4_000
"""Host memory one sweep row needs: its table entries, and its result row when the merged
directory is read back for the summary (the Arrow tables and the sorted pandas frame, some
30 columns, at once). Chunks in flight are `solve_bytes`'; no per-row Python objects are
kept."""


class ResourceError(ValueError):
    """A run that cannot fit in memory; raised before anything is compiled."""


def memory_limit_bytes() -> int:
    """The memory a run may use: `SFF_JAX_MEMORY_LIMIT_GB` if set, else the available memory."""
    setting = os.environ.get("SFF_JAX_MEMORY_LIMIT_GB")
    if setting:
        try:
            value = float(setting)
        except ValueError:
            value = float("nan")
        if not (math.isfinite(value) and value > 0):
            raise ResourceError(f"SFF_JAX_MEMORY_LIMIT_GB = {setting!r}: must be a number > 0")
        return int(value * 2**30)
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 2**63  # unknown: no limit


def _gb(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.3g} GB"


def solve_bytes(method: str, n_steps: int, batch: int | None = None) -> int:
    """Estimated peak memory (bytes) of one compiled call of `method`: one solve of `n_steps`
    steps (`batch` None), or a vmapped batch of `batch` such scenarios."""
    one, per_scenario = BYTES_PER_STEP.get(method, (40_000, 40_000))
    per_step = one if batch is None or method in ONE_AT_A_TIME else per_scenario * int(batch)
    return FIXED_BYTES + per_step * int(n_steps)


def check_fits(what: str, needed: float, hint: str, plural: bool = False) -> None:
    """Raise `ResourceError` when `needed` bytes exceed the limit, naming `what` and `hint`."""
    limit = memory_limit_bytes()
    if needed > limit:
        verb = "need" if plural else "needs"
        raise ResourceError(f"{what} {verb} about {_gb(needed)} of memory, more than the "
                            f"{_gb(limit)} available ({hint}; SFF_JAX_MEMORY_LIMIT_GB sets the "
                            "limit)")


def check_solve_fits(method: str, n_steps: int, batch: int | None = None,
                     what: str | None = None) -> None:
    """Refuse a solve of `n_steps` steps (or a vmapped batch of `batch`) that cannot fit."""
    what = what or f"{method} with N = {n_steps} steps (transfer.tf_s / transfer.dt_s)"
    check_fits(what, solve_bytes(method, n_steps, batch),
               "fewer steps: a shorter transfer.tf_s or a longer transfer.dt_s"
               + ("" if batch is None else ", or a smaller batch"))
