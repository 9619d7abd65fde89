"""The four models (docs/models.md) against independent truth (NumPy/SciPy, `reference.py`)."""

from decimal import Decimal, localcontext

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference
from scipy.integrate import solve_ivp

import sff_jax as sj

MU = sj.MU_EARTH_KM3_S2
TIGHT = {"rtol": 1e-15, "atol": 1e-15}
"""Free drift over a whole orbit at ρ = 100 km to 1e-8 km is a relative accuracy of 1e-10 on a
trajectory whose along-track error grows secularly: it needs tolerances below the defaults."""


def _scenario(a, e, rho, *, i=30.0, raan=20.0, argp=40.0, nu0=10.0, j2=False, a_off=0.3,
              b_off=0.1, m=1.0, n=0.5):
    return sj.Scenario(
        chief=sj.ChiefElements(a, e, i, raan, argp, nu0),
        initial=sj.RelativeOrbit(rho, 45.0, a_off * rho, b_off * rho, m, n),
        final=sj.RelativeOrbit(1.0, 0.0), tf_s=100.0, dt_s=1.0, j2=j2, mu_km3_s2=MU)


def _position_error(a, b):
    return np.max(np.linalg.norm((np.asarray(a) - np.asarray(b))[:, 0::2], axis=1))


@pytest.mark.parametrize("e, a", [(0.0, 10000.0), (0.15, 10000.0), (0.5, 20000.0)])
@pytest.mark.parametrize("rho", [1.0, 100.0])
def test_kepler_model_matches_inertial_truth_over_one_orbit(e, a, rho):
    scenario = _scenario(a, e, rho)
    p = scenario.params()
    x0 = sj.initial_state(p)
    ts = np.linspace(0.0, 2 * np.pi * np.sqrt(a**3 / MU), 101)[1:]
    kepler = sj.propagate(sj.MODELS["kepler"], p.dynamics, x0, ts, **TIGHT)
    truth = sj.propagate(sj.MODELS["truth"], p.dynamics, x0, ts, **TIGHT)
    closed_form = reference.two_body_hill_trajectory(
        np.asarray(x0), (a, e, *np.radians([30.0, 20.0, 40.0, 10.0])), ts, MU)
    assert _position_error(kepler, truth) <= 1e-8
    # Both against the closed-form two-body solution, which shares no code with them.
    assert _position_error(kepler, closed_form) <= 1e-8
    assert _position_error(truth, closed_form) <= 1e-8


def test_truth_plant_defaults_are_accurate_on_a_transfer():
    """With default tolerances a 2000 s drift at ρ ≈ 5 km is good to far below 1e-6 km."""
    scenario = sj.get_scenario("thesis-mpsp-ecc").replace(mu_km3_s2=MU)
    p = scenario.params()
    x0 = sj.initial_state(p)
    ts = np.linspace(0.0, 2000.0, 11)[1:]
    truth = sj.propagate(sj.MODELS["truth"], p.dynamics, x0, ts)
    closed_form = reference.two_body_hill_trajectory(
        np.asarray(x0), (10000.0, 0.15, 0.0, 0.0, 0.0, np.radians(10.0)), ts, MU)
    assert _position_error(truth, closed_form) <= 1e-9


def test_relative_orbit_closed_form_solves_hcw():
    """Relative-orbit states (docs/conventions.md) at time t equal HCW integrated from the t = 0
    state (and the textbook state-transition solution), with a radial offset so the along-track
    drift term is active."""
    w = np.sqrt(MU / 8000.0**3)
    orbit = sj.RelativeOrbitParams(*map(jnp.asarray, (3.0, 0.4, 0.2, -0.5, 1.2, 0.7)))
    dyn = _scenario(8000.0, 0.0, 1.0).replace(chief=sj.ChiefElements(8000.0, 0.0)).params()
    ts = np.array([10.0, 500.0, 1234.5, 3000.0, 6000.0])
    x0 = sj.relative_orbit_state(orbit, 0.0, w)
    integrated = sj.propagate(sj.MODELS["hcw"], dyn.dynamics, x0, ts)
    closed = np.stack([sj.relative_orbit_state(orbit, t, w) for t in ts])
    textbook = np.stack([reference.hcw_closed_form(np.asarray(x0), w, t) for t in ts])
    assert _position_error(integrated, closed) <= 1e-9
    assert _position_error(textbook, closed) <= 1e-9
    np.testing.assert_allclose(np.asarray(integrated)[:, 1::2], closed[:, 1::2], atol=1e-12)


