"""Kepler's equation and orbit geometry against closed forms and finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference

import sff_jax as sj
from sff_jax._dynamics.kepler import hill_rotation_from_rv, keplerian_hill_rotation, true_to_mean

ECCENTRICITIES = [0.0, 1e-6, 0.15, 0.5, 0.9, 0.99]


@pytest.mark.parametrize("e", ECCENTRICITIES)
def test_kepler_equation_residual_at_round_off(e):
    m = jnp.linspace(-20.0, 20.0, 2001)
    ecc = jax.vmap(sj.solve_kepler, in_axes=(0, None))(m, e)
    residual = ecc - e * jnp.sin(ecc) - m
    assert jnp.max(jnp.abs(residual)) <= 8 * jnp.finfo(jnp.float64).eps * 20.0


@pytest.mark.parametrize("e", ECCENTRICITIES)
def test_kepler_keeps_relative_accuracy_near_perigee(e):
    """Against the series E = M/(1 − e) − e M³/(6(1 − e)⁴), whose next term is below 1e-18
    relative on these M, densely on both sides of the solver's switch from Newton to the
    series at |M| = 1e-9 (1 − e)^{3/2}. Newton's residual is rounded like M, which near
    perigee is (1 − e)E, so its relative error grows like eps/(1 − e)."""
    top = -9.0 if e > 0.9 else -6.0
    switch = np.log10(1e-9 * (1 - e) ** 1.5) if e > 0 else -9.0
    mags = np.concatenate([np.logspace(-300, switch - 1, 100), np.logspace(switch - 1, top, 600)])
    m = np.concatenate([mags, -mags])
    ecc = np.asarray(jax.vmap(sj.solve_kepler, in_axes=(0, None))(jnp.asarray(m), e))
    series = m / (1 - e) - e * m**3 / (6 * (1 - e) ** 4)
    assert np.max(np.abs(ecc / series - 1)) <= 4e-16 / (1 - e)


@pytest.mark.parametrize("m0", [1.234, 7.5, -20.1, 1e-12])
@pytest.mark.parametrize("e", [0.0, 0.15, 0.5, 0.9])
def test_kepler_derivatives_match_finite_differences(e, m0):
    """Beyond one turn (M reduced to [−π, π]) and on the near-perigee series too."""
    h = 1e-6 * max(abs(m0), 1e-6)
    de_dm, de_de = jax.grad(sj.solve_kepler, argnums=(0, 1))(m0, e)
    fd_m = (sj.solve_kepler(m0 + h, e) - sj.solve_kepler(m0 - h, e)) / (2 * h)
    e_h = min(1e-6, (1 - e) / 10)
    if e > 0:
        fd_e = (sj.solve_kepler(m0, e + e_h) - sj.solve_kepler(m0, e - e_h)) / (2 * e_h)
        assert de_de == pytest.approx(float(fd_e), rel=1e-7)
    assert de_dm == pytest.approx(float(fd_m), rel=1e-7)


def test_integer_eccentricity_is_differentiable():
    """e = 0 given as an integer: values and derivatives as for 0.0 (the circular orbit's
    E = M, ν = n t)."""
    assert float(jax.grad(sj.solve_kepler)(1.0, 0)) == 1.0
    assert float(jax.jacfwd(sj.solve_kepler)(1.0, 0)) == 1.0
    n = np.sqrt(398600.0 / 7000.0**3)
    d_sin_nu = jax.grad(lambda t: sj.true_anomaly_at(t, 7000.0, 0, 0.0, 398600.0)[1])(10.0)
    assert float(d_sin_nu) == pytest.approx(n * np.cos(n * 10.0), rel=1e-14)


def test_true_anomaly_round_trip_and_period():
    a, e, mu, nu0 = 12000.0, 0.3, 398600.4418, 0.7
    period = 2 * np.pi * np.sqrt(a**3 / mu)
    c0, s0 = sj.true_anomaly_at(0.0, a, e, nu0, mu)
    c1, s1 = sj.true_anomaly_at(period, a, e, nu0, mu)
    np.testing.assert_allclose([c0, s0], [np.cos(nu0), np.sin(nu0)], atol=1e-14)
    np.testing.assert_allclose([c1, s1], [np.cos(nu0), np.sin(nu0)], atol=1e-12)
    # Mean anomaly advances at the mean motion (Kepler's third law).
    c, s = sj.true_anomaly_at(1000.0, a, e, nu0, mu)
    m1 = true_to_mean(jnp.arctan2(s, c), e)
    n = np.sqrt(mu / a**3)
    np.testing.assert_allclose(np.mod(m1 - true_to_mean(nu0, e), 2 * np.pi), n * 1000.0,
                               rtol=1e-12)


def test_elements_to_rv_matches_reference_and_hill_rotation():
    a, e, i, raan, argp, nu, mu = 9000.0, 0.2, 0.9, 0.4, 1.1, 2.3, 398600.4418
    r, v = sj.elements_to_rv(a, e, i, raan, argp, jnp.cos(nu), jnp.sin(nu), mu)
    r_ref, v_ref = reference.elements_to_rv(a, e, i, raan, argp, nu, mu)
    np.testing.assert_allclose(r, r_ref, rtol=1e-14, atol=1e-10)
    np.testing.assert_allclose(v, v_ref, rtol=1e-14, atol=1e-14)
    # The Keplerian Hill rotation from (i, Ω, θ) equals the one built from r and v.
    np.testing.assert_allclose(keplerian_hill_rotation(i, raan, argp + nu),
                               hill_rotation_from_rv(r, v), atol=1e-14)


@pytest.mark.parametrize("elements", [
    (9000.0, 0.2, 0.9, 0.4, 1.1, 2.3),
    (42164.0, 0.0, 0.3, 1.0, 0.0, 0.5),     # circular: ω undefined
    (7000.0, 0.1, 0.0, 0.0, 0.7, -1.0),     # equatorial: Ω undefined
    (7000.0, 0.0, 0.0, 0.0, 0.0, 2.0),      # circular equatorial
    (26000.0, 0.7, 1.1, 4.0, 5.0, 3.0),
])
def test_rv_to_elements_inverts_elements_to_rv(elements):
    a, e, i, raan, argp, nu = elements
    mu = 398600.4418
    r, v = sj.elements_to_rv(a, e, i, raan, argp, jnp.cos(nu), jnp.sin(nu), mu)
    back = sj.rv_to_elements(r, v, mu)
    r2, v2 = sj.elements_to_rv(*back[:5], jnp.cos(back[5]), jnp.sin(back[5]), mu)
    np.testing.assert_allclose(r2, r, rtol=1e-12, atol=1e-8)
    np.testing.assert_allclose(v2, v, rtol=1e-12, atol=1e-12)
    assert float(back[0]) == pytest.approx(a, rel=1e-12)
    assert float(back[1]) == pytest.approx(e, abs=1e-12)
    assert float(back[2]) == pytest.approx(i, abs=1e-12)
    if e > 0 and i > 0:
        np.testing.assert_allclose(np.mod(np.array(back[3:]) - np.array([raan, argp, nu]) + np.pi,
                                          2 * np.pi) - np.pi, 0.0, atol=1e-9)
