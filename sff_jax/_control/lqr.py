"""Infinite-time LQR tracking on the HCW model (thesis chapter 4; docs/methods/lqr.md; the
feed-forward of docs/conventions.md, erratum 6)."""

import equinox as eqx
import jax.numpy as jnp

from sff_jax._common.custom_types import Array, Control, Float, HillState, Scalar, ScalarLike
from sff_jax._control.care import CareSolution, lqr_gain
from sff_jax._control.sdc import HILL_B
from sff_jax._scenario.params import RelativeOrbitParams, ScenarioParams
from sff_jax._scenario.relative_orbit import relative_orbit_rate, relative_orbit_state


def hcw_matrix(omega: ScalarLike) -> Float[Array, "6 6"]:
    """System matrix A of the HCW model (thesis eq. LINEAR_EOM_STATE_SPACE_FORM), thesis order."""
    w = jnp.asarray(omega, dtype=jnp.float64)
    z, one = jnp.zeros_like(w), jnp.ones_like(w)
    return jnp.array([
        [z, one, z, z, z, z],
        [3 * w**2, z, z, 2 * w, z, z],
        [z, z, z, one, z, z],
        [z, -2 * w, z, z, z, z],
        [z, z, z, z, z, one],
        [z, z, z, z, -(w**2), z],
    ])


class TrackingTarget(eqx.Module):
    """The final relative orbit as a moving reference X_d(t) (docs/conventions.md, relative-orbit
    parameters; the design chief's ω)."""

    orbit: RelativeOrbitParams
    omega: Scalar

    def state(self, t: ScalarLike) -> HillState:
        return relative_orbit_state(self.orbit, t, self.omega)

    def rate(self, t: ScalarLike) -> HillState:
        return relative_orbit_rate(self.orbit, t, self.omega)


def tracking_target(params: ScenarioParams) -> TrackingTarget:
    """The scenario's final relative orbit as a tracking reference."""
    return TrackingTarget(orbit=params.final, omega=params.dynamics.mean_motion)


def weight_matrices(params: ScenarioParams) -> tuple[Float[Array, "6 6"], Float[Array, "3 3"]]:
    """Q = q·I₆ and R = r·I₃ of the scenario."""
    return params.q_weight * jnp.eye(6), params.r_weight * jnp.eye(3)


class LQRTracker(eqx.Module):
    """U = −K(X − X_d) − Bᵀ(A X_d − Ẋ_d) (thesis eq. LQR_EQN_FINAL; docs/conventions.md,
    erratum 6: the known term is cancelled through B, BᵀB = I). For the HCW design model X_d is
    itself an HCW solution, so the feed-forward vanishes and this is pure LQR tracking."""

    K: Float[Array, "3 6"]
    A: Float[Array, "6 6"]
    target: TrackingTarget

    def __call__(self, t: ScalarLike, X: HillState, carry) -> tuple[Control, object]:
        x_d = self.target.state(t)
        feedforward = HILL_B.T @ (self.A @ x_d - self.target.rate(t))
        return -self.K @ (X - x_d) - feedforward, carry


def lqr_tracker(params: ScenarioParams) -> tuple[LQRTracker, CareSolution]:
    """The chapter-4 controller: HCW model of the design chief, Q = q·I₆, R = r·I₃."""
    A = hcw_matrix(params.dynamics.mean_motion)
    Q, R = weight_matrices(params)
    K, care = lqr_gain(A, HILL_B, Q, R)
    return LQRTracker(K=K, A=A, target=tracking_target(params)), care
