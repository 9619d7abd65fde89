"""The thesis' J2 forms (`sff_jax/_dynamics/thesis_j2.py`) against the exact differential J2
the product uses (`hill_models.differential_j2_acceleration`), on the J2 presets.

(a) The Hill-frame expression in (r, i, θ) is exact: at the chief it equals the ECI
    `j2_acceleration` rotated into the chief's Hill frame to round-off.
(b) Eq. J2_MODEL1 (deputy minus chief of that expression, both read in the chief's Hill frame,
    with exact osculating deputy elements) is not: its gap to the exact model is the deputy's
    J2 acceleration times the misalignment of the deputy's own Hill frame with the chief's, an
    angle of order ρ/r. The differential acceleration is itself of order (ρ/r)|a_J2|, so the
    relative gap tends to a non-zero, ρ-independent limit as ρ → 0 (≈ 11–52 % over an orbit,
    median 28 %, on both presets). The tests pin the gap three ways: as an exact identity, as a
    first-order prediction derived from the relative state alone, and as the measured band.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sff_jax as sj
from sff_jax._dynamics.gravity import j2_acceleration
from sff_jax._dynamics.hill_models import (
    differential_j2_acceleration,
    keplerian_chief,
    keplerian_chief_frame,
)
from sff_jax._dynamics.kepler import elements_to_rv, hill_rotation_from_rv
from sff_jax._dynamics.thesis_j2 import (
    deputy_inertial_state,
    element_differential_j2,
    hill_j2_acceleration,
    osculating_radius_inclination_latitude,
)

J2_PRESETS = ("thesis-mpsp-j2", "thesis-gmpsp-j2")
SEPARATIONS_KM = (0.5, 5.0, 50.0)
N_PHASES = 400
"""Chief phases sampled over one orbit, for each of the preset's two relative-orbit shapes."""


def _dynamics(name):
    return sj.get_scenario(name).params()


def _period(d):
    return 2 * np.pi / float(d.mean_motion)


def _unit_states(p):
    """Times over one chief orbit and the preset's initial and final relative-orbit states at
    those times, each scaled to |ρ| = 1 km (a homothety of an HCW orbit is one: scaling by s
    gives the same geometry at separation s exactly)."""
    d = p.dynamics
    ts = jnp.linspace(0.0, _period(d), N_PHASES, endpoint=False)
    states = jnp.concatenate([
        jax.vmap(lambda t, o=orbit: sj.relative_orbit_state(o, t, d.mean_motion))(ts)
        for orbit in (p.initial, p.final)])
    states = states / jnp.linalg.norm(states[:, 0::2], axis=1, keepdims=True)
    return jnp.concatenate([ts, ts]), states


def _chief_hill_j2(t, d):
    """(thesis expression at the chief, exact ECI J2 rotated into the chief's Hill frame)."""
    chief = keplerian_chief(t, d)
    r_c, _, _, cos_nu, sin_nu = chief
    r_eci, rot = keplerian_chief_frame(chief, d)
    theta_c = d.argp + jnp.arctan2(sin_nu, cos_nu)
    return (hill_j2_acceleration(r_c, d.i, theta_c, d.mu, d.j2, d.r_e),
            rot @ j2_acceleration(r_eci, d.mu, d.j2, d.r_e))


def _printed_j2_model1(t, X, d):
    """Eq. J2_MODEL1 exactly as printed: −(3μR_e²J2/2){J(i_c,θ_c)/r_c⁴ − J(i_d,θ_d)/r_d⁴},
    J = (1 − 3 sin²i sin²θ, sin²i sin θ cos θ, sin i sin θ cos i) (same exact elements)."""
    def printed_j(i, th):
        return jnp.stack([1 - 3 * jnp.sin(i) ** 2 * jnp.sin(th) ** 2,
                          jnp.sin(i) ** 2 * jnp.sin(th) * jnp.cos(th),
                          jnp.sin(i) * jnp.sin(th) * jnp.cos(i)])
    r_c, _, _, cos_nu, sin_nu = keplerian_chief(t, d)
    theta_c = d.argp + jnp.arctan2(sin_nu, cos_nu)
    r_d, i_d, theta_d = osculating_radius_inclination_latitude(*deputy_inertial_state(t, X, d))
    return (-1.5 * d.mu * d.r_e**2 * d.j2
            * (printed_j(d.i, theta_c) / r_c**4 - printed_j(i_d, theta_d) / r_d**4))


