"""Gravitational accelerations in the Earth-centred inertial frame (km, s)."""

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero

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
    ((1+q)³ − 1)/((1+q)^{3/2} + 1) with (1+q)³ − 1 = q(3 + 3q + q²). The division is a
    reciprocal, so forward-mode tangents multiply by it (see `relative_two_body_acceleration`);
    its (1 + q)^{3/2} is the callers' own, merged by XLA."""
    s = 1.0 + q
    return q * (3.0 + 3.0 * q + q * q) * (1.0 / (s * jnp.sqrt(s) + 1.0))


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
    return -mu * inv_rd3 * (delta - r_chief * cube_ratio_minus_one(q))


def relative_j2_acceleration(r_chief: Vector3, delta: Vector3, mu: ScalarLike, j2: ScalarLike,
                             r_e: ScalarLike) -> Vector3:
    """J2 acceleration of the deputy minus that of the chief (km/s², ECI), deputy at
    `r_chief + delta` (km): `j2_acceleration(r_chief + delta) − j2_acceleration(r_chief)`
    without the cancellation of that difference. `r_chief` and `delta` have one shape, (3,) or
    (3, ...) with trailing batch axes.

    With a = c·k(r)·g(r), c = J2 μ R_E², k = −(3/2)/|r|⁵ and g = (x(1 − 5σ), y(1 − 5σ),
    z(3 − 5σ)), σ = z²/|r|², the difference is written as
    a_d − a_c = c·k_d [δ ⊙ (1 − 5σ_d, 1 − 5σ_d, 3 − 5σ_d) − 5(σ_d − σ_c) r_c − (s^{5/2} − 1) g_c]
    with s = |r_d|²/|r_c|² = 1 + q and, free of differences of large numbers,
    q = (2 r_c·δ + δ·δ)/|r_c|², σ_d − σ_c = (2z_cδ_z + δ_z² − z_c² q)/|r_d|² and
    s^{5/2} − 1 = s(s^{3/2} − 1) + q (`cube_ratio_minus_one`). Every term is of the size of the
    difference, so its rounding error is relative to the difference: within 2e-15 of its largest
    component from |δ| = 1e-9 km to 3000 km (measured against 60-digit arithmetic; it grows
    as (|r_c|/|r_d|)² for a deputy far nearer the Earth than the chief, which no formation is).
    The plain difference rounds the deputy's position r_c + δ to the float64 spacing at |r_c|
    (1e-12 km in LEO) and cancels a_c out of a_d, so its relative error grows as 1/|δ|: of the
    order of 3e-11 at |δ| = 1 km and 3e-8 at 1 m (chief radii 6600–42000 km, random samples).

    Derivatives: in μ, J2 and R_E exact (the result is linear in c); in r_c and δ those of the
    plain difference (a custom JVP: the J2 gradient at the deputy applied to the tangent of
    r_c + δ, less the gradient at the chief where r_c moves). So forward mode through it (the
    MPSP Jacobians, nine tangents through every RK4 stage) costs about what it cost through the
    plain difference, and nothing for the chief when only δ moves; the derivative in r_c keeps
    the plain difference's cancellation (about 3e-12 relative at |δ| = 0.6 km).
    """
    if jnp.shape(r_chief) != jnp.shape(delta) or jnp.shape(delta)[:1] != (3,):
        raise ValueError("relative_j2_acceleration: r_chief and delta must have one shape, "
                         f"(3,) or (3, ...); got {jnp.shape(r_chief)} and {jnp.shape(delta)}")
    return (j2 * mu * r_e**2) * _relative_j2_per_unit(r_chief, delta)


def _j2_per_unit(r):
    """`j2_acceleration` at `r` (km) for J2 μ R_E² = 1."""
    return j2_acceleration(r, 1.0, 1.0, 1.0)


@jax.custom_jvp
def _relative_j2_per_unit(r_chief, delta):
    """`relative_j2_acceleration` for J2 μ R_E² = 1 (the cancellation-free form)."""
    rc2 = dot3(r_chief, r_chief)
    inv_rc2 = 1.0 / rc2
    q = (2.0 * dot3(r_chief, delta) + dot3(delta, delta)) * inv_rc2
    s = 1.0 + q
    s52 = s * s * jnp.sqrt(s)
    inv_rd2 = inv_rc2 * (1.0 / s)
    k_d = -1.5 * inv_rc2 * inv_rc2 * (1.0 / jnp.sqrt(rc2)) * (1.0 / s52)
    z_c, dz = r_chief[2], delta[2]
    sigma_c = z_c * z_c * inv_rc2
    d_sigma = (dz * (2.0 * z_c + dz) - z_c * z_c * q) * inv_rd2
    sigma_d = sigma_c + d_sigma
    s52_minus_one = s * cube_ratio_minus_one(q) + q  # both terms of q's sign
    f_c = (1.0 - 5.0 * sigma_c, 1.0 - 5.0 * sigma_c, 3.0 - 5.0 * sigma_c)
    f_d = (1.0 - 5.0 * sigma_d, 1.0 - 5.0 * sigma_d, 3.0 - 5.0 * sigma_d)
    return k_d * jnp.stack([delta[i] * f_d[i] - r_chief[i] * (5.0 * d_sigma
                                                              + s52_minus_one * f_c[i])
                            for i in range(3)])


def _relative_j2_per_unit_jvp(primals, tangents):
    """The plain difference's tangent; the chief's term only where r_c moves."""
    r_chief, delta = primals
    t_chief, t_delta = tangents
    value = _relative_j2_per_unit(r_chief, delta)
    if isinstance(t_chief, SymbolicZero):
        return value, jax.jvp(lambda d: _j2_per_unit(r_chief + d), (delta,), (t_delta,))[1]
    t_deputy = t_chief if isinstance(t_delta, SymbolicZero) else t_chief + t_delta
    deputy = jax.jvp(_j2_per_unit, (r_chief + delta,), (t_deputy,))[1]
    return value, deputy - jax.jvp(_j2_per_unit, (r_chief,), (t_chief,))[1]


_relative_j2_per_unit.defjvp(_relative_j2_per_unit_jvp, symbolic_zeros=True)
