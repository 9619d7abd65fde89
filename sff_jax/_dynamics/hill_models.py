"""Relative dynamics in the chief's Hill frame: models 1–3 (docs/models.md).

All share the signature `f(t, X, U, params) -> Ẋ` with X the Hill state [x, ẋ, y, ẏ, z, ż]
(km, km/s), U the control acceleration (km/s², Hill frame), t the time since ν = ν0 (s) and
`params` a `DynamicsParams`.
"""

import jax.numpy as jnp

from sff_jax._common.custom_types import Control, HillState, Matrix3, Scalar, ScalarLike, Vector3
from sff_jax._common.traced_once import traced_once
from sff_jax._dynamics.gravity import cube_ratio_minus_one, relative_j2_acceleration
from sff_jax._dynamics.kepler import elements_to_rv, keplerian_hill_rotation, true_anomaly_at
from sff_jax._scenario.params import DynamicsParams


def _assemble(X: HillState, acceleration: Vector3) -> HillState:
    """Ẋ from the state (for the kinematic rows) and the acceleration (x, y, z)."""
    return jnp.stack([X[1], acceleration[0], X[3], acceleration[1], X[5], acceleration[2]])


@traced_once
def hcw(t: ScalarLike, X: HillState, U: Control, params: DynamicsParams) -> HillState:
    """Model 1, HCW (thesis LINEAR_EOM): ẍ = 2ωẏ + 3ω²x + a_x, ÿ = −2ωẋ + a_y, z̈ = −ω²z + a_z,
    with ω = sqrt(μ/a³) of the chief. `t` is unused (time-invariant)."""
    del t
    return _assemble(X, jnp.stack(hcw_acceleration_components(None, tuple(X), params)) + U)


@traced_once
def keplerian_chief(t: ScalarLike, params: DynamicsParams) -> tuple[Scalar, Scalar, Scalar,
                                                                     Scalar, Scalar]:
    """Chief radius r_c (km), ν̇ (rad/s), ν̈ (rad/s²), cos ν and sin ν at time t (s), exact.

    r_c = a(1−e²)/(1+e cos ν), ν̇ = sqrt(μa(1−e²))/r_c², ν̈ = −2μe(1+e cos ν)³ sin ν/(a³(1−e²)³)
    (thesis section "Clohessy-Wiltshire Equation of relative motion of satellite").
    """
    a, e, mu = params.a, params.e, params.mu
    cos_nu, sin_nu = true_anomaly_at(t, a, e, params.nu0, mu)
    p = a * (1 - e**2)
    one_e_cos = 1 + e * cos_nu
    r_c = p / one_e_cos
    nu_dot = jnp.sqrt(mu * p) / r_c**2
    nu_ddot = -2 * mu * e * one_e_cos**3 * sin_nu / p**3
    return r_c, nu_dot, nu_ddot, cos_nu, sin_nu


def kepler_acceleration_components(chief, X, params: DynamicsParams):
    """Free acceleration of model 2 (thesis EQN_SFF; docs/conventions.md, erratum 2), km/s², as
    the tuple (a_x, a_y, a_z) from the Hill-state components `X` = (x, ẋ, y, ẏ, z, ż) (any
    sequence of six arrays of one shape) and the chief quantities of `keplerian_chief`.

    Written component by component, with no stacking, so it broadcasts over any trailing batch
    axes and a compiled loop over many scenarios at once stays a flat elementwise kernel. The
    gravity difference is `relative_two_body_acceleration` with r_c = (r_c, 0, 0): Encke's
    cancellation-free form, divisions only as reciprocals.
    """
    r_c, nu_dot, nu_ddot, _, _ = chief
    x, xd, y, yd, z, _ = X
    inv_rc = 1.0 / r_c
    inv_rc2 = inv_rc * inv_rc
    # s − 1 = q = |r_d|²/r_c² − 1 without cancellation; 1/|r_d|³ = (1/r_c³)/s^{3/2}.
    q = (2.0 * r_c * x + (x * x + y * y + z * z)) * inv_rc2
    s = 1.0 + q
    s32 = s * jnp.sqrt(s)
    inv_rd3 = inv_rc2 * inv_rc * (1.0 / s32)
    s32_minus_one = cube_ratio_minus_one(q)
    k = -params.mu * inv_rd3
    nu_dot2 = nu_dot * nu_dot
    return (2 * nu_dot * yd + nu_ddot * y + nu_dot2 * x + k * (x - r_c * s32_minus_one),
            -2 * nu_dot * xd - nu_ddot * x + nu_dot2 * y + k * y,
            k * z)