def _gap_quantities(t, X, d):
    """Per sample: relative gap |M − E|/|E| (M = J2_MODEL1, E = exact), the residual of the
    exact identity M − E = (C_d Cᵀ − I) C a_d, the residual of the first-order prediction, both
    relative to |M − E|, the printed J2_MODEL1's relative error, and |E|/|E + (M − E)|."""
    exact = differential_j2_acceleration(t, X, d)
    model = element_differential_j2(t, X, d)
    gap = model - exact
    gap_norm = jnp.linalg.norm(gap)

    # Exact: the chief term cancels (its expression is exact) and the deputy's (exact in its own
    # osculating Hill frame C_d) is read in the chief's frame C instead: gap = (C_d − C) a_d.
    r_dep, v_dep = deputy_inertial_state(t, X, d)
    chief = keplerian_chief(t, d)
    _, rot = keplerian_chief_frame(chief, d)
    rot_dep = hill_rotation_from_rv(r_dep, v_dep)
    a_dep = j2_acceleration(r_dep, d.mu, d.j2, d.r_e)
    identity_residual = jnp.linalg.norm(gap - (rot_dep - rot) @ a_dep) / gap_norm

    # First order in ρ/r, from the Hill state alone: the deputy's frame is the chief's rotated by
    # δφ = ((r ż − z ṙ)/(r² ν̇), −z/r, y/r) (its radial axis tilts by ρ_⊥/r, its orbit normal by
    # δh_⊥/h with δh = ρ × v_c + r_c × δv, δv = ρ̇ + ν̇ẑ × ρ), so components read in the wrong
    # frame err by −δφ × a, with a the chief's J2 acceleration in its Hill frame.
    r_c, nu_dot, _, cos_nu, sin_nu = chief
    r_dot = jnp.sqrt(d.mu / (d.a * (1 - d.e**2))) * d.e * sin_nu
    x, _, y, _, z, z_dot = X
    dphi = jnp.stack([(r_c * z_dot - z * r_dot) / (r_c**2 * nu_dot), -z / r_c, y / r_c])
    a_chief = hill_j2_acceleration(r_c, d.i, d.argp + jnp.arctan2(sin_nu, cos_nu),
                                   d.mu, d.j2, d.r_e)
    first_order_residual = jnp.linalg.norm(gap + jnp.cross(dphi, a_chief)) / gap_norm

    printed = _printed_j2_model1(t, X, d)
    return jnp.stack([gap_norm / jnp.linalg.norm(exact), identity_residual,
                      first_order_residual,
                      jnp.linalg.norm(printed - exact) / jnp.linalg.norm(exact),
                      gap_norm / jnp.linalg.norm(model)])


_GAPS = jax.jit(jax.vmap(_gap_quantities, in_axes=(0, 0, None)))


@pytest.fixture(scope="module")
def gaps():
    """{(preset, separation km): per-sample array (5, 2·N_PHASES) of `_gap_quantities`}."""
    out = {}
    for name in J2_PRESETS:
        p = _dynamics(name)
        ts, unit = _unit_states(p)
        for s in SEPARATIONS_KM:
            out[name, s] = np.asarray(_GAPS(ts, s * unit, p.dynamics)).T
    print("\nJ2_MODEL1 vs exact differential J2: |ΔM − ΔE|/|ΔE| over one chief orbit")
    print(f"{'preset':<17}{'ρ km':>6}{'min':>8}{'median':>8}{'max':>8}{'printed (median)':>18}")
    for (name, s), q in out.items():
        print(f"{name:<17}{s:>6g}{q[0].min():>8.3f}{np.median(q[0]):>8.3f}{q[0].max():>8.3f}"
              f"{np.median(q[3]):>18.3f}")
    return out


