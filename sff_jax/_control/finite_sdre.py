"""Finite-time SDRE with a hard terminal constraint (thesis chapter 5.2; docs/methods/fsdre.md).

At every step t_k the SDC system is frozen at X_k and the two-point boundary-value problem of
Ẋ = A(X_k)X + BU, min ½∫(XᵀQX + UᵀRU)dt, X(t_f) = X_f is solved in closed form with the
Hamiltonian H = [[A, −BR⁻¹Bᵀ], [−Q, −Aᵀ]] (docs/conventions.md, erratum 5: −Q) and
Φ = expm(H(t_f − t_k)):
λ_k = Φ₁₂⁻¹(X_f − Φ₁₁X_k) (eq. LAMBDA_TO_CALC), U = −R⁻¹Bᵀλ (eq. Optimal_control).

Conditioning of Φ₁₂ (measured on thesis-fsdre-e015). In km and km/s units the
rows of Φ₁₂ differ by orders of magnitude: its condition number is 2e6 at t_f − t = 2000 s and
18 at 1 s, and it tends to 12/(t_f − t)² as the horizon vanishes, while the entries themselves
vanish like (t_f − t)/r. Handled by:
1. solving Φ₁₂λ = r after row and column equilibration (`_equilibrated_solve`): the scaled
   matrix has a condition number of 10–25 over the whole transfer, whatever the horizon;
2. holding on each step the plan's control at the middle of the step, t_k + Δt/2 (a
   second-order sampling of the continuous plan) instead of at t_k, so the re-planned
   trajectory has no first-order ZOH defect left for the last, short-horizon plans to correct;
3. optionally (`freeze_steps`) following the last plan open loop over the final steps,
   λ(t) from expm(H_j(t − t_j))[X_j; λ_j], so nothing is divided by a vanishing Gramian.
With 1 and 2, re-planning up to the last step is bounded (the last controls stay within a few
per cent of the transfer's) and the most accurate (6.8e-8 km vs 3.9e-7 km with 5 frozen
steps), so `freeze_steps` defaults to 0.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.scipy.linalg import expm

from sff_jax._common.custom_types import Array, Control, Float, HillState, Scalar, ScalarLike
from sff_jax._common.status import Status
from sff_jax._control.lqr import weight_matrices
from sff_jax._control.sdc import HILL_B, sdc_form, sdc_matrix
from sff_jax._scenario.params import DynamicsParams, ScenarioParams
from sff_jax._scenario.relative_orbit import target_state


class FSDREPlan(eqx.Module):
    """The current two-point-boundary-value plan and the worst outcome so far."""

    t: Scalar
    """Time the plan was made, s."""
    X: HillState
    lam: Float[Array, "6"]
    H: Float[Array, "12 12"]
    status: Array


def equilibration(M: Float[Array, "n n"]) -> tuple[Array, Array]:
    """Row then column scalings (each max-|entry| to 1) of M; diag(row)·M·diag(col) is what
    `_equilibrated_solve` factorises."""
    row = 1.0 / jnp.max(jnp.abs(M), axis=1)
    col = 1.0 / jnp.max(jnp.abs(M * row[:, None]), axis=0)
    return row, col


def _equilibrated_solve(M: Float[Array, "n n"], r: Float[Array, " n"]) -> Array:
    row, col = equilibration(M)
    return jnp.linalg.solve(M * row[:, None] * col[None, :], r * row) * col


class FiniteSDREController(eqx.Module):
    """Sampled finite-time SDRE controller (call as `controller(t, X, plan)`)."""

    dynamics: DynamicsParams
    X_f: HillState
    t_f: Scalar
    dt: Scalar
    Q: Float[Array, "6 6"]
    R: Float[Array, "3 3"]
    sdc: str = eqx.field(static=True, default="1", converter=sdc_form)
    freeze_steps: int = eqx.field(static=True, default=0)

    def hamiltonian(self, t: ScalarLike, X: HillState) -> Float[Array, "12 12"]:
        A = sdc_matrix(self.sdc, t, X, self.dynamics)
        G = HILL_B @ jnp.linalg.solve(self.R, HILL_B.T)
        return jnp.block([[A, -G], [-self.Q, -A.T]])

    def replan(self, t: ScalarLike, X: HillState, plan: FSDREPlan) -> FSDREPlan:
        H = self.hamiltonian(t, X)
        phi = expm(H * (self.t_f - t))
        lam = _equilibrated_solve(phi[:6, 6:], self.X_f - phi[:6, :6] @ X)
        bad = ~jnp.all(jnp.isfinite(lam))
        status = jnp.maximum(plan.status, jnp.where(bad, Status.FAILED, Status.CONVERGED))
        return FSDREPlan(t=jnp.asarray(t, jnp.float64), X=X, lam=lam, H=H,
                         status=status.astype(jnp.int32))

    def __call__(self, t: ScalarLike, X: HillState, plan: FSDREPlan) -> tuple[Control,
                                                                            FSDREPlan]:
        if self.freeze_steps > 0:
            frozen = self.t_f - t < (self.freeze_steps - 0.5) * self.dt
            plan = jax.lax.cond(frozen, lambda: plan, lambda: self.replan(t, X, plan))
        else:
            plan = self.replan(t, X, plan)
        z = expm(plan.H * (t + 0.5 * self.dt - plan.t)) @ jnp.concatenate([plan.X, plan.lam])
        U = -jnp.linalg.solve(self.R, HILL_B.T @ z[6:])
        return U, plan

    def initial_plan(self) -> FSDREPlan:
        return FSDREPlan(t=jnp.zeros(()), X=jnp.zeros(6), lam=jnp.zeros(6),
                         H=jnp.zeros((12, 12)),
                         status=jnp.array(Status.CONVERGED, dtype=jnp.int32))


def finite_sdre(params: ScenarioParams, sdc: int | str = "1", freeze_steps: int = 0,
                q_weight: ScalarLike = 0.0) -> FiniteSDREController:
    """The chapter-5.2 controller: target X*(t_f), Q = q·I₆ with the thesis' q = 0 by default
    (hard terminal constraint, minimum effort), R = r·I₃ from the scenario."""
    _, R = weight_matrices(params)
    Q = q_weight * jnp.eye(6)
    return FiniteSDREController(dynamics=params.dynamics, X_f=target_state(params), t_f=params.tf,
                      dt=params.dt, Q=Q, R=R, sdc=sdc, freeze_steps=freeze_steps)