def test_relative_orbit_velocity_is_the_time_derivative_of_position():
    """Erratum 1: ẋ = ρω cos φ (the factor ω the thesis drops)."""
    w = np.sqrt(MU / 10000.0**3)
    orbit = sj.RelativeOrbitParams(*map(jnp.asarray, (2.0, 1.0, 0.3, 0.1, 1.5, -0.4)))
    t = 777.0
    x = sj.relative_orbit_state(orbit, t, w)
    dxdt = jax.jacfwd(sj.relative_orbit_state, argnums=1)(orbit, t, w)
    np.testing.assert_allclose(dxdt[0::2], x[1::2], rtol=1e-13, atol=1e-16)


def _nonlinear_minus_linear(rho, e):
    scenario = _scenario(10000.0, e, rho, i=0.0, raan=0.0, argp=0.0, a_off=0.0, b_off=0.0)
    p = scenario.params()
    x0 = sj.initial_state(p)
    ts = np.linspace(0.0, 2000.0, 21)[1:]
    nonlinear = sj.propagate(sj.MODELS["kepler"], p.dynamics, x0, ts)
    linear = sj.propagate(sj.MODELS["hcw"], p.dynamics, x0, ts)
    return _position_error(nonlinear, linear)


@pytest.mark.parametrize("eccentricity_per_km", [0.0, 1e-4])
def test_nonlinear_tends_to_hcw_like_rho_squared(eccentricity_per_km):
    """e → 0 together with ρ → 0 (e = c·ρ): the model-2/model-1 difference is O(ρ² + eρ)."""
    rhos = np.array([0.1, 0.2, 0.4, 0.8, 1.6, 3.2])
    errors = np.array([_nonlinear_minus_linear(r, eccentricity_per_km * r) for r in rhos])
    order = np.polyfit(np.log(rhos), np.log(errors), 1)[0]
    assert order == pytest.approx(2.0, abs=0.05)


# --- J2 ------------------------------------------------------------------------------------

def _j2_numpy(r, mu, j2, r_e):
    x, y, z = r
    rn = np.linalg.norm(r)
    k = 1.5 * j2 * mu * r_e**2 / rn**5
    return -k * np.array([x * (1 - 5 * z**2 / rn**2), y * (1 - 5 * z**2 / rn**2),
                          z * (3 - 5 * z**2 / rn**2)])


def _keplerian_chief_with_differential_j2(scenario, ts):
    """What model 3 claims to be, built independently: the chief on its two-body orbit, the
    deputy in ECI feeling two-body gravity plus J2(deputy) − J2(chief), integrated by SciPy's
    DOP853 and mapped to the Keplerian Hill frame."""
    c = scenario.chief
    mu, j2, r_e = scenario.mu_km3_s2, sj.J2_EARTH, sj.R_EARTH_KM
    elements = (c.a_km, c.e, *np.radians([c.i_deg, c.raan_deg, c.argp_deg, c.nu0_deg]))
    r_c0, v_c0 = reference.elements_to_rv(*elements, mu)
    x0 = np.asarray(sj.initial_state(scenario.params()))
    r_d0, v_d0 = reference.hill_to_eci(x0, r_c0, v_c0)

    def rhs(t, y):
        r_c, _ = reference.kepler_propagate(r_c0, v_c0, t, mu)
        d = y[:3]
        r_d = r_c + d
        acc = (-mu * r_d / np.linalg.norm(r_d) ** 3 + mu * r_c / np.linalg.norm(r_c) ** 3
               + _j2_numpy(r_d, mu, j2, r_e) - _j2_numpy(r_c, mu, j2, r_e))
        return np.concatenate([y[3:], acc])

    y0 = np.concatenate([r_d0 - r_c0, v_d0 - v_c0])
    sol = solve_ivp(rhs, (0.0, ts[-1]), y0, method="DOP853", t_eval=ts, rtol=1e-13, atol=1e-15)
    out = []
    for t, y in zip(ts, sol.y.T, strict=True):
        r_c, v_c = reference.kepler_propagate(r_c0, v_c0, t, mu)
        out.append(reference.eci_to_hill(r_c + y[:3], v_c + y[3:], r_c, v_c))
    return np.array(out)


