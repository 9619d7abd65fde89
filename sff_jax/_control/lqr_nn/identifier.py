"""NN2 of thesis chapter 8: single-layer disturbance identifiers with a virtual plant.

The controller's model is the nominal HCW Ẋ = AX + BU; the plant is Ẋ = AX + BU + d(X, t)
(eq. GENERIC). d = f − AX is zero in the kinematic rows (both models have ẋ = ẋ), so only the
three acceleration channels carry a disturbance and get a network:
d̂_i = Ŵ_iᵀΦ_i(X, t) (eq. DHAT), i = ẍ, ÿ, z̈. The virtual plant (eq. VRTPLNT)

    Ẋᵃ = AX + BU + d̂(X) + K_τ(X − Xᵃ)

and the continuous Lyapunov weight update (eq. WEIGHTUPD)

    dŴ_i/dt = β_i e_i (I_p/γ_i + J_i Θ_i J_iᵀ)⁻¹ Φ_i(X),    e = X − Xᵃ,  J_i = ∂Φ_i/∂X

are integrated with the plant. e_i is the velocity-channel error (km/s).

The basis follows the thesis: the powers ψ…ψ⁴ of ψ = −2x/r − ρ²/r² times the states (the
expansion of μ/γ), the frame terms, and trigonometric terms of the nominal argument of
latitude u = ω_p + ν₀ + ωt for J2. Every element is scaled to O(1) at the scenario's length
scale L (positions by L, velocities by Lω, ψ by 2L/r), so one set of gains fits every ρ. The
three channels' bases are padded with zeros to one length `BASIS_SIZE` (a zero element has zero
rate, so padding changes nothing) and are evaluated together.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common import small_linalg as small_linalg
from sff_jax._common.custom_types import Array, Control, Float, HillState, Scalar, ScalarLike
from sff_jax._control.sdc import HILL_B

ACCELERATION_ROWS = (1, 3, 5)
"""Rows of the Hill state whose derivative is an acceleration: the channels with a network."""
BASIS_SIZE = 18
"""Length of every channel's basis (the ẍ channel's; the others are zero-padded)."""


class BasisScales(eqx.Module):
    """What the basis is built from: only the controller's nominal model (it never sees the
    plant's chief)."""

    length: Scalar
    """Length scale L, km (the larger of the initial and final ρ)."""
    rate: Scalar
    """Nominal mean motion ω, rad/s."""
    radius: Scalar
    """Nominal chief radius r = a, km."""
    latitude0: Scalar
    """Nominal argument of latitude at t = 0, ω_p + ν₀, rad."""

    @property
    def state(self) -> Float[Array, "6"]:
        """Per-component scale of the Hill state: (L, Lω, L, Lω, L, Lω)."""
        v = self.length * self.rate
        return jnp.stack([self.length, v, self.length, v, self.length, v])


def basis(scales: BasisScales, t: ScalarLike, X: HillState) -> Float[Array, "3 18"]:
    """Φ_i(X, t) of the three acceleration channels (rows ẍ, ÿ, z̈), dimensionless.

    ẍ: [1, x, y, ẏ, ψ…ψ⁴, xψ…xψ⁴, trig]; ÿ: [1, x, ẋ, y, yψ…yψ⁴, trig]; z̈: [1, z, zψ…zψ⁴,
    trig]; trig = (x, y, z)·(cos 2u, sin 2u). Positions and velocities are scaled (see module
    docstring), ψ = (−2x/r − (x² + y² + z²)/r²)/(2L/r).
    """
    x, xd, y, yd, z, _ = X / scales.state
    r = scales.radius
    rho2 = X[0] ** 2 + X[2] ** 2 + X[4] ** 2
    psi = (-2.0 * X[0] / r - rho2 / r**2) / (2.0 * scales.length / r)
    powers = jnp.stack([psi, psi**2, psi**3, psi**4])
    u = scales.latitude0 + scales.rate * t
    c2, s2 = jnp.cos(2.0 * u), jnp.sin(2.0 * u)
    trig = jnp.stack([x * c2, x * s2, y * c2, y * s2, z * c2, z * s2])
    one = jnp.ones((1,))
    phi_x = jnp.concatenate([one, jnp.stack([x, y, yd]), powers, x * powers, trig])
    phi_y = jnp.concatenate([one, jnp.stack([x, xd, y]), y * powers, trig, jnp.zeros(4)])
    phi_z = jnp.concatenate([one, z[None], z * powers, trig, jnp.zeros(6)])
    return jnp.stack([phi_x, phi_y, phi_z])


def basis_jacobian(scales: BasisScales, t: ScalarLike, X: HillState) -> Float[Array, "3 18 6"]:
    """J_i = ∂Φ_i/∂X̃ with respect to the scaled state X̃ = X/scale (`BasisScales.state`), so
    Θ is dimensionless in the state and in s² like 1/γ (`jax.jacfwd`)."""
    return jax.jacfwd(basis, argnums=2)(scales, t, X) * scales.state


