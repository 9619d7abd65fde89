"""State-dependent-coefficient (SDC) factorisations Ẋ = A(X)X + BU (thesis ch. 5.3).

The forms, by the name `sdc=` takes (`SDC_FORMS`):

- `"1"`, Method I (eq. SDC_SFF; docs/conventions.md, erratum 3): exact for an eccentric Keplerian
  chief, A(X)X equals `kepler(t, X, 0)` to round-off.
- `"1-j2"`: Method I plus an SDC factorisation of the differential J2 acceleration (thesis
  section "SDC formulation for J2 perturbation model", eq. J2_MODEL_SDC), so A(X)X equals the
  J2 model `j2(t, X, 0)` to round-off. The thesis' own construction expands J2_MODEL3 in
  binomial and Taylor series of (δi, δθ) obtained through the Σ(t)⁻¹ map of its reference
  [JHOW], which it does not print, and truncates the series; it is not reproducible from the
  thesis and not exact. Here the same product form a_J2(ρ) = G(ρ)ρ is built exactly from the
  mean-value theorem: G = C [∫₀¹ ∇a_J2(r_c + sCᵀρ) ds] Cᵀ, the gradient of the ECI J2
  acceleration averaged along the chief-to-deputy segment, by Gauss–Legendre quadrature
  (`J2_QUADRATURE_POINTS` = 8 nodes: the integrand is analytic in s, and at |ρ| ≤ 1000 km
  about a 10 000 km chief A(X)X matches the J2 model's field to ~1e-15 relative; measured
  in tests/test_controllers.py).
- `"2"`, Method II with a circular chief (eq. METHOD2_SDC2; docs/conventions.md, erratum 4):
  ω = sqrt(μ/a³) and r_c = a, time-invariant; exact only on circular chiefs.
- `"2-thesis"`, Method II as printed: the same matrix with the chief's time-varying ν̇(t) and
  r_c(t) of the Keplerian chief. It omits the ν̈ terms and the eccentric-orbit parts of the
  gravity field, so it is exact on no eccentric chief either; the difference from `"2"` shows
  only on eccentric chiefs.

The integers 1 and 2 are accepted for `"1"` and `"2"`.
"""

import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._common.custom_types import Array, Float, HillState, ScalarLike
from sff_jax._dynamics.gravity import cube_ratio_minus_one, j2_acceleration
from sff_jax._dynamics.hill_models import keplerian_chief, keplerian_chief_frame
from sff_jax._scenario.params import DynamicsParams

HILL_B = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
"""Control input matrix B of every Hill-frame model (thesis order); BᵀB = I₃."""

SDC_FORMS = ("1", "1-j2", "2", "2-thesis")
"""The SDC factorisations `sdc_matrix` knows (see the module docstring)."""

J2_QUADRATURE_POINTS = 8
"""Gauss–Legendre nodes of the J2 mean-value gradient (form "1-j2")."""

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(J2_QUADRATURE_POINTS)


def sdc_form(value: int | str) -> str:
    """The canonical name of an SDC form: one of `SDC_FORMS`, or the integers 1 and 2.

    Raises ValueError naming the choices for anything else."""
    name = str(value).strip() if isinstance(value, int | str) and not isinstance(value, bool) \
        else None
    if name not in SDC_FORMS:
        raise ValueError(f"sdc = {value!r}: choose one of {', '.join(SDC_FORMS)}")
    return name

_X_GUARD_KM = 1e-6
"""Method II divides by x (σ_x = (r_c/x + 1)σ_y); |x| is kept ≥ 1 mm there
(docs/conventions.md, erratum 4)."""


def psi(xi: ScalarLike) -> Array:
    """ψ(ξ) = ((1 − ξ)^{-3/2} − 1)/(1.5ξ) (thesis Method I; docs/conventions.md, erratum 3), for
    ξ < 1.

    Evaluated as (s² + s + 1)/(1.5·√(1−ξ)·(1 + √(1−ξ))) with s = (1−ξ)^{-1/2}, which is the
    same function with no cancellation: smooth through ξ = 0 (ψ(0) = 1) without a series
    switch, and accurate to round-off everywhere.
    """
    root = jnp.sqrt(1.0 - xi)
    s = 1.0 / root
    return (s * s + s + 1.0) / (1.5 * root * (1.0 + root))


