"""Gravitational accelerations in the Earth-centred inertial frame (km, s)."""

import jax.numpy as jnp

from sff_jax._common.custom_types import ScalarLike, Vector3


def dot3(a: Vector3, b: Vector3):
    """a·b of 3-vectors (leading axis) as an explicit sum of products: elementwise, so XLA fuses
    it with its neighbours instead of emitting a separate reduction kernel, and it broadcasts
    over trailing batch axes."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def two_body_acceleration(r: Vector3, mu: ScalarLike) -> Vector3:
    """Point-mass gravity −μ r/|r|³ (km/s²) at ECI position `r` (km)."""
    return -mu * r / jnp.linalg.norm(r) ** 3


def j2_acceleration(r: Vector3, mu: ScalarLike, j2: ScalarLike, r_e: ScalarLike) -> Vector3:
    """J2 zonal perturbation (km/s²) at ECI position `r` (km).

    The gradient of −(μ/r)(R_E/r)² J2 P₂(Z/r) with P₂(s) = (3s² − 1)/2 (thesis section
    "J2 Perturbation model"; docs/conventions.md, erratum 7: the printed P₂ has +1).
    """
    r2 = dot3(r, r)
    s2 = r[2] ** 2 / r2
    k = -1.5 * j2 * mu * r_e**2 / (r2 * r2 * jnp.sqrt(r2))
    return k * jnp.stack([r[0] * (1 - 5 * s2), r[1] * (1 - 5 * s2), r[2] * (3 - 5 * s2)])


def gravity_acceleration(r: Vector3, mu: ScalarLike, j2: ScalarLike, r_e: ScalarLike) -> Vector3:
    """Two-body plus J2 acceleration (km/s²); `j2 = 0` gives pure two-body."""
    return two_body_acceleration(r, mu) + j2_acceleration(r, mu, j2, r_e)


def cube_ratio_minus_one(q):
    """(1 + q)^{3/2} − 1 without cancellation for small q (q = |r_d|²/|r_c|² − 1):
    ((1+q)³ − 1)/((1+q)^{3/2} + 1) with (1+q)³ − 1 = q(3 + 3q + q²)."""
    s = 1.0 + q
    return q * (3.0 + 3.0 * q + q * q) / (s * jnp.sqrt(s) + 1.0)


def relative_two_body_acceleration(r_chief: Vector3, delta: Vector3, mu: ScalarLike) -> Vector3:
    """Two-body acceleration of the deputy minus that of the chief (km/s²), deputy at
    `r_chief + delta`.

    Written as −μ[(r_c+δ)/|r_c+δ|³ − r_c/|r_c|³] = −μ[δ/|r_d|³ + r_c(1/|r_d|³ − 1/|r_c|³)], with
    the bracketed difference of inverse cubes formed without cancellation, so the result keeps
    full relative precision when |δ| ≪ |r_c| (Encke's formulation). With s = |r_d|²/|r_c|²:
    1/|r_d|³ = (1/|r_c|³)/s^{3/2} and 1/|r_d|³ − 1/|r_c|³ = −(s^{3/2} − 1)/|r_d|³.

    Every division is a reciprocal of one quantity, so forward-mode derivatives (the MPSP
    Jacobians, one tangent per state component) multiply by it instead of dividing again: a
    division costs a CPU several times a multiplication.
    """
    rc2 = dot3(r_chief, r_chief)
    inv_rc2 = 1.0 / rc2
    inv_rc3 = inv_rc2 / jnp.sqrt(rc2)
    # s − 1 = q = |r_d|² / |r_c|² − 1, without forming |r_d|² − |r_c|² from two large numbers.
    q = (2.0 * dot3(r_chief, delta) + dot3(delta, delta)) * inv_rc2
    s = 1.0 + q
    s32 = s * jnp.sqrt(s)  # x·√x: exact to rounding and far cheaper than x**1.5
    inv_rd3 = inv_rc3 * (1.0 / s32)
    cube_minus_one = q * (3.0 + 3.0 * q + q * q) * (1.0 / (s32 + 1.0))  # s^{3/2} − 1
    return -mu * inv_rd3 * (delta - r_chief * cube_minus_one)
