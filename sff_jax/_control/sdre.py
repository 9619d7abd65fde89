"""Infinite-time SDRE tracking (thesis chapter 5.1): the CARE re-solved at every control step."""

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Array, Control, Float, HillState, ScalarLike
from sff_jax._common.status import Status
from sff_jax._control.care import lqr_gain
from sff_jax._control.lqr import TrackingTarget, tracking_target, weight_matrices
from sff_jax._control.sdc import HILL_B, sdc_matrix
from sff_jax._scenario.params import DynamicsParams, ScenarioParams


class SDREState(eqx.Module):
    """What the SDRE carries along the closed loop: the worst CARE outcome seen."""

    status: Array
    max_residual: Array


class SDRETracker(eqx.Module):
    """U = −K(X)(X − X_d) − Bᵀ(A(X_d)X_d − Ẋ_d), K(X) = R⁻¹BᵀP(X) from the CARE of the SDC
    matrix A(X) (thesis eqs. 24–26). The feed-forward is erratum 6's known-term cancellation
    applied to the SDC model; `feedforward=False` gives the thesis' eq. 26 as printed."""

    dynamics: DynamicsParams
    target: TrackingTarget
    Q: Float[Array, "6 6"]
    R: Float[Array, "3 3"]
    sdc: int = eqx.field(static=True, default=1)
    feedforward: bool = eqx.field(static=True, default=True)

    def gain(self, t: ScalarLike, X: HillState):
        A = sdc_matrix(self.sdc, t, X, self.dynamics)
        return lqr_gain(A, HILL_B, self.Q, self.R)

    def __call__(self, t: ScalarLike, X: HillState, carry: SDREState) -> tuple[Control,
                                                                              SDREState]:
        K, care = self.gain(t, X)
        x_d = self.target.state(t)
        U = -K @ (X - x_d)
        if self.feedforward:
            A_d = sdc_matrix(self.sdc, t, x_d, self.dynamics)
            U = U - HILL_B.T @ (A_d @ x_d - self.target.rate(t))
        carry = SDREState(status=jnp.maximum(carry.status, care.status),
                          max_residual=jnp.maximum(carry.max_residual, care.residual))
        return U, carry

    @staticmethod
    def initial_state() -> SDREState:
        return SDREState(status=jnp.array(Status.CONVERGED, dtype=jnp.int32),
                         max_residual=jnp.zeros(()))


DESIGNS = ("nominal", "plant")
"""What the SDRE's SDC model knows: the scenario's design chief, or the real plant's chief
(full model knowledge, the chapter-8 comparison)."""


def sdre_tracker(params: ScenarioParams, sdc: int = 1, feedforward: bool = True,
                 design: str = "nominal") -> SDRETracker:
    """The chapter-5.1 controller with Q = q·I₆, R = r·I₃, its SDC model on the design chief
    (`design="nominal"`) or on the real plant's chief (`"plant"`). The tracked orbit is the
    scenario's either way (the design chief's mean motion, SPEC §5)."""
    if design not in DESIGNS:
        raise ValueError(f"design {design!r}: choose one of {', '.join(DESIGNS)}")
    Q, R = weight_matrices(params)
    dynamics = params.plant if design == "plant" else params.dynamics
    return SDRETracker(dynamics=dynamics, target=tracking_target(params), Q=Q, R=R,
                       sdc=sdc, feedforward=feedforward)


def settling_time(ts: Float[Array, " N+1"], states: Float[Array, "N+1 6"],
                  target: TrackingTarget, tol_km: ScalarLike) -> Array:
    """First time after which the position tracking error |pos(X − X_d)| stays ≤ `tol_km`
    until the end (s); +inf when it never does."""
    x_d = jax.vmap(target.state)(ts)
    err = jnp.linalg.norm((states - x_d)[:, 0::2], axis=1)
    tail_max = jax.lax.cummax(err[::-1])[::-1]
    settled = tail_max <= tol_km
    first = jnp.argmax(settled)
    return jnp.where(jnp.any(settled), ts[first], jnp.inf)