def sdc_method1(t: ScalarLike, X: HillState, params: DynamicsParams,
                chief=None) -> Float[Array, "6 6"]:
    """A(X) of SDC Method I (thesis eq. SDC_SFF corrected by docs/conventions.md, erratum 3:
    Ẋ = A(X)X + BU, entry (6,6) = 0, r_c⁴ in the x₃, x₅ coefficients of row 2). `chief`:
    `keplerian_chief(t, params)` if the caller has it already."""
    r_c, nu_dot, nu_ddot, _, _ = keplerian_chief(t, params) if chief is None else chief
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
    """A(X) of SDC Method II (thesis eq. METHOD2_SDC2; docs/conventions.md, erratum 4): circular
    chief r_c = a, ω = sqrt(μ/a³); σ_z = r_c³/γ, σ_y = 1 − σ_z, σ_x = (r_c/x + 1)σ_y with
    |x| ≥ 1 mm. `t` is unused (the circular form is time-invariant)."""
    del t
    return _method2_matrix(params.a, params.mean_motion, X)


def sdc_method2_thesis(t: ScalarLike, X: HillState,
                       params: DynamicsParams) -> Float[Array, "6 6"]:
    """A(X) of SDC Method II as the thesis prints it (eq. METHOD2_SDC2): the matrix of
    `sdc_method2` with ω → ν̇(t) and r_c → r_c(t) of the Keplerian chief at time t (s)."""
    r_c, nu_dot, _, _, _ = keplerian_chief(t, params)
    return _method2_matrix(r_c, nu_dot, X)


def _method2_matrix(r_c, w, X: HillState) -> Float[Array, "6 6"]:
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


def j2_sdc_block(t: ScalarLike, X: HillState, params: DynamicsParams,
                 chief=None) -> Float[Array, "3 3"]:
    """G(ρ) (1/s²) with G(ρ)ρ = the differential J2 acceleration of model 3 (km/s², Hill frame)
    at Hill position ρ = (x, y, z) and time t (s): the mean-value factorisation of the form
    "1-j2" (see the module docstring), C [Σ_k w_k ∇a_J2(r_c + s_k Cᵀρ)] Cᵀ with the
    Gauss–Legendre nodes s_k on [0, 1]. `chief` as for `sdc_method1`."""
    chief = keplerian_chief(t, params) if chief is None else chief
    r_chief, rot = keplerian_chief_frame(chief, params)
    rho_eci = rot.T @ jnp.stack([X[0], X[2], X[4]])
    grad = jax.jacfwd(lambda r: j2_acceleration(r, params.mu, params.j2, params.r_e))
    s = 0.5 * (jnp.asarray(_GL_NODES) + 1.0)
    w = 0.5 * jnp.asarray(_GL_WEIGHTS)
    mean_grad = jnp.einsum("k,kij->ij", w, jax.vmap(lambda sk: grad(r_chief + sk * rho_eci))(s))
    return rot @ mean_grad @ rot.T


def sdc_method1_j2(t: ScalarLike, X: HillState, params: DynamicsParams) -> Float[Array, "6 6"]:
    """A(X) of the form "1-j2": Method I plus the J2 block `j2_sdc_block` in the acceleration
    rows (x, y, z) and position columns; A(X)X = `j2(t, X, 0)` to round-off."""
    chief = keplerian_chief(t, params)  # one Kepler solve for both parts
    G = j2_sdc_block(t, X, params, chief)
    rows, cols = jnp.array([1, 3, 5]), jnp.array([0, 2, 4])
    return sdc_method1(t, X, params, chief).at[rows[:, None], cols[None, :]].add(G)


_FORMS = {"1": sdc_method1, "1-j2": sdc_method1_j2, "2": sdc_method2,
          "2-thesis": sdc_method2_thesis}


def sdc_matrix(form: int | str, t: ScalarLike, X: HillState,
               params: DynamicsParams) -> Float[Array, "6 6"]:
    """A(X) (6×6) of the SDC form `form` (one of `SDC_FORMS`; 1 and 2 for "1" and "2") at
    time t (s) and Hill state X (km, km/s)."""
    return _FORMS[sdc_form(form)](t, X, params)
