"""The thesis' own J2 forms (section "J2 Perturbation model", chapter 3), as checked references.

The product's J2 model is `hill_models.differential_j2_acceleration`: the exact ECI J2
acceleration of the deputy minus that of the chief, rotated into the Keplerian chief's Hill
frame. This module implements the two forms the thesis prints instead, so that tests can measure
how far each is from it (`tests/test_thesis_j2.py`):

- `hill_j2_acceleration`: the J2 acceleration of one satellite in its own Hill frame as a
  function of its radius r, inclination i and argument of latitude θ (the unlabelled equation
  after "the components of the a_J2 can be modeled in Hills frame as follows"). As printed, this
  one is right (it is the gradient of the J2 potential, see below): it is exact.
- `element_differential_j2`: the thesis' eq. J2_MODEL1, the difference of that expression at the
  deputy and at the chief, both read as components in the chief's Hill frame. That reading is
  the thesis' approximation (the deputy's components are in the deputy's own Hill frame), and
  J2_MODEL1 as printed also has a sign and a factor wrong (below).

Derivation (the check of the printed signs). With the corrected P₂(s) = (3s² − 1)/2
(docs/conventions.md, erratum 7) the J2 part of the potential is U = −(μ/r)(R_e/r)² J2 P₂(s),
s = Z/r = sin i sin θ (the sine of the geocentric latitude). Its gradient, a_J2 = ∇U, has

- radial part ∂U/∂r = (3μR_e²J2/(2r⁴))(3s² − 1) = −(3μR_e²J2/r⁴)(½ − (3/2) sin²i sin²θ);
- transverse part (∂U/∂s)(k̂ − s r̂)/r = −(3μR_e²J2/r⁴) s (k̂ − s r̂), whose along-track and
  cross-track components follow from the Earth's polar axis in the satellite's Hill frame,
  k̂ = (sin i sin θ, sin i cos θ, cos i): −(3μR_e²J2/r⁴)(sin²i sin θ cos θ) and
  −(3μR_e²J2/r⁴)(sin i cos i sin θ).

That is the printed Hill-frame expression term for term (its r_c⁴ is the satellite's own
radius: r_c for the chief, r_d for the deputy). Eq. J2_MODEL1 as printed,
−(3μR_e²J2/2){J(i_c, θ_c)/r_c⁴ − J(i_d, θ_d)/r_d⁴} with J = (1 − 3 sin²i sin²θ,
sin²i sin θ cos θ, sin i sin θ cos i), disagrees with it twice:

1. factor: with the prefactor 3μR_e²J2/2 the y and z entries must be 2 sin²i sin θ cos θ and
   2 sin i cos i sin θ (only the x entry was doubled when the ½ was taken out);
2. sign: the bracket is chief minus deputy, i.e. a_J2c − a_J2d, the negative of the
   a_J2 = a_J2d − a_J2c the thesis writes one line above it (and of the physics: the deputy's
   J2 acceleration minus the chief's). Eq. J2_MODEL2, with +3μR_e²J2/2 and deputy minus chief,
   carries the same overall sign (and J's factor), so it inherits both errors.

The preceding equations also print the point-mass term as −μX/√(X² + Y² + Z²); it is −μX/r³.
Here the corrected forms are implemented: `element_differential_j2` is a_J2d − a_J2c with the
exact Hill-frame expression at each satellite.
"""

import jax.numpy as jnp

from sff_jax._common.custom_types import HillState, Scalar, ScalarLike, Vector3
from sff_jax._dynamics.hill_models import keplerian_chief, keplerian_chief_frame
from sff_jax._dynamics.kepler import elements_to_rv
from sff_jax._scenario.params import DynamicsParams


def hill_j2_acceleration(r: ScalarLike, i: ScalarLike, theta: ScalarLike, mu: ScalarLike,
                         j2: ScalarLike, r_e: ScalarLike) -> Vector3:
    """J2 acceleration of a satellite in its own Hill frame (thesis chapter 3, the equation
    before label J2_MODEL1), km/s².

        a_J2 = −(3μR_e²J2/r⁴) [½ − (3/2) sin²i sin²θ,  sin²i sin θ cos θ,  sin i cos i sin θ]

    **Arguments:** `r` the satellite's distance from the Earth's centre (km), `i` its
    inclination (rad), `theta` its argument of latitude θ = ω + ν (rad), `mu` (km³/s²), `j2`
    (dimensionless), `r_e` the Earth's equatorial radius (km). Scalars, or arrays of one shape.

    **Returns:** shape (3,) + the inputs' broadcast shape: the components along the satellite's
    own radial, along-track and orbit-normal axes. It is exact: the gradient of the J2
    potential with P₂(s) = (3s² − 1)/2 (docs/conventions.md, erratum 7) resolved in that frame
    (module docstring); the thesis prints it correctly, with r_c standing for the satellite's
    own radius.
    """
    sin_i, cos_i = jnp.sin(i), jnp.cos(i)
    sin_t, cos_t = jnp.sin(theta), jnp.cos(theta)
    r2 = r * r
    k = -3.0 * mu * r_e**2 * j2 / (r2 * r2)
    s = sin_i * sin_t  # sine of the geocentric latitude, Z/r
    return jnp.stack([k * (0.5 - 1.5 * s * s),
                      k * s * sin_i * cos_t,
                      k * s * cos_i])