def _j2_difference_decimal(r_chief, delta):
    """J2(r_c + δ) − J2(r_c) (km/s²) from the float64 inputs taken exactly, in 60-digit
    `decimal` arithmetic: the plain difference, whose cancellation costs nothing at this
    precision."""
    with localcontext() as ctx:
        ctx.prec = 60
        scale = Decimal(-1.5) * Decimal(sj.J2_EARTH) * Decimal(MU) * Decimal(sj.R_EARTH_KM) ** 2

        def j2(r):
            r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
            s2 = r[2] * r[2] / r2
            k = scale / (r2 * r2 * r2.sqrt())
            return [k * r[0] * (1 - 5 * s2), k * r[1] * (1 - 5 * s2), k * r[2] * (3 - 5 * s2)]

        rc = [Decimal(float(x)) for x in r_chief]
        rd = [a + Decimal(float(b)) for a, b in zip(rc, delta, strict=True)]
        return np.array([float(a - b) for a, b in zip(j2(rd), j2(rc), strict=True)])


@pytest.mark.parametrize("separation_km", [1e-6, 1e-3, 1.0, 100.0, 3000.0])
def test_relative_j2_acceleration_keeps_full_precision(separation_km):
    """The J2 difference of models 3 and 4 against 60-digit truth, at separations from a
    millimetre's thousandth to 3000 km and chief radii from 6600 to 42000 km: within 4e-15 of
    its largest component (the plain difference in float64 is ~3e-11 off at 1 km). Its
    derivatives, forward and reverse, are those of the plain difference, and in J2 exact."""
    rng = np.random.default_rng(int(separation_km * 1e6))
    worst = 0.0
    for _ in range(40):
        r_chief = rng.normal(size=3)
        r_chief *= rng.uniform(6600.0, 42000.0) / np.linalg.norm(r_chief)
        delta = rng.normal(size=3)
        delta *= separation_km / np.linalg.norm(delta)
        truth = _j2_difference_decimal(r_chief, delta)
        got = np.asarray(sj.relative_j2_acceleration(jnp.array(r_chief), jnp.array(delta), MU,
                                                     sj.J2_EARTH, sj.R_EARTH_KM))
        worst = max(worst, float(np.max(np.abs(got - truth)) / np.max(np.abs(truth))))
    assert worst <= 4e-15
    args = (jnp.array(r_chief), jnp.array(delta), MU, sj.J2_EARTH, sj.R_EARTH_KM)

    def plain(r_c, d, mu, j2, r_e):
        return sj.j2_acceleration(r_c + d, mu, j2, r_e) - sj.j2_acceleration(r_c, mu, j2, r_e)

    expected = jax.jacfwd(plain, argnums=(0, 1, 2, 3, 4))(*args)
    # the scale of each derivative's terms: the J2 acceleration's own, at the chief (its
    # derivatives in r_c and in the constants are differences of two such terms)
    at_chief = jax.jacfwd(sj.j2_acceleration, argnums=(0, 1, 2, 3))(args[0], *args[2:])
    at_chief = (at_chief[0], *at_chief)  # r_c and δ: both the gradient in position
    for jacobian in (jax.jacfwd, jax.jacrev):
        got = jacobian(sj.relative_j2_acceleration, argnums=(0, 1, 2, 3, 4))(*args)
        for g, e, scale in zip(got, expected, at_chief, strict=True):
            np.testing.assert_allclose(g, e, rtol=0, atol=1e-14 * np.max(np.abs(scale)))
    np.testing.assert_allclose(jax.jacfwd(sj.relative_j2_acceleration, argnums=1)(*args),
                               expected[1], rtol=0, atol=1e-15 * np.max(np.abs(expected[1])))
    # linear in J2, so its derivative in J2 is the difference over J2: against the truth
    d_j2 = jax.jacfwd(sj.relative_j2_acceleration, argnums=3)(*args)
    np.testing.assert_allclose(d_j2, truth / sj.J2_EARTH, rtol=0,
                               atol=4e-15 * np.max(np.abs(truth)) / sj.J2_EARTH)