@pytest.mark.parametrize("name", J2_PRESETS)
def test_hill_expression_at_the_chief_is_exact(name):
    """(a) The thesis' Hill-frame J2 expression (its sign and factors as printed) at the chief
    equals the exact ECI J2 rotated into the chief's Hill frame, over several orbits."""
    d = _dynamics(name).dynamics
    ts = jnp.linspace(-_period(d), 3 * _period(d), 997)
    thesis, exact = jax.jit(jax.vmap(_chief_hill_j2, in_axes=(0, None)))(ts, d)
    rel = np.linalg.norm(thesis - exact, axis=1) / np.linalg.norm(exact, axis=1)
    assert np.max(rel) <= 1e-14
    # Not vacuous: every component is exercised (i = 60°, all latitudes over an orbit).
    assert np.all(np.max(np.abs(np.asarray(exact)), axis=0) > 1e-7)


@pytest.mark.parametrize("name", J2_PRESETS)
def test_hill_expression_at_the_deputy_is_exact_in_its_own_frame(name):
    """With the deputy's exact osculating (r, i, θ) the expression is its exact J2 in its own
    Hill frame: so J2_MODEL1's gap is only the frame in which those components are read."""
    p = _dynamics(name)
    d = p.dynamics
    ts, unit = _unit_states(p)

    def own_frame(t, X):
        r_dep, v_dep = deputy_inertial_state(t, X, d)
        r_d, i_d, theta_d = osculating_radius_inclination_latitude(r_dep, v_dep)
        return (hill_j2_acceleration(r_d, i_d, theta_d, d.mu, d.j2, d.r_e),
                hill_rotation_from_rv(r_dep, v_dep) @ j2_acceleration(r_dep, d.mu, d.j2, d.r_e))

    thesis, exact = jax.jit(jax.vmap(own_frame))(ts, 50.0 * unit)
    rel = np.linalg.norm(thesis - exact, axis=1) / np.linalg.norm(exact, axis=1)
    assert np.max(rel) <= 1e-13


def test_deputy_inertial_state_inverts_the_hill_map():
    """Osculating elements of the zero-offset deputy are the chief's; the inertial state of a
    deputy at ρ is r_c + Cᵀρ and its velocity gives back ρ̇ in the rotating frame."""
    d = _dynamics("thesis-mpsp-j2").dynamics
    t = 1234.5
    r_c, _, _, cos_nu, sin_nu = keplerian_chief(t, d)
    r_eci, v_eci = elements_to_rv(d.a, d.e, d.i, d.raan, d.argp, cos_nu, sin_nu, d.mu)
    r0, v0 = deputy_inertial_state(t, jnp.zeros(6), d)
    np.testing.assert_allclose(r0, r_eci, rtol=0, atol=1e-12)
    np.testing.assert_allclose(v0, v_eci, rtol=0, atol=1e-15)
    r_d, i_d, theta_d = osculating_radius_inclination_latitude(r0, v0)
    np.testing.assert_allclose([r_d, i_d, theta_d],
                               [r_c, d.i, d.argp + np.arctan2(sin_nu, cos_nu)], atol=1e-12)
    # The relative velocity seen in the rotating frame is ρ̇: differentiate C(t)(r_d(t) − r_c(t))
    # along a deputy that moves inertially with the velocity returned (straight line).
    X = jnp.array([1.0, 2e-3, -3.0, 1e-3, 2.0, -4e-3])
    r_dep, v_dep = deputy_inertial_state(t, X, d)

    def rho_at(tau):
        chief = keplerian_chief(tau, d)
        rc_eci, rot = keplerian_chief_frame(chief, d)
        return rot @ (r_dep + v_dep * (tau - t) - rc_eci)

    rho, rho_dot = jax.jvp(rho_at, (jnp.asarray(t),), (jnp.ones(()),))
    np.testing.assert_allclose(rho, X[0::2], atol=1e-11)
    np.testing.assert_allclose(rho_dot, X[1::2], atol=1e-14)


