"""Infinite-time SDRE tracking (thesis chapter 5.1): the CARE re-solved at every control step,
optionally with integral action (thesis eq. 27)."""

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Array, Control, Float, HillState, ScalarLike
from sff_jax._common.status import Status
from sff_jax._control.care import lqr_gain
from sff_jax._control.lqr import TrackingTarget, tracking_target, weight_matrices
from sff_jax._control.sdc import HILL_B, sdc_form, sdc_matrix
from sff_jax._scenario.params import DynamicsParams, ScenarioParams

POSITION_ROWS = (0, 2, 4)
"""Rows of the Hill state that are positions (x, y, z)."""


class SDREState(eqx.Module):
    """What the SDRE carries along the closed loop: the worst CARE outcome seen, and the
    integral of the position tracking error ∫(r − r_d)dt (km·s; zero without integral
    action)."""

    status: Array
    max_residual: Array
    integral: Float[Array, "3"]


def integral_augmented(A: Float[Array, "6 6"], Q: Float[Array, "6 6"],
                       Q_I: Float[Array, "3 3"]):
    """(A_a, B_a, Q_a) of the SDRE with integral action on the position error: the state
    [X − X_d; ∫(r − r_d)dt] (9), A_a = [[A, 0], [C, 0]] with C the position rows, B_a = [B; 0],
    Q_a = diag(Q, Q_I).

    The thesis' eq. 27 integrates all six state errors. That augmented pair is not
    stabilisable: the integral of a velocity error is the matching position error plus a
    constant, d/dt(∫e_ẋ − e_x) = 0 whatever the control, a mode fixed at s = 0, so the CARE
    has no stabilising solution. Integrating the three position errors (as many integrators
    as inputs) is the standard form that keeps eq. 27's intent."""
    C = jnp.eye(6)[jnp.array(POSITION_ROWS)]
    A_a = jnp.block([[A, jnp.zeros((6, 3))], [C, jnp.zeros((3, 3))]])
    B_a = jnp.concatenate([HILL_B, jnp.zeros((3, 3))])
    Q_a = jnp.block([[Q, jnp.zeros((6, 3))], [jnp.zeros((3, 6)), Q_I]])
    return A_a, B_a, Q_a


class SDRETracker(eqx.Module):
    """U = −K(X)(X − X_d) − Bᵀ(A(X_d)X_d − Ẋ_d), K(X) = R⁻¹BᵀP(X) from the CARE of the SDC
    matrix A(X) (thesis eqs. 24–26). The feed-forward is the known-term cancellation of LQR
    tracking (docs/conventions.md, erratum 6) applied to the SDC model; `feedforward=False`
    gives the thesis' eq. 26 as printed.

    With `Q_I` (3×3, set by `integral=True` in `sdre_tracker`) the control gains integral
    action, U = −K_P(X)(X − X_d) − K_I(X)∫(r − r_d)dt (thesis eq. 27 on the position error,
    see `integral_augmented`), [K_P K_I] from the CARE of the augmented SDC model; the
    integral is accumulated over each sample period `dt` (s) by the rectangle rule."""

    dynamics: DynamicsParams
    target: TrackingTarget
    Q: Float[Array, "6 6"]
    R: Float[Array, "3 3"]
    Q_I: Float[Array, "3 3"] | None = None
    dt: ScalarLike = 0.0
    sdc: str = eqx.field(static=True, default="1", converter=sdc_form)
    feedforward: bool = eqx.field(static=True, default=True)

    def gain(self, t: ScalarLike, X: HillState):
        """K(X) (3×6, or 3×9 [K_P K_I] with integral action) and the CARE's `CareSolution`."""
        A = sdc_matrix(self.sdc, t, X, self.dynamics)
        if self.Q_I is None:
            return lqr_gain(A, HILL_B, self.Q, self.R)
        A_a, B_a, Q_a = integral_augmented(A, self.Q, self.Q_I)
        return lqr_gain(A_a, B_a, Q_a, self.R)

    def __call__(self, t: ScalarLike, X: HillState, carry: SDREState) -> tuple[Control,
                                                                              SDREState]:
        K, care = self.gain(t, X)
        x_d = self.target.state(t)
        error = X - x_d
        U = -K[:, :6] @ error
        integral = carry.integral
        if self.Q_I is not None:
            U = U - K[:, 6:] @ integral
            integral = integral + error[jnp.array(POSITION_ROWS)] * self.dt
        if self.feedforward:
            A_d = sdc_matrix(self.sdc, t, x_d, self.dynamics)
            U = U - HILL_B.T @ (A_d @ x_d - self.target.rate(t))
        carry = SDREState(status=jnp.maximum(carry.status, care.status),
                          max_residual=jnp.maximum(carry.max_residual, care.residual),
                          integral=integral)
        return U, carry

    @staticmethod
    def initial_state() -> SDREState:
        return SDREState(status=jnp.array(Status.CONVERGED, dtype=jnp.int32),
                         max_residual=jnp.zeros(()), integral=jnp.zeros(3))


DESIGNS = ("nominal", "plant")
"""What the SDRE's SDC model knows: the scenario's design chief, or the real plant's chief
(full model knowledge, the chapter-8 comparison)."""


def sdre_tracker(params: ScenarioParams, sdc: int | str = "1", feedforward: bool = True,
                 design: str = "nominal", integral: bool = False,
                 integral_weight: float | None = None) -> SDRETracker:
    """The chapter-5.1 controller with Q = q·I₆, R = r·I₃, its SDC model (`sdc`, one of
    `SDC_FORMS`) on the design chief (`design="nominal"`) or on the real plant's chief
    (`"plant"`). The tracked orbit is the scenario's either way (the design chief's mean motion;
    docs/conventions.md, relative-orbit parameters).

    `integral=True` adds integral action on the position error with Q_I = w·I₃, w =
    `integral_weight` (q's units per s²). The thesis states no integral weight; the default is
    ours, w = q·ω_c² with ω_c = (q/r)^{1/4} (rad/s) the bandwidth of the LQR on a double
    integrator with these weights, so the integrator acts on the loop's own time scale (a weight
    100× smaller leaves it too slow to settle within the presets' t_f)."""
    if design not in DESIGNS:
        raise ValueError(f"design {design!r}: choose one of {', '.join(DESIGNS)}")
    Q, R = weight_matrices(params)
    dynamics = params.plant if design == "plant" else params.dynamics
    Q_I = None
    if integral:
        w = params.q_weight * jnp.sqrt(params.q_weight / params.r_weight) \
            if integral_weight is None else integral_weight
        Q_I = w * jnp.eye(3)
    return SDRETracker(dynamics=dynamics, target=tracking_target(params), Q=Q, R=R, Q_I=Q_I,
                       dt=params.dt, sdc=sdc, feedforward=feedforward)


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
