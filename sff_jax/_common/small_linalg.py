"""Dense linear algebra for small matrices (n ≲ 40) in elementwise JAX operations.

Why not `jnp.linalg`: on CPU, jaxlib's LAPACK kernels split a batched call over XLA's
intra-op thread pool and block a pool thread until the pieces finish. When several host
devices execute at once (a sharded sweep on `--xla_force_host_platform_device_count`), every
pool thread can end up blocked that way and the process deadlocks (observed with jaxlib 0.10.2:
a (4096, 36, 36) batched `solve` over 2 devices hangs on its first to third call). These
routines have no custom call, vectorise over a batch like any elementwise code, run unchanged
on accelerators and are differentiable by ordinary autodiff (pivot choices are piecewise
constant). One `fori_loop` step per column; O(n³) work, meant for small n.
"""

import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Array, Float
from sff_jax._common.traced_once import traced_once


@traced_once
def _eliminate(A: Float[Array, "n n"], C: Float[Array, "n k"]) -> tuple[Array, Array]:
    """A⁻¹C and log|det A| by LU factorisation with partial (row) pivoting (the arithmetic of
    LAPACK's unblocked getrf + getrs), the row operations applied to C as they happen, then
    back substitution.

    Pivots and multipliers come from A alone, so the result is linear in C (as JAX sees it
    too: the JVP rules that call `solve` on a tangent right-hand side stay transposable).
    """
    n = A.shape[0]
    rows = jnp.arange(n)

    def swap(M, j, at_j, at_p):  # rows j and p exchanged; also returns the old row p
        row_p = jnp.sum(jnp.where(at_p, M, 0.0), axis=0)
        row_j = jax.lax.dynamic_index_in_dim(M, j, axis=0, keepdims=False)
        return jnp.where(at_j, row_p, jnp.where(at_p, row_j, M)), row_p

    def forward(j, carry):
        A, C, log_abs_det = carry
        column = jax.lax.dynamic_index_in_dim(A, j, axis=1, keepdims=False)
        p = jnp.argmax(jnp.where(rows >= j, jnp.abs(column), -1.0))
        at_p, at_j = (rows == p)[:, None], (rows == j)[:, None]
        A, a_row = swap(A, j, at_j, at_p)
        C, c_row = swap(C, j, at_j, at_p)
        pivot = jax.lax.dynamic_index_in_dim(a_row, j, keepdims=False)
        column = jax.lax.dynamic_index_in_dim(A, j, axis=1, keepdims=False)
        factors = jnp.where(rows > j, column / pivot, 0.0)[:, None]
        A = A - factors * a_row[None, :]
        C = C - factors * c_row[None, :]
        return A, C, log_abs_det + jnp.log(jnp.abs(pivot))

    U, C, log_abs_det = jax.lax.fori_loop(0, n, forward, (A, C, jnp.zeros((), A.dtype)))

    def backward(i, C):
        j = n - 1 - i
        u_col = jax.lax.dynamic_index_in_dim(U, j, axis=1, keepdims=False)
        x_j = jax.lax.dynamic_index_in_dim(C, j, axis=0, keepdims=False) / u_col[j]
        C = jnp.where((rows < j)[:, None], C - u_col[:, None] * x_j[None, :], C)
        return jnp.where((rows == j)[:, None], x_j[None, :], C)

    return jax.lax.fori_loop(0, n, backward, C), log_abs_det


def solve(A: Float[Array, "n n"], b: Float[Array, "n ..."]) -> Float[Array, "n ..."]:
    """x with A x = b; `b` of shape (n,) or (n, k)."""
    x, _ = _eliminate(A, b[:, None] if b.ndim == 1 else b)
    return x[:, 0] if b.ndim == 1 else x


def inverse_and_log_abs_det(A: Float[Array, "n n"]) -> tuple[Float[Array, "n n"], Array]:
    """A⁻¹ and log|det A|."""
    return _eliminate(A, jnp.eye(A.shape[0], dtype=A.dtype))


def solve_and_cond1(A: Float[Array, "n n"], b: Float[Array, " n"]) -> tuple[Array, Array]:
    """x with A x = b and the 1-norm condition number ‖A‖₁‖A⁻¹‖₁, from one elimination."""
    n = A.shape[0]
    X, _ = _eliminate(A, jnp.concatenate([b[:, None], jnp.eye(n, dtype=A.dtype)], axis=1))
    norm1 = lambda M: jnp.max(jnp.sum(jnp.abs(M), axis=0))  # noqa: E731
    return X[:, 0], norm1(A) * norm1(X[:, 1:])


def lstsq(A: Float[Array, "r n"], B: Float[Array, "r k"]) -> Float[Array, "n k"]:
    """Least-squares solution of A X ≈ B (full column rank) by the normal equations on the
    column-equilibrated A: accurate to cond(A)²·ε, enough as the start of a refinement."""
    scale = 1.0 / jnp.sqrt(jnp.sum(A * A, axis=0))
    As = A * scale[None, :]
    return solve(As.T @ As, As.T @ B) * scale[:, None]


@traced_once
def is_positive_definite(S: Float[Array, "n n"]) -> Array:
    """Whether the symmetric S is positive definite: all pivots of Gaussian elimination
    without pivoting are positive (Sylvester's criterion)."""
    n = S.shape[0]
    rows = jnp.arange(n)

    def step(j, carry):
        S, ok = carry
        row = jax.lax.dynamic_index_in_dim(S, j, axis=0, keepdims=False)
        pivot = jax.lax.dynamic_index_in_dim(row, j, keepdims=False)
        factors = jnp.where(rows > j, row / pivot, 0.0)  # S symmetric: column j = row j
        return S - factors[:, None] * row[None, :], ok & (pivot > 0)

    return jax.lax.fori_loop(0, n, step, (S, jnp.array(True)))[1]
