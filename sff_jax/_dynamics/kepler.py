"""Two-body orbit geometry: Kepler's equation, anomalies, elements → ECI, Hill-frame rotations.

Everything here is a pure, differentiable JAX function of float64 inputs. Angles are radians.
"""

import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Matrix3, Scalar, ScalarLike, Vector3
from sff_jax._common.trig import sincos

_NEWTON_MAX_ITERATIONS = 50
"""Cap on the Newton steps for Kepler's equation. From Danby's starting guess the iteration
converges for every e < 1, quadratically once close: 3–4 steps for e ≤ 0.3, 6–7 at e = 0.95,
more only as e → 1 (checked in the tests)."""
_NEWTON_LAST_STEP = 1e-10
"""Stop once a Newton step is below this (rad): the next step would be of order
e·step²/(1 − e) ≲ 1e-18 rad, below float64 round-off of E."""
_SERIES_BELOW = 1e-9
"""Below |m| = this·(1 − e)^{3/2} the reduced mean anomaly's E is the series m/(1 − e): its
first neglected term, e m³/(6(1 − e)⁴), is then below e·1e-18/6 of E, and E keeps its
relative accuracy near perigee (for every normal float m; XLA:CPU flushes subnormals to zero),
where Newton's absolute round-off would not."""


def solve_kepler(mean_anomaly: ScalarLike, e: ScalarLike) -> Scalar:
    """Eccentric anomaly E solving Kepler's equation M = E − e sin E.

    **Arguments:** `mean_anomaly` M (rad, any real value), `e` eccentricity in [0, 1).

    **Returns:** E (rad), continuous in M (E − M is 2π-periodic). Derivatives come from the
    implicit function theorem, dE = (dM + sin E de)/(1 − e cos E), not from the iterations.
    """
    m, turns = _reduce_mean_anomaly(mean_anomaly)
    return _reduced_eccentric_anomaly(m, _as_float(e)) + 2 * jnp.pi * turns


def _as_float(x):
    """`x` as a float array: an integer eccentricity such as 0 would otherwise reach the custom
    JVP with a float0 tangent, which no arithmetic accepts."""
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _reduce_mean_anomaly(mean_anomaly):
    """(m, turns) with M = m + 2π·turns and m in [−π, π] (turns piecewise constant in M)."""
    mean_anomaly = jnp.asarray(mean_anomaly)
    turns = jnp.round(mean_anomaly / (2 * jnp.pi))
    return mean_anomaly - 2 * jnp.pi * turns, turns


@jax.custom_jvp
def _reduced_eccentric_anomaly(m, e):
    """E in [−π, π] solving m = E − e sin E for m in [−π, π], by Newton's method from Danby's
    starting guess, the sines and cosines from `sincos` (polynomials, not libm)."""
    # Danby (1987): m + 0.85 e sign(sin m), and sign(sin m) = sign(m) on [−π, π]
    ecc_anomaly = m + 0.85 * e * jnp.sign(m)

    def newton(state):
        i, ea, _ = state
        sin_ea, cos_ea = sincos(ea)
        step = (ea - e * sin_ea - m) / (1.0 - e * cos_ea)
        return i + 1, ea - step, step

    def not_converged(state):
        i, _, step = state
        return (i < _NEWTON_MAX_ITERATIONS) & jnp.any(jnp.abs(step) > _NEWTON_LAST_STEP)

    # Under vmap the loop runs until every entry has converged (a few steps for the presets'
    # eccentricities): far cheaper than a fixed step count sized for e → 1.
    _, ecc_anomaly, _ = jax.lax.while_loop(
        not_converged, newton, (0, ecc_anomaly, jnp.full_like(ecc_anomaly, jnp.inf)))
    # Newton's last step leaves an absolute error of round-off size, which near perigee is
    # not small against E itself; there E = m/(1 − e) − e m³/(6(1 − e)⁴) + … instead.
    tiny = jnp.abs(m) < _SERIES_BELOW * (1.0 - e) * jnp.sqrt(1.0 - e)
    # (no guard for the unselected branch: the custom JVP below, not autodiff, differentiates)
    return jnp.where(tiny, m / (1.0 - e), ecc_anomaly)


@_reduced_eccentric_anomaly.defjvp
def _reduced_eccentric_anomaly_jvp(primals, tangents):
    m, e = primals
    dm, de = tangents
    ecc_anomaly = _reduced_eccentric_anomaly(m, e)
    sin_ea, cos_ea = sincos(ecc_anomaly)
    return ecc_anomaly, (dm + sin_ea * de) / (1.0 - e * cos_ea)


def true_to_eccentric(nu: ScalarLike, e: ScalarLike) -> Scalar:
    """Eccentric anomaly E (rad) from true anomaly ν (rad), on the same branch as ν."""
    return 2.0 * jnp.arctan2(jnp.sqrt(1.0 - e) * jnp.sin(nu / 2),
                             jnp.sqrt(1.0 + e) * jnp.cos(nu / 2))


def true_to_mean(nu: ScalarLike, e: ScalarLike) -> Scalar:
    """Mean anomaly M (rad) from true anomaly ν (rad)."""
    ecc_anomaly = true_to_eccentric(nu, e)
    return ecc_anomaly - e * jnp.sin(ecc_anomaly)


