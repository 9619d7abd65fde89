"""Continuous algebraic Riccati equation in pure JAX (jit, vmap, GPU, implicit derivatives).

Solves PA + AᵀP − PBR⁻¹BᵀP + Q = 0 (thesis eq. ARE) for the stabilising P.

Method: the matrix-sign-function Newton iteration on the Hamiltonian
H = [[A, −G], [−Q, −Aᵀ]], G = BR⁻¹Bᵀ, with determinant scaling (Byers 1987), then P from the
stable invariant subspace by least squares, then Newton–Kleinman refinement steps whose
Lyapunov equations are solved as n²×n² Kronecker systems. All linear algebra is elementwise
LU elimination with partial pivoting (`_small_linalg`): no LAPACK custom call (which can deadlock
multi-device CPU runs) and no `eig`/`schur` (CPU-only in JAX), so it runs on accelerators. The
refinement brings the relative residual to ~1e-16 even for the thesis' ill-scaled weights
(Q = I₆, R = 1e8…1e11·I₃ at HCW rates), where SciPy's Schur-based solver stops near 1e-6.

Derivatives are implicit (differentiating the CARE itself): dP solves the Lyapunov equation
A_cᵀ dP + dP A_c = −(dAᵀP + P dA + dQ − P dG P), A_c = A − GP. One extra linear solve, nothing
through the iterations; forward and reverse mode.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common import small_linalg as small_linalg
from sff_jax._common.custom_types import Array, Float
from sff_jax._common.status import Status

RESIDUAL_TOL = 1e-10
"""Relative residual above which a CARE solution is reported as failed."""


class CareSolution(eqx.Module):
    """Stabilising CARE solution and its diagnostics (arrays: batch axes come first)."""

    P: Float[Array, "n n"]
    """Symmetric solution P."""
    residual: Array
    """Relative residual ‖PA + AᵀP − PGP + Q‖_F / (‖PA‖_F + ‖AᵀP‖_F + ‖PGP‖_F + ‖Q‖_F)."""
    iterations: Array
    """Sign-function iterations used."""
    status: Array
    """`Status` code: CONVERGED, MAX_ITERATIONS (sign iteration did not settle) or FAILED
    (non-finite P, residual above `RESIDUAL_TOL`, or A − GP not stable: no stabilising
    solution, e.g. (A, B) not stabilisable)."""


def relative_residual(A, B, Q, R, P) -> Array:
    """Relative residual of the CARE at P (see `CareSolution.residual`)."""
    G = B @ small_linalg.solve(R, B.T)
    PA = P @ A
    PGP = P @ G @ P
    res = PA + PA.T - PGP + Q
    scale = 2 * jnp.linalg.norm(PA) + jnp.linalg.norm(PGP) + jnp.linalg.norm(Q)
    return jnp.linalg.norm(res) / scale


def solve_lyapunov(A: Float[Array, "n n"], C: Float[Array, "n n"]) -> Float[Array, "n n"]:
    """X with AᵀX + XA + C = 0, by the n²×n² Kronecker system (small n; GPU-safe)."""
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    L = jnp.kron(A.T, eye) + jnp.kron(eye, A.T)  # row-major vec(AᵀX + XA)
    X = small_linalg.solve(L, -C.reshape(-1)).reshape(n, n)
    return 0.5 * (X + X.T)


def _sign_iteration(H, max_iter, tol):
    n2 = H.shape[0]

    def cond(state):
        _, k, change = state
        return (k < max_iter) & (change > tol)

    def body(state):
        W, k, _ = state
        W_inv, logdet = small_linalg.inverse_and_log_abs_det(W)
        c = jnp.exp(-logdet / n2)  # |det W|^(-1/2n): Byers' determinant scaling
        W_next = 0.5 * (c * W + W_inv / c)
        change = jnp.linalg.norm(W_next - W) / jnp.linalg.norm(W_next)
        return W_next, k + 1, change

    W, k, change = jax.lax.while_loop(cond, body, (H, jnp.array(0), jnp.array(jnp.inf)))
    return W, k, change <= tol


def _is_stabilising(A, B, R, P) -> Array:
    """Whether A − BR⁻¹BᵀP is Hurwitz: by Lyapunov's theorem, iff the solution X of
    A_cᵀX + XA_c + I = 0 is positive definite (elimination pivots: GPU-safe)."""
    Ac = A - B @ small_linalg.solve(R, B.T @ P)
    X = solve_lyapunov(Ac, jnp.eye(A.shape[0], dtype=A.dtype))
    return small_linalg.is_positive_definite(X)


def _kleinman_step(A, B, Q, R, P):
    K = small_linalg.solve(R, B.T @ P)
    Ac = A - B @ K
    return solve_lyapunov(Ac, Q + K.T @ R @ K)


def _solve(A, B, Q, R, max_iter, tol, refine_steps):
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    G = B @ small_linalg.solve(R, B.T)
    H = jnp.block([[A, -G], [-Q, -A.T]])
    W, iterations, settled = _sign_iteration(H, max_iter, tol)
    # Stable subspace: (W + I)[I; P] = 0, i.e. [W12; W22 + I] P = −[W11 + I; W21].
    lhs = jnp.concatenate([W[:n, n:], W[n:, n:] + eye])
    rhs = -jnp.concatenate([W[:n, :n] + eye, W[n:, :n]])
    P = small_linalg.lstsq(lhs, rhs)
    P = 0.5 * (P + P.T)
    for _ in range(refine_steps):
        P = _kleinman_step(A, B, Q, R, P)
    return P, iterations, settled


@functools.partial(jax.custom_jvp, nondiff_argnums=(4, 5, 6))
def _care(A, B, Q, R, max_iter, tol, refine_steps):
    P, iterations, settled = _solve(A, B, Q, R, max_iter, tol, refine_steps)
    return P, iterations, settled


@_care.defjvp
def _care_jvp(max_iter, tol, refine_steps, primals, tangents):
    A, B, Q, R = primals
    dA, dB, dQ, dR = tangents
    P, iterations, settled = _care(A, B, Q, R, max_iter, tol, refine_steps)
    R_inv_Bt = small_linalg.solve(R, B.T)
    G = B @ R_inv_Bt
    dG = dB @ R_inv_Bt + R_inv_Bt.T @ dB.T - R_inv_Bt.T @ dR @ R_inv_Bt
    Ac = A - G @ P
    dP = solve_lyapunov(Ac, dA.T @ P + P @ dA + dQ - P @ dG @ P)
    zeros = (jax.custom_derivatives.zero_from_primal(iterations, symbolic_zeros=False),
             jax.custom_derivatives.zero_from_primal(settled, symbolic_zeros=False))
    return (P, iterations, settled), (dP, *zeros)


@functools.partial(jax.jit, static_argnames=("max_iter", "tol", "refine_steps"))
def solve_care(A: Float[Array, "n n"], B: Float[Array, "n m"], Q: Float[Array, "n n"],
               R: Float[Array, "m m"], *, max_iter: int = 100, tol: float = 1e-14,
               refine_steps: int = 2) -> CareSolution:
    """Stabilising solution of PA + AᵀP − PBR⁻¹BᵀP + Q = 0 (thesis eq. ARE).

    **Arguments:** A (n, n), B (n, m), Q (n, n) symmetric ≥ 0, R (m, m) symmetric > 0, with
    (A, B) stabilisable and (A, Q) detectable; `max_iter` and `tol` bound the sign iteration;
    `refine_steps` Newton–Kleinman steps follow it.

    **Returns:** `CareSolution` with P, its relative residual, the iteration count and a
    status. Differentiable in A, B, Q, R (implicit); works under `jit` and `vmap`.
    """
    A, B, Q, R = (jnp.asarray(M, dtype=jnp.float64) for M in (A, B, Q, R))
    P, iterations, settled = _care(A, B, Q, R, max_iter, tol, refine_steps)
    residual = jax.lax.stop_gradient(relative_residual(A, B, Q, R, P))
    finite = jnp.all(jnp.isfinite(P))
    stabilising = jax.lax.stop_gradient(_is_stabilising(A, B, R, P))
    status = jnp.where(
        ~finite | ~(residual <= RESIDUAL_TOL) | ~stabilising, Status.FAILED,
        jnp.where(settled, Status.CONVERGED, Status.MAX_ITERATIONS)).astype(jnp.int32)
    return CareSolution(P=P, residual=residual, iterations=iterations, status=status)


def lqr_gain(A, B, Q, R, **kwargs) -> tuple[Float[Array, "m n"], CareSolution]:
    """Infinite-time LQR gain K = R⁻¹BᵀP (thesis eq. OPTIMAL_CNTRL) and the CARE solution."""
    sol = solve_care(A, B, Q, R, **kwargs)
    return small_linalg.solve(jnp.asarray(R, dtype=jnp.float64), B.T @ sol.P), sol
