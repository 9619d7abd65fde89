"""The JAX CARE solver against SciPy (refined independently), residuals, vmap and derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla
from jax.test_util import check_grads

import sff_jax as sj
from sff_jax._control.care import lqr_gain

MU = sj.MU_EARTH_KM3_S2


def _hcw(a):
    A = np.asarray(sj.hcw_matrix(np.sqrt(MU / a**3)))
    return A, np.asarray(sj.HILL_B)


def _residual(A, B, Q, R, P):
    G = B @ np.linalg.solve(R, B.T)
    res = P @ A + A.T @ P - P @ G @ P + Q
    return np.linalg.norm(res) / (2 * np.linalg.norm(P @ A) + np.linalg.norm(P @ G @ P)
                                  + np.linalg.norm(Q))


def _scipy_refined(A, B, Q, R, steps=3):
    """SciPy's Schur-based CARE, then Newton–Kleinman steps with SciPy's Bartels–Stewart
    Lyapunov solver: an independent route to the same P, accurate to round-off."""
    P = sla.solve_continuous_are(A, B, Q, R)
    for _ in range(steps):
        K = np.linalg.solve(R, B.T @ P)
        Ac = A - B @ K
        P = sla.solve_continuous_lyapunov(Ac.T, -(Q + K.T @ R @ K))
        P = 0.5 * (P + P.T)
    return P


@pytest.mark.parametrize("a", [7000.0, 10000.0, 20000.0, 42000.0])
@pytest.mark.parametrize("r", [1e8, 1e9, 1e10, 1e11])
def test_care_on_hcw_with_thesis_weights(a, r):
    A, B = _hcw(a)
    Q, R = np.eye(6), r * np.eye(3)
    sol = sj.solve_care(A, B, Q, R)
    P = np.asarray(sol.P)
    assert int(sol.status) == sj.Status.CONVERGED
    assert float(sol.residual) <= 1e-10
    assert _residual(A, B, Q, R, P) <= 1e-10  # recomputed here in NumPy
    reference = _scipy_refined(A, B, Q, R)
    assert np.linalg.norm(P - reference) / np.linalg.norm(reference) <= 1e-10
    # Raw SciPy is itself only as good as its residual (≈5e-6 at R = 1e11): agreement within
    # a margin of its own error estimate, cond(P)·residual.
    raw = sla.solve_continuous_are(A, B, Q, R)
    bound = max(1e-10, 10 * np.linalg.cond(raw) * _residual(A, B, Q, R, raw))
    assert np.linalg.norm(P - raw) / np.linalg.norm(raw) <= bound


def _random_system(seed, n, m):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((n, n))
    Q = C.T @ C + 1e-3 * np.eye(n)
    S = rng.standard_normal((m, m))
    R = S @ S.T + m * np.eye(m)
    return A, B, Q, R


@pytest.mark.parametrize("seed, n, m", [(0, 4, 2), (1, 6, 3), (2, 8, 2), (3, 5, 5), (4, 3, 1)])
def test_care_on_random_stabilisable_systems(seed, n, m):
    A, B, Q, R = _random_system(seed, n, m)
    sol = sj.solve_care(A, B, Q, R)
    assert int(sol.status) == sj.Status.CONVERGED
    assert float(sol.residual) <= 1e-10
    reference = _scipy_refined(A, B, Q, R)
    np.testing.assert_allclose(sol.P, reference, rtol=1e-9, atol=1e-10 * np.abs(reference).max())
    K, _ = lqr_gain(A, B, Q, R)
    closed = A - B @ np.asarray(K)
    assert np.max(np.linalg.eigvals(closed).real) < 0  # stabilising


def test_jit_and_vmap_equal_single_solves():
    batch = [_random_system(s, 5, 2) for s in range(6)]
    stacked = [np.stack(m) for m in zip(*batch, strict=True)]
    solve_p = jax.jit(jax.vmap(lambda A, B, Q, R: sj.solve_care(A, B, Q, R).P))
    P_batch = solve_p(*stacked)
    for k, system in enumerate(batch):
        np.testing.assert_allclose(P_batch[k], sj.solve_care(*system).P, rtol=1e-12,
                                   atol=1e-12)
    # The thesis R sweep as one vmapped call.
    A, B = _hcw(10000.0)
    rs = jnp.array([1e8, 1e9, 1e10, 1e11])
    sweep = jax.vmap(lambda r: sj.solve_care(A, B, jnp.eye(6), r * jnp.eye(3)))(rs)
    assert sweep.P.shape == (4, 6, 6) and np.all(np.asarray(sweep.residual) <= 1e-10)
    for k, r in enumerate(rs):
        single = sj.solve_care(A, B, np.eye(6), r * np.eye(3)).P
        assert np.linalg.norm(sweep.P[k] - single) <= 1e-12 * np.linalg.norm(single)


def _fd(f, x, h):
    return (f(x - 2 * h) - 8 * f(x - h) + 8 * f(x + h) - f(x + 2 * h)) / (12 * h)


def test_care_gradients_match_finite_differences():
    """Implicit derivatives of P (through the CARE, not the iterations) against fourth-order
    central differences, w.r.t. the orbit rate (via A) and the control weight R."""
    B = sj.HILL_B

    def p_entry(w, r, i, j):
        return sj.solve_care(sj.hcw_matrix(w), B, jnp.eye(6), r * jnp.eye(3)).P[i, j]

    w0, r0 = float(np.sqrt(MU / 1e12)), 1e9
    for i, j in [(0, 0), (1, 2), (3, 3), (4, 5)]:
        g_w, g_r = jax.grad(p_entry, argnums=(0, 1))(w0, r0, i, j)
        fd_w = _fd(lambda w, i=i, j=j: p_entry(w, r0, i, j), w0, 1e-3 * w0)
        fd_r = _fd(lambda r, i=i, j=j: p_entry(w0, r, i, j), r0, 1e-3 * r0)
        assert float(g_w) == pytest.approx(float(fd_w), rel=1e-6)
        assert float(g_r) == pytest.approx(float(fd_r), rel=1e-6)
        # forward mode gives the same
        assert float(jax.jacfwd(p_entry, argnums=1)(w0, r0, i, j)) == pytest.approx(
            float(g_r), rel=1e-10)


def test_care_check_grads_both_modes_on_random_system():
    A, B, Q, R = (jnp.asarray(m) for m in _random_system(7, 4, 2))
    check_grads(lambda A, B, Q, R: sj.solve_care(A, B, Q, R).P, (A, B, Q, R), order=1,
                modes=("fwd", "rev"), eps=1e-6, atol=1e-6, rtol=1e-6)


def test_unstabilisable_system_reports_failure_not_a_quiet_nan():
    A = np.diag([1.0, 2.0])  # unstable and B cannot reach it
    B = np.zeros((2, 1))
    sol = sj.solve_care(A, B, np.eye(2), np.eye(1))
    assert int(sol.status) != sj.Status.CONVERGED