def hcw_acceleration_components(chief, X, params: DynamicsParams):
    """Free acceleration of model 1 (thesis LINEAR_EOM) as (a_x, a_y, a_z), km/s², from the
    Hill-state components `X`; `chief` is unused (see `kepler_acceleration_components`)."""
    del chief
    x, xd, _, yd, z, _ = X
    w = params.mean_motion
    return 2 * w * yd + 3 * w**2 * x, -2 * w * xd, -(w**2) * z


def _kepler_acceleration(chief, X: HillState, params: DynamicsParams) -> Vector3:
    """Free acceleration of model 2 as a 3-vector (see `kepler_acceleration_components`)."""
    return jnp.stack(kepler_acceleration_components(chief, tuple(X), params))


def kepler(t: ScalarLike, X: HillState, U: Control, params: DynamicsParams) -> HillState:
    """Model 2, nonlinear relative motion about a Keplerian chief (thesis EQN_SFF;
    docs/conventions.md, erratum 2).

    ẍ = 2ν̇ẏ + ν̈y + ν̇²x − μ(r_c+x)/r_d³ + μ/r_c² + a_x, ÿ = −2ν̇ẋ − ν̈x + ν̇²y − μy/r_d³ + a_y,
    z̈ = −μz/r_d³ + a_z, with ν(t) exact from Kepler's equation. The gravity difference is
    evaluated in Encke's cancellation-free form; it is the same expression.
    J2 is ignored here even when `params.j2` is set (that is model 3).
    """
    return kepler_field(keplerian_chief(t, params), X, U, params)


@traced_once
def kepler_field(chief, X: HillState, U: Control, params: DynamicsParams) -> HillState:
    """Model 2 given the chief quantities `chief = keplerian_chief(t, params)` (lets a solver
    evaluate the chief's anomaly for all times at once, outside its sequential loops)."""
    return _assemble(X, _kepler_acceleration(chief, X, params) + U)


def keplerian_chief_frame(chief, params: DynamicsParams) -> tuple[Vector3, Matrix3]:
    """ECI position of the Keplerian chief (km) and the rotation ECI → its Hill frame, from the
    chief quantities of `keplerian_chief`."""
    _, _, _, cos_nu, sin_nu = chief
    r_eci, _ = elements_to_rv(params.a, params.e, params.i, params.raan, params.argp,
                              cos_nu, sin_nu, params.mu)
    arg_lat = params.argp + jnp.arctan2(sin_nu, cos_nu)
    return r_eci, keplerian_hill_rotation(params.i, params.raan, arg_lat)


def differential_j2_acceleration(t: ScalarLike, X: HillState,
                                 params: DynamicsParams) -> Vector3:
    """J2 acceleration of the deputy minus that of the chief, in the Keplerian Hill frame, km/s².

    Both are evaluated exactly in ECI (the chief at its Keplerian position, the deputy at
    r_c + Cᵀρ) and rotated by C (ECI → Hill); their difference is formed without cancellation
    (`sff_jax.relative_j2_acceleration`). This replaces the thesis' Σ-matrix series
    (chapter 3.4, eq. J2_MODEL2).
    """
    return _differential_j2(keplerian_chief(t, params), X, params)


@traced_once
def _differential_j2(chief, X: HillState, params: DynamicsParams) -> Vector3:
    r_chief, rot = keplerian_chief_frame(chief, params)
    rho_eci = rot.T @ jnp.stack([X[0], X[2], X[4]])
    return rot @ relative_j2_acceleration(r_chief, rho_eci, params.mu, params.j2, params.r_e)


def j2(t: ScalarLike, X: HillState, U: Control, params: DynamicsParams) -> HillState:
    """Model 3: model 2 plus the exact differential J2 acceleration in the Keplerian Hill frame.

    Still an approximation of the real motion: the chief itself moves under J2, so the real
    Hill frame's radius, rate and rotation about the radial axis differ from the Keplerian ones
    (see `truth`, model 4).
    """
    return j2_field(keplerian_chief(t, params), X, U, params)


@traced_once
def j2_field(chief, X: HillState, U: Control, params: DynamicsParams) -> HillState:
    """Model 3 given the chief quantities (see `kepler_field`)."""
    acc = _kepler_acceleration(chief, X, params) + _differential_j2(chief, X, params)
    return _assemble(X, acc + U)
