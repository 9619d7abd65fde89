"""State-dependent-coefficient (SDC) factorisations Ẋ = A(X)X + BU of model 2 (thesis ch. 5.3).

Method I (eq. SDC_SFF, erratum 3) is exact for an eccentric Keplerian chief: A(X)X equals
`kepler(t, X, 0)` to round-off. Method II (eq. METHOD2_SDC2, erratum 4) is the circular-chief
form with ω = sqrt(μ/a³) and r_c = a; it is exact only on circular chiefs and is kept as the
thesis' weaker baseline.
"""

import jax.numpy as jnp

from sff_jax._common.custom_types import Array, Float, HillState, ScalarLike
from sff_jax._dynamics.gravity import cube_ratio_minus_one
from sff_jax._dynamics.hill_models import keplerian_chief
from sff_jax._scenario.params import DynamicsParams

HILL_B = jnp.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
"""Control input matrix B of every Hill-frame model (thesis order); BᵀB = I₃."""

SDC_METHODS = (1, 2)

_X_GUARD_KM = 1e-6
"""Method II divides by x (σ_x = (r_c/x + 1)σ_y); |x| is kept ≥ 1 mm there (erratum 4)."""


def psi(xi: ScalarLike) -> Array:
    """ψ(ξ) = ((1 − ξ)^{-3/2} − 1)/(1.5ξ) (thesis Method I, erratum 3), for ξ < 1.

    Evaluated as (s² + s + 1)/(1.5·√(1−ξ)·(1 + √(1−ξ))) with s = (1−ξ)^{-1/2}, which is the
    same function with no cancellation: smooth through ξ = 0 (ψ(0) = 1) without a series
    switch, and accurate to round-off everywhere.
    """
    root = jnp.sqrt(1.0 - xi)
    s = 1.0 / root
    return (s * s + s + 1.0) / (1.5 * root * (1.0 + root))


def sdc_method1(t: ScalarLike, X: HillState, params: DynamicsParams) -> Float[Array, "6 6"]:
    """A(X) of SDC Method I (thesis eq. SDC_SFF with erratum 3: Ẋ = A(X)X + BU, entry (6,6)
    = 0, r_c⁴ in the x₃, x₅ coefficients of row 2)."""
    r_c, nu_dot, nu_ddot, _, _ = keplerian_chief(t, params)
    mu = params.mu
    x1, x3, x5 = X[0], X[2], X[4]
    xi = -2.0 * x1 / r_c - (x1**2 + x3**2 + x5**2) / r_c**2
    p = psi(xi)
    gamma = r_c**3 * (1.0 - xi) ** 1.5  # ((r_c + x)² + y² + z²)^{3/2}
    mu_g = mu / gamma
    k = 1.5 * mu * p / r_c**4
    z = jnp.zeros_like(r_c)
    one = jnp.ones_like(r_c)
    return jnp.array([
        [z, one, z, z, z, z],
        [nu_dot**2 - mu_g + k * (2.0 * r_c + x1), z, nu_ddot + k * x3, 2 * nu_dot, k * x5, z],
        [z, z, z, one, z, z],
        [-nu_ddot, -2 * nu_dot, nu_dot**2 - mu_g, z, z, z],
        [z, z, z, z, z, one],
        [z, z, z, z, -mu_g, z],
    ])


def sdc_method2(t: ScalarLike, X: HillState, params: DynamicsParams) -> Float[Array, "6 6"]:
    """A(X) of SDC Method II (thesis eq. METHOD2_SDC2, erratum 4): circular chief r_c = a,
    ω = sqrt(μ/a³); σ_z = r_c³/γ, σ_y = 1 − σ_z, σ_x = (r_c/x + 1)σ_y with |x| ≥ 1 mm.
    `t` is unused (the circular form is time-invariant)."""
    del t
    r_c = params.a
    w = params.mean_motion
    x1, x3, x5 = X[0], X[2], X[4]
    q = (2.0 * r_c * x1 + x1**2 + x3**2 + x5**2) / r_c**2  # |r_d|²/r_c² − 1
    sigma_z = (1.0 + q) ** -1.5
    # σ_y = 1 − (1+q)^{-3/2} = ((1+q)^{3/2} − 1)/(1+q)^{3/2}, formed without cancellation.
    sigma_y = cube_ratio_minus_one(q) / (1.0 + q) ** 1.5
    x_safe = jnp.where(jnp.abs(x1) < _X_GUARD_KM, jnp.where(x1 < 0, -_X_GUARD_KM, _X_GUARD_KM),
                       x1)
    sigma_x = (r_c / x_safe + 1.0) * sigma_y
    z = jnp.zeros_like(r_c)
    one = jnp.ones_like(r_c)
    return jnp.array([
        [z, one, z, z, z, z],
        [w**2 * sigma_x, z, z, 2 * w, z, z],
        [z, z, z, one, z, z],
        [z, -2 * w, w**2 * sigma_y, z, z, z],
        [z, z, z, z, z, one],
        [z, z, z, z, -(w**2) * sigma_z, z],
    ])


def sdc_matrix(method: int, t: ScalarLike, X: HillState,
               params: DynamicsParams) -> Float[Array, "6 6"]:
    """A(X) of SDC `method` (1 or 2)."""
    if method == 1:
        return sdc_method1(t, X, params)
    if method == 2:
        return sdc_method2(t, X, params)
    raise ValueError(f"unknown SDC method {method!r}: choose 1 or 2")