@pytest.mark.parametrize("name", J2_PRESETS)
@pytest.mark.parametrize("s", SEPARATIONS_KM)
def test_j2_model1_gap_is_the_frame_misalignment(gaps, name, s):
    """(b) The gap M − E equals (C_d − C)a_d to round-off, and the first-order prediction
    −δφ × a (derived from the Hill state alone, see `_gap_quantities`) to O(ρ/r): a residual
    of at most 5ρ/r_min of |M − E|, r_min = 8500 km the lower perigee. The leading neglected
    term is δφ × (a_d − a_c), and |a_d − a_c| ≲ 4.3(ρ/r)|a_J2| on these orbits (measured 1.8–4.3):
    the residual measured is 3.9–4.0ρ/r_min, linear in ρ. So the gap is non-zero, has the
    right sign (swapping M and E doubles the residual to 2), and is of order (ρ/r)|a_J2|."""
    q = gaps[name, s]
    assert np.max(q[1]) <= 1e-9
    r_min = 10000.0 * (1 - 0.15)
    assert np.max(q[2]) <= 5 * s / r_min


@pytest.mark.parametrize("name", J2_PRESETS)
@pytest.mark.parametrize("s", SEPARATIONS_KM)
def test_j2_model1_relative_gap_band(gaps, name, s):
    """(b) The relative gap |M − E|/|E| of J2_MODEL1 does not shrink with ρ: both are first order
    in ρ (the misalignment angle ≈ ρ/r against the J2 gradient ≈ 2–4 |a_J2|/r), so it tends to a
    phase-dependent limit, with corrections O(ρ/r). Measured over one orbit on both presets:
    11–52 %, median 28 %, the same to 3e-4 at 0.5 and 5 km. The band is that measurement with a
    small margin: a zero gap, swapped roles (|M − E|/|M|: median ≈ 36 %, max 85–92 %), the
    printed J2_MODEL1 (median ≈ 161 %; its sign error alone ≈ 180 %) or a gap shrinking like
    ρ/r all fall outside it."""
    rel = gaps[name, s][0]
    assert 0.09 <= rel.min() and rel.max() <= 0.56
    assert 0.45 <= rel.max()
    assert 0.26 <= np.median(rel) <= 0.30
    # ρ-independence to O(ρ/r): the same homothetic states at 0.5 km.
    base = gaps[name, SEPARATIONS_KM[0]][0]
    assert np.max(np.abs(rel - base)) <= 2 * s / 10000.0
    # The thesis' J2_MODEL1 as printed (chief minus deputy, y/z entries halved) is far worse:
    # wrong by more than the whole differential acceleration at every sample.
    assert np.min(gaps[name, s][3]) >= 1.0


def test_printed_j2_model1_errata():
    """The two errors of the printed J2_MODEL1, isolated where the thesis' frame approximation
    is exact: a deputy offset only radially (y = z = 0) and moving in the chief's plane (ż = 0)
    has the chief's radial axis and orbit normal, so its Hill frame is the chief's. There the
    corrected model equals the exact differential J2 to round-off, and the printed one is
    −(1, ½, ½) times it: the bracket is chief − deputy (sign), and J_y, J_z miss a factor 2."""
    d = _dynamics("thesis-mpsp-j2").dynamics
    for t in (0.0, 321.0, 2500.0, 7000.0):
        nu_dot = keplerian_chief(t, d)[1]
        X = jnp.array([2.0, 1e-3, 0.0, -1.5 * nu_dot * 2.0, 0.0, 0.0])
        exact = np.asarray(differential_j2_acceleration(t, X, d))
        corrected = np.asarray(element_differential_j2(t, X, d))
        printed = np.asarray(_printed_j2_model1(t, X, d))
        scale = np.linalg.norm(exact)
        assert scale > 1e-12
        np.testing.assert_allclose(corrected, exact, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(printed, -np.array([1.0, 0.5, 0.5]) * exact,
                                   rtol=0, atol=1e-9 * scale)