def true_anomaly_at(t: ScalarLike, a: ScalarLike, e: ScalarLike, nu0: ScalarLike,
                    mu: ScalarLike) -> tuple[Scalar, Scalar]:
    """cos ν(t), sin ν(t) of a Keplerian orbit, exact (Kepler's equation), for t s after ν = ν0.

    **Arguments:** `t` (s), `a` semi-major axis (km), `e`, `nu0` true anomaly at t = 0 (rad),
    `mu` (km³/s²).

    **Returns:** `(cos ν, sin ν)`; trigonometric values, so there is no 2π branch to track.
    """
    e = _as_float(e)
    n = jnp.sqrt(mu / a**3)
    m, _ = _reduce_mean_anomaly(true_to_mean(nu0, e) + n * t)
    sin_e, cos_e = sincos(_reduced_eccentric_anomaly(m, e))
    denom = 1.0 - e * cos_e
    return (cos_e - e) / denom, jnp.sqrt(1.0 - e**2) * sin_e / denom


def _rot1(angle: ScalarLike) -> Matrix3:
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.array([[o, z, z], [z, c, s], [z, -s, c]])


def _rot3(angle: ScalarLike) -> Matrix3:
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.array([[c, s, z], [-s, c, z], [z, z, o]])


def eci_to_perifocal(i: ScalarLike, raan: ScalarLike, argp: ScalarLike) -> Matrix3:
    """Rotation ECI → perifocal frame (x to perigee, z along h) for angles i, Ω, ω (rad)."""
    return _rot3(argp) @ _rot1(i) @ _rot3(raan)


def keplerian_hill_rotation(i: ScalarLike, raan: ScalarLike, arg_lat: ScalarLike) -> Matrix3:
    """Rotation ECI → Hill frame of a Keplerian orbit; rows are x̂ (radial), ŷ, ẑ (normal).

    `arg_lat` is the argument of latitude θ = ω + ν (rad).
    """
    return _rot3(arg_lat) @ _rot1(i) @ _rot3(raan)


def hill_rotation_from_rv(r: Vector3, v: Vector3) -> Matrix3:
    """Rotation ECI → osculating Hill frame of the orbit through (r, v): rows x̂ = r/|r|,
    ẑ = h/|h| with h = r × v, ŷ = ẑ × x̂."""
    x_hat = r / jnp.linalg.norm(r)
    h = jnp.cross(r, v)
    z_hat = h / jnp.linalg.norm(h)
    y_hat = jnp.cross(z_hat, x_hat)
    return jnp.stack([x_hat, y_hat, z_hat])


def elements_to_rv(a: ScalarLike, e: ScalarLike, i: ScalarLike, raan: ScalarLike,
                   argp: ScalarLike, cos_nu: ScalarLike, sin_nu: ScalarLike,
                   mu: ScalarLike) -> tuple[Vector3, Vector3]:
    """ECI position (km) and velocity (km/s) from classical elements, true anomaly as cos/sin."""
    p = a * (1.0 - e**2)
    r = p / (1.0 + e * cos_nu)
    r_pf = jnp.stack([r * cos_nu, r * sin_nu, jnp.zeros_like(r)])
    v_pf = jnp.sqrt(mu / p) * jnp.stack([-sin_nu, e + cos_nu, jnp.zeros_like(r)])
    to_eci = eci_to_perifocal(i, raan, argp).T
    return to_eci @ r_pf, to_eci @ v_pf


def rv_to_elements(r: Vector3, v: Vector3, mu: ScalarLike) -> tuple[Scalar, ...]:
    """Classical elements (a km, e, i, Ω, ω, ν; angles in rad) of the orbit through ECI (r, v).

    Elliptic orbits. Ω and ω are measured with the usual conventions; for equatorial or circular
    orbits, where they are undefined, Ω = 0 and/or ω = 0 are chosen and the angle is carried by
    the next one (ν then being the argument of latitude or true longitude), so that
    `elements_to_rv` reproduces (r, v) in every case.
    """
    h = jnp.cross(r, v)
    h_norm = jnp.linalg.norm(h)
    r_norm = jnp.linalg.norm(r)
    e_vec = jnp.cross(v, h) / mu - r / r_norm
    e = jnp.linalg.norm(e_vec)
    a = 1.0 / (2.0 / r_norm - (v @ v) / mu)
    i = jnp.arccos(jnp.clip(h[2] / h_norm, -1.0, 1.0))
    node = jnp.stack([-h[1], h[0], 0.0 * h[0]])  # ẑ × h
    node_norm = jnp.linalg.norm(node)
    tiny = 1e-12
    equatorial = node_norm <= tiny * h_norm
    circular = e <= tiny
    node_hat = jnp.where(equatorial, jnp.array([1.0, 0.0, 0.0]),
                         node / jnp.where(equatorial, 1.0, node_norm))
    raan = jnp.where(equatorial, 0.0, jnp.arctan2(node_hat[1], node_hat[0]))
    h_hat = h / h_norm
    # In-plane angles measured from the node line, positive about h.
    p_hat = jnp.cross(h_hat, node_hat)

    def angle_from_node(vec):
        return jnp.arctan2(vec @ p_hat, vec @ node_hat)

    arg_lat = angle_from_node(r)
    argp = jnp.where(circular, 0.0, angle_from_node(jnp.where(circular, r, e_vec)))
    nu = arg_lat - argp
    return a, e, i, raan, argp, nu
