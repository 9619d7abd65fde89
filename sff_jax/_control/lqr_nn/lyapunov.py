"""The chapter-8 Lyapunov condition checked numerically on a closed-loop run.

With ideal weights W_i (d_i = W_iᵀΦ_i + ε_i) the weight update eq. WEIGHTUPD makes
V̇_i = β_i e_i ε_i − k_τi β_i e_i² (thesis section "Lyapunov Analysis and Weight Update Rule"),
so V̇_i ≤ 0 wherever |e_i| > |ε_i|/k_τi. Here W_i is the least-squares fit of the actual
disturbance over the run (any constant W makes the statement true; the fit makes ε small and
the condition's region large), V_i is eq. LYPN2 evaluated on the recorded e, Ŵ and X, and V̇_i
comes from central differences of that record — independent of the update law's own
algebra. The thesis derivation holds J_i = ∂Φ_i/∂X fixed; its rate enters V̇ as
½W̃ᵀ(d/dt JΘJᵀ)W̃, negligible for Θ ≪ 1/γ.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._common.custom_types import Array, Float
from sff_jax._control.lqr_nn.controller import LQRNNRun, LQRNNSettings, basis_scales
from sff_jax._control.lqr_nn.identifier import ACCELERATION_ROWS, basis, basis_jacobian, lyapunov
from sff_jax._scenario.params import ScenarioParams


class LyapunovCheck(eqx.Module):
    """V_i and its numerical rate along a run, with the thesis' region |e_i| > |ε_i|/k_τi."""

    ts: Float[Array, " K"]
    """Times of the central differences (the interior grid points), s."""
    V: Float[Array, "K 3"]
    V_dot: Float[Array, "K 3"]
    """dV_i/dt by central differences of the record."""
    predicted_V_dot: Float[Array, "K 3"]
    """β_i e_i ε_i − k_τi β_i e_i² (the thesis' V̇ for the update law)."""
    error: Float[Array, "K 3"]
    """e_i = x_i − xᵃ_i in the acceleration channels, km/s."""
    epsilon: Float[Array, "K 3"]
    """ε_i = d_i − W_iᵀΦ_i, km/s²."""
    in_region: Float[Array, "K 3"]
    """|e_i| > |ε_i|/k_τi."""
    reference_weights: Float[Array, "3 18"]


def _basis_along(params: ScenarioParams, run: LQRNNRun):
    scales = basis_scales(params)
    return jax.vmap(lambda t, X: basis(scales, t, X))(run.ts[:-1], run.states[:-1])


def ideal_weights(params: ScenarioParams, run: LQRNNRun, phi=None) -> np.ndarray:
    """The constant weights that best fit the actual disturbance over the run (least squares
    per channel; minimum-norm, so the zero-padded basis elements get zero weight). `phi`: the
    basis along the run (K, 3, 18), if already evaluated."""
    phi = np.asarray(_basis_along(params, run) if phi is None else phi)
    d = np.asarray(run.disturbance)
    return np.stack([np.linalg.lstsq(phi[:, i], d[:, i], rcond=None)[0] for i in range(3)])


def lyapunov_check(params: ScenarioParams, settings: LQRNNSettings,
                   run: LQRNNRun) -> LyapunovCheck:
    """Evaluate the Lyapunov function of eq. LYPN2 along `run` (recorded at every Δt) for the
    least-squares ideal weights, and its rate by central differences."""
    scales = basis_scales(params)
    gains = settings.gains
    phi = _basis_along(params, run)
    W = jnp.asarray(ideal_weights(params, run, phi))
    rows = jnp.array(ACCELERATION_ROWS)
    ts, X = run.ts[:-1], run.states[:-1]
    e = (X - run.virtual_states[:-1])[:, rows]
    J = jax.vmap(lambda t, s: basis_jacobian(scales, t, s))(ts, X)
    V = jax.vmap(lambda ek, Wk, Jk: lyapunov(gains, ek, W - Wk, Jk))(e, run.weights[:-1], J)
    eps = run.disturbance - jnp.sum(W * phi, axis=2)
    inner = slice(1, -1)
    V_dot = (V[2:] - V[:-2]) / (2 * params.dt)
    k_tau = gains.k_tau[rows]
    predicted = gains.beta * e * eps - k_tau * gains.beta * e**2
    return LyapunovCheck(ts=ts[inner], V=V[inner], V_dot=V_dot, predicted_V_dot=predicted[inner],
                         error=e[inner], epsilon=eps[inner],
                         in_region=jnp.abs(e[inner]) > jnp.abs(eps[inner]) / k_tau,
                         reference_weights=W)
