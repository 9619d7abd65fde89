"""Solver status codes shared by every method (docs/conventions.md, statuses: converged / max
iterations / diverged / failed / infeasible, never hidden). Stored as int32 arrays so they
pass through `jit` and `vmap`."""

import enum

import jax.numpy as jnp


class Status(enum.IntEnum):
    """Outcome of a solve; `Status.message(code)` says what it means and what to do."""

    CONVERGED = 0
    MAX_ITERATIONS = 1
    DIVERGED = 2
    FAILED = 3
    INFEASIBLE = 4

    @property
    def label(self) -> str:
        return self.name.lower()

    @staticmethod
    def message(code: int) -> str:
        return _MESSAGES[Status(int(code))]


_MESSAGES = {
    Status.CONVERGED: "converged",
    Status.MAX_ITERATIONS: "stopped at the iteration limit before meeting the tolerance: "
                           "increase max_iter, or check that the problem is feasible",
    Status.DIVERGED: "diverged: the iterates or the trajectory grew without bound or became NaN",
    Status.FAILED: "failed: a linear solve was singular or the plant integration failed",
    Status.INFEASIBLE: "infeasible: no control history within the limits [limits] reaches the "
                       "target (a separating direction proves the linearised terminal "
                       "condition unreachable on consecutive updates): raise "
                       "limits.u_max_km_s2 or the transfer time",
}


def worst(*codes):
    """The most severe of several status arrays (elementwise)."""
    out = jnp.asarray(codes[0], dtype=jnp.int32)
    for code in codes[1:]:
        out = jnp.maximum(out, jnp.asarray(code, dtype=jnp.int32))
    return out