@pytest.mark.parametrize("name", ["thesis-mpsp-j2", "thesis-gmpsp-j2"])
def test_differential_j2_model_matches_its_inertial_construction(name):
    scenario = sj.get_scenario(name)
    ts = np.linspace(0.0, scenario.tf_s, 21)[1:]
    model3 = sj.propagate(sj.MODELS["j2"], scenario.dynamics_params(),
                          sj.initial_state(scenario.params()), ts)
    assert _position_error(model3, _keplerian_chief_with_differential_j2(scenario, ts)) <= 1e-8


def _chief_j2_frame_drift(scenario, rho_max):
    """Order of the Hill-frame error of model 3: the real chief's frame turns about the radial
    axis at r·a_n/h (a_n ≤ (3/2)J2 μ R_E²/r⁴), which model 3 leaves out; over t_f it tilts the
    frame by that rate × t_f, moving a deputy at distance ρ by ρ × the tilt."""
    c = scenario.chief
    mu = scenario.mu_km3_s2
    r_p = c.a_km * (1 - c.e)
    h = np.sqrt(mu * c.a_km * (1 - c.e**2))
    a_n_max = 1.5 * sj.J2_EARTH * mu * sj.R_EARTH_KM**2 / r_p**4
    return rho_max * r_p * a_n_max / h * scenario.tf_s


@pytest.mark.parametrize("name, reported_km", [("thesis-mpsp-j2", 5.9e-4),
                                               ("thesis-gmpsp-j2", 9.8e-3)])
def test_differential_j2_model_against_inertial_j2_truth(name, reported_km):
    """Model 3 is an approximation: its residual against the J2 truth is the chief's own J2
    motion. Bounded by the frame-drift estimate, and the figure the README states holds."""
    scenario = sj.get_scenario(name)
    p = scenario.params()
    x0 = sj.initial_state(p)
    ts = np.linspace(0.0, scenario.tf_s, 201)[1:]
    truth = np.asarray(sj.propagate(sj.MODELS["truth"], p.dynamics, x0, ts))
    model3 = sj.propagate(sj.MODELS["j2"], p.dynamics, x0, ts)
    model2 = sj.propagate(sj.MODELS["kepler"], p.dynamics, x0, ts)
    err3, err2 = _position_error(model3, truth), _position_error(model2, truth)
    bound = _chief_j2_frame_drift(scenario, np.max(np.linalg.norm(truth[:, 0::2], axis=1)))
    assert 0.1 * bound <= err3 <= bound
    assert err3 == pytest.approx(reported_km, rel=0.05)
    assert err3 < err2  # modelling differential J2 helps, but does not close the gap


def test_truth_output_map_round_trips():
    scenario = _scenario(12000.0, 0.3, 7.0, j2=True)
    p = scenario.params().dynamics
    x = jnp.array([1.0, 1e-3, -2.0, 2e-3, 0.5, -1e-4])
    np.testing.assert_allclose(sj.truth_to_hill(sj.truth_initial_state(x, p), p), x,
                               rtol=1e-12, atol=1e-15)


def test_truth_plant_applies_thrust_in_the_hill_frame():
    """On an equatorial circular chief, a constant radial thrust over a short time moves the
    deputy radially by ½at² (plus higher orders in the orbit rate), nothing out of plane."""
    scenario = _scenario(7000.0, 0.0, 0.0, i=0.0, raan=0.0, argp=0.0, a_off=0.0, b_off=0.0)
    p = scenario.params().dynamics
    u = jnp.array([1e-6, 0.0, 0.0])
    traj = sj.simulate(sj.MODELS["truth"], p, jnp.zeros(6), jnp.tile(u, (10, 1)), 1.0)
    lin = sj.simulate(sj.MODELS["hcw"], p, jnp.zeros(6), jnp.tile(u, (10, 1)), 1.0)
    assert float(traj.states[-1, 0]) == pytest.approx(0.5 * 1e-6 * 100.0, rel=1e-4)
    np.testing.assert_allclose(traj.states[:, 4:], 0.0, atol=1e-18)
    np.testing.assert_allclose(traj.states, lin.states, atol=1e-12)
