"""NN1 of thesis chapter 8: an RBF network for the extra costate λ₂, trained in closed form.

λ = λ₁ + λ₂ (eq. COSTATEBRK): λ₁ = P(X − X_d) from the nominal LQR, λ₂ = W_cᵀφ(X̃) from a
Gaussian RBF network with a bias unit, X̃ the scaled Hill state. Each control step the weights
minimise ½|λ₂ᵗ − W_cᵀφ|² + ½R₁|W_c − W_p|² against a target λ₂ᵗ from one backward step of the
costate equation (section "LQR and Online training", steps 1–6; `costate_target`). The
minimiser is eq. NN2_Weight; as the normal equations (φφᵀ + R₁I)W_c = φλ₂ᵗᵀ + R₁W_p have a
rank-one left side it is, exactly, W_c = W_p + φ(λ₂ᵗ − W_pᵀφ)ᵀ/(φᵀφ + R₁)
(Sherman–Morrison; the thesis prints it as a matrix "division").

Two posings of the costate step (static `posing`):

- ``"thesis"``: the chapter-8 Hamiltonian H = ½(eᵀQe + UᵀRU) + λᵀ(AX + BU + d̂)
  (docs/conventions.md, erratum 9: UᵀRU), λ̇ = −Qe − (A + ∂d̂/∂X)ᵀλ. For a frozen disturbance
  its fixed point is the infinite-horizon affine costate λ₂ = −A_cl^{−T}P d̂, reached at the
  closed loop's own rate (hundreds of seconds): a lag the thesis' transfer cannot afford.
- ``"cancel"`` (default): the control cost is counted from the control that cancels the
  identified disturbance through B, U = −Bᵀd̂ + V, ∫VᵀRV — the same known-term cancellation as
  LQR tracking (docs/conventions.md, erratum 6), now with NN2's estimate. Then
  λ₂ = BRd̂_acc + NN1, and NN1 is trained on the costate step of the compensated model
  (d̂ − BBᵀd̂ = 0).
"""

import equinox as eqx
import jax.numpy as jnp

from sff_jax._common import small_linalg as small_linalg
from sff_jax._common.custom_types import Array, Float, HillState, Scalar, ScalarLike

POSINGS = ("cancel", "thesis")


class RBFNetwork(eqx.Module):
    """Gaussian RBF layer on the scaled Hill state: φ = [1, exp(−|X̃ − c_j|²/(2σ_j²))]."""

    centres: Float[Array, "n 6"]
    """Centres c_j in the scaled state (`BasisScales.state` units)."""
    widths: Float[Array, " n"]
    """Widths σ_j > 0, scaled-state units."""

    def features(self, X_scaled: Float[Array, "6"]) -> Float[Array, " n+1"]:
        """φ(X̃): the bias unit then one Gaussian per centre."""
        d2 = jnp.sum((X_scaled - self.centres) ** 2, axis=1)
        return jnp.concatenate([jnp.ones((1,)), jnp.exp(-d2 / (2 * self.widths**2))])


def closed_form_update(W_p: Float[Array, "n 6"], phi: Float[Array, " n"],
                       target: Float[Array, "6"], r1: ScalarLike) -> Float[Array, "n 6"]:
    """argmin_W ½|target − Wᵀφ|² + ½R₁|W − W_p|² (eq. NN2_Weight), exactly:
    W_p + φ(target − W_pᵀφ)ᵀ/(φᵀφ + R₁)."""
    residual = target - W_p.T @ phi
    return W_p + jnp.outer(phi, residual) / (phi @ phi + r1)


class CostateStep(eqx.Module):
    """What one backward costate step needs: the nominal model, LQR Riccati matrix, weights and
    step. `posing`: see the module docstring."""

    A: Float[Array, "6 6"]
    B: Float[Array, "6 3"]
    P: Float[Array, "6 6"]
    Q: Float[Array, "6 6"]
    R: Float[Array, "3 3"]
    dt: Scalar
    posing: str = eqx.field(static=True, default="cancel")

    def extra_costate(self, nn1: HillState, d_acc: Float[Array, "3"]) -> HillState:
        """λ₂: NN1's output, plus (``"cancel"``) the cancelling costate BRd̂, whose control
        −R⁻¹Bᵀ(BRd̂) = −d̂ cancels the identified disturbance (BᵀB = I)."""
        if self.posing == "cancel":
            return nn1 + self.B @ (self.R @ d_acc)
        return nn1

    def target(self, lam1: HillState, e_next: HillState, e_next_nominal: HillState,
               nn1_next: HillState, d_jacobian_next: Float[Array, "6 6"]) -> HillState:
        """NN1's target (steps 4–6): λᵗ_{k+1} − λ_{1,k+1}, with
        λᵗ_{k+1} = ΔtQe_{k+1} + (I + Δt(A + ∂d̂/∂X))ᵀλ_{k+2} (eq. COSTATE_L, one Euler step
        backward) at the predicted state, whose tracking error is e_{k+1};
        λ_{k+2} = Pe_{k+1} + NN1(X_{k+1}), `d_jacobian_next` = ∂d̂/∂X there.

        The same step taken for the nominal LQR alone (prediction `e_next_nominal` with the
        LQR control, no d̂, NN1 = 0) is subtracted: for the exact costate λ₁ = Pe it is zero
        in continuous time (the CARE), and what it leaves is the Euler steps' O(Δt²)
        residual, which the recursion would otherwise accumulate over 1/(Δt·|eig A_cl|) steps
        into a spurious costate (a few hundred, measured, on the thesis scenario).

        ``"cancel"``: the step is taken on the compensated model (the prediction already has
        the cancelling control, and d̂ − BBᵀd̂ = 0 leaves no ∂d̂/∂X term), so NN1 learns only
        the costate correction of that model, and the cancellation follows d̂ at once. (Were
        BRd̂ carried inside NN1, a function of the state alone, each change of d̂ in time would
        be fed back through λ_{k+2} and undone at the closed loop's rate.)"""
        jac = self.A if self.posing == "cancel" else self.A + d_jacobian_next
        step = jnp.eye(6) + self.dt * jac
        lam_t = self.dt * (self.Q @ e_next) + step.T @ (self.P @ e_next + nn1_next)
        nominal = (self.dt * (self.Q @ e_next_nominal)
                   + (jnp.eye(6) + self.dt * self.A).T @ (self.P @ e_next_nominal))
        return lam_t - nominal


def control_from_costate(R: Float[Array, "3 3"], B: Float[Array, "6 3"],
                         lam: HillState) -> Float[Array, "3"]:
    """U = −R⁻¹Bᵀλ (the optimal-control equation), km/s²."""
    return -small_linalg.solve(R, B.T @ lam)