class IdentifierGains(eqx.Module):
    """NN2 hyper-parameters (arrays: `vmap` over them sweeps gains without recompiling)."""

    k_tau: Float[Array, "6"]
    """K_τ = diag(k_τ), 1/s, k_τ > 0: the error dynamics ė = d − d̂ − K_τe (eq. ERRORDOT)
    have the Hurwitz matrix −K_τ."""
    beta: Float[Array, "3"]
    """β_i > 0 (weight of e_i² in V_i), per acceleration channel."""
    gamma: Float[Array, "3"]
    """γ_i > 0 (learning rate), 1/s²: dŴ/dt ≈ β γ e Φ for Θ → 0."""
    theta: Float[Array, "3"]
    """Θ_i = θ_i I₆ on the scaled state, s² (θ_i ≥ 0)."""


def default_gains() -> IdentifierGains:
    """k_τ = 0.2 /s, β = 1, γ = 0.1 /s², θ = 1 s² (≪ 1/γ): identification bandwidth ≈ 1 rad/s,
    far above the chief's anomaly rate (≈ 2e-3 rad/s at the thesis' perigee) and the LQR's
    closed-loop rates (≈ 6e-3 rad/s)."""
    return IdentifierGains(k_tau=jnp.full(6, 0.2), beta=jnp.ones(3), gamma=jnp.full(3, 0.1),
                           theta=jnp.ones(3))


def identified(weights: Float[Array, "3 18"], phi: Float[Array, "3 18"]) -> Float[Array, "3"]:
    """d̂_i = Ŵ_iᵀΦ_i (eq. DHAT), km/s², acceleration channels."""
    return jnp.sum(weights * phi, axis=1)


def identified_full(weights, phi) -> HillState:
    """d̂ as a Hill-state rate (zero kinematic rows): B d̂_acc."""
    return HILL_B @ identified(weights, phi)


def _gain_matrix_solve(gamma, theta, J, phi):
    """(I/γ + θ J Jᵀ)⁻¹ Φ by Woodbury: γΦ − γ²θ J (I₆ + γθ JᵀJ)⁻¹ JᵀΦ (a 6×6 solve instead
    of p×p; the matrix is SPD, so the inverse exists for every γ > 0, θ ≥ 0)."""
    small = jnp.eye(6) + gamma * theta * (J.T @ J)
    return gamma * phi - gamma**2 * theta * (J @ small_linalg.solve(small, J.T @ phi))


def weight_rates(gains: IdentifierGains, e_acc: Float[Array, "3"], phi: Float[Array, "3 18"],
                 J: Float[Array, "3 18 6"]) -> Float[Array, "3 18"]:
    """dŴ_i/dt = β_i e_i (I_p/γ_i + J_i Θ_i J_iᵀ)⁻¹ Φ_i (eq. WEIGHTUPD), km/s² per s."""
    solved = jax.vmap(_gain_matrix_solve)(gains.gamma, gains.theta, J, phi)
    return gains.beta[:, None] * e_acc[:, None] * solved


def identifier_rates(gains: IdentifierGains, scales: BasisScales, A: Float[Array, "6 6"],
                     t: ScalarLike, X: HillState, Xa: HillState, weights: Float[Array, "3 18"],
                     U: Control) -> tuple[HillState, Float[Array, "3 18"]]:
    """(dXᵃ/dt, dŴ/dt) of the virtual plant (eq. VRTPLNT) and weight update (eq. WEIGHTUPD)
    at time t (s) for plant Hill state X, virtual state Xᵃ, weights Ŵ and control U."""
    phi = basis(scales, t, X)
    e = X - Xa
    Xa_dot = A @ X + HILL_B @ U + identified_full(weights, phi) + gains.k_tau * e
    w_dot = weight_rates(gains, e[jnp.array(ACCELERATION_ROWS)], phi,
                         basis_jacobian(scales, t, X))
    return Xa_dot, w_dot


def lyapunov(gains: IdentifierGains, e_acc: Float[Array, "3"],
             weight_error: Float[Array, "3 18"], J: Float[Array, "3 18 6"]) -> Float[Array, "3"]:
    """V_i = β_i e_i²/2 + W̃_iᵀW̃_i/(2γ_i) + W̃_iᵀ J_i Θ_i J_iᵀ W̃_i/2 (eq. LYPN2), per channel;
    W̃ = W − Ŵ for some constant reference weights W."""
    jw = jnp.einsum("cpk,cp->ck", J, weight_error)
    return (gains.beta * e_acc**2 / 2 + jnp.sum(weight_error**2, axis=1) / (2 * gains.gamma)
            + gains.theta * jnp.sum(jw**2, axis=1) / 2)
