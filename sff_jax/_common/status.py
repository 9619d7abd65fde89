"""Solver status codes shared by every method (docs/conventions.md, statuses: converged / max
iterations / diverged / failed / infeasible, never hidden). Stored as int32 arrays so they
pass through `jit` and `vmap`."""

import enum

import jax.numpy as jnp


class Status(enum.IntEnum):
    """Outcome of a solve; `Status.message(code)` says what it means and what to do."""

    CONVERGED = 0
    """0: every stopping rule held (closed-loop methods: the closed loop and its CAREs
    succeeded)."""
    MAX_ITERATIONS = 1
    """1: the update budget (`max_iter`) ran out before the stopping rules held: raise it, or check
    that the problem is feasible."""
    DIVERGED = 2
    """2: the iterates or the trajectory became NaN or grew without bound."""
    FAILED = 3
    """3: a linear solve was singular (an ill-conditioned update, a CARE without a stabilising
    solution) or the plant integration failed."""
    INFEASIBLE = 4
    """4: with control limits, no admissible control history reaches the target
    (docs/methods/limits.md): raise `limits.u_max_km_s2` or t_f."""

    @property
    def label(self) -> str:
        """The lower-case name ("converged", "max_iterations", …) that the CLI, `--json` and every
        sweep row print."""
        return self.name.lower()

    @staticmethod
    def message(code: int) -> str:
        """The sentence for a status code (an int, an int32 array of one element or a `Status`):
        what it means and what to do."""
        return _MESSAGES[Status(int(code))]


_MESSAGES = {
    Status.CONVERGED: "converged",
    Status.MAX_ITERATIONS: "stopped at the iteration limit before meeting the tolerance: "
                           "increase max_iter, or check that the problem is feasible",
    Status.DIVERGED: "diverged: the iterates or the trajectory grew without bound or became NaN",
    Status.FAILED: "failed: a linear solve was singular, the plant integration failed, the "
                   "parameters were out of range, or a CasADi peer stopped without an answer",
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