def osculating_radius_inclination_latitude(r: Vector3,
                                           v: Vector3) -> tuple[Scalar, Scalar, Scalar]:
    """Radius (km), inclination (rad, in [0, π]) and argument of latitude θ (rad, in (−π, π])
    of the osculating orbit through the ECI position `r` (km) and velocity `v` (km/s), shape (3,).

    i = atan2(|h_xy|, h_z) with h = r × v (accurate at small i, unlike arccos); θ from the
    Earth's polar axis in the orbit's Hill frame, k̂ = (sin i sin θ, sin i cos θ, cos i):
    θ = atan2(r̂·k̂, ŷ·k̂), ŷ = ĥ × r̂ (for i = 0 θ is undefined and returned as 0; the
    acceleration then does not depend on it).
    """
    r_norm = jnp.linalg.norm(r)
    h = jnp.cross(r, v)
    h_hat = h / jnp.linalg.norm(h)
    r_hat = r / r_norm
    y_hat = jnp.cross(h_hat, r_hat)
    inclination = jnp.arctan2(jnp.hypot(h_hat[0], h_hat[1]), h_hat[2])
    arg_lat = jnp.arctan2(r_hat[2], y_hat[2])
    return r_norm, inclination, arg_lat


def deputy_inertial_state(t: ScalarLike, X: HillState,
                          params: DynamicsParams) -> tuple[Vector3, Vector3]:
    """ECI position (km) and velocity (km/s) of the deputy at Hill state `X` (shape (6,),
    thesis order [x, ẋ, y, ẏ, z, ż], km and km/s) about the Keplerian chief at time `t` (s).

    r_d = r_c + Cᵀρ and v_d = v_c + Cᵀ(ρ̇ + ω × ρ), C the rotation ECI → the Keplerian Hill frame
    (`keplerian_chief_frame`) and ω = (0, 0, ν̇) that frame's angular velocity (the Keplerian
    chief has no out-of-plane acceleration, so no radial component).
    """
    chief = keplerian_chief(t, params)
    _, nu_dot, _, cos_nu, sin_nu = chief
    r_chief, rot = keplerian_chief_frame(chief, params)
    _, v_chief = elements_to_rv(params.a, params.e, params.i, params.raan, params.argp,
                                cos_nu, sin_nu, params.mu)
    rho = jnp.stack([X[0], X[2], X[4]])
    rho_dot = jnp.stack([X[1], X[3], X[5]])
    omega = jnp.stack([0.0 * nu_dot, 0.0 * nu_dot, nu_dot])
    return r_chief + rot.T @ rho, v_chief + rot.T @ (rho_dot + jnp.cross(omega, rho))


def element_differential_j2(t: ScalarLike, X: HillState, params: DynamicsParams) -> Vector3:
    """The thesis' element-based differential J2 (eq. J2_MODEL1, corrected), km/s², shape (3,).

        a_J2 = hill_j2_acceleration(r_d, i_d, θ_d) − hill_j2_acceleration(r_c, i_c, θ_c)

    **Arguments:** `t` time since ν = ν0 (s), `X` the deputy's Hill state (shape (6,), km and
    km/s, thesis order), `params` a `DynamicsParams` (its `j2`, `mu`, `r_e` and chief elements).

    The chief's (r_c, i_c, θ_c) are its Keplerian values at `t` (`keplerian_chief`; i_c = i,
    θ_c = ω + ν(t)). The deputy's (r_d, i_d, θ_d) are those of its osculating orbit through its
    actual inertial position r_c + Cᵀρ and velocity (`deputy_inertial_state`): the thesis gets
    them as ξ_c + Σ(t)⁻¹X through a transformation matrix it does not print (Σ from its
    references), a linearisation; the exact osculating values are used here instead, so what
    remains is the thesis' modelling approximation alone.

    That approximation: both vectors are taken as components in the chief's Hill frame, while
    the deputy's are in the deputy's own Hill frame, rotated from the chief's by an angle of
    order ρ/r (the deputy's radial direction and orbit normal differ from the chief's). Against
    the exact `differential_j2_acceleration` the error is therefore (C_d Cᵀ − I)·(deputy's J2
    in the chief frame): of order (ρ/r)|a_J2|, the same order in ρ as the differential
    acceleration itself (≈ 2–4 (ρ/r)|a_J2|), so its relative error does not vanish as ρ → 0
    (measured in `tests/test_thesis_j2.py`).

    Signs and factors are the corrected ones (module docstring): J2_MODEL1 as printed is the
    negative of this (chief minus deputy) and its y and z entries are half of these.
    """
    mu, j2, r_e = params.mu, params.j2, params.r_e
    r_c, _, _, cos_nu, sin_nu = keplerian_chief(t, params)
    theta_c = params.argp + jnp.arctan2(sin_nu, cos_nu)
    r_dep, v_dep = deputy_inertial_state(t, X, params)
    r_d, i_d, theta_d = osculating_radius_inclination_latitude(r_dep, v_dep)
    return (hill_j2_acceleration(r_d, i_d, theta_d, mu, j2, r_e)
            - hill_j2_acceleration(r_c, params.i, theta_c, mu, j2, r_e))
