"""LQR + NN (thesis chapter 8): the nominal LQR augmented by online-trained networks.

The controller knows only the nominal model (the scenario's design chief, HCW, no J2). Each
control step k (digital, U_k held on [t_k, t_k + Δt)):

1. λ₁ = P(X_k − X_d(t_k)) from the nominal LQR, λ₂ = W_cᵀφ(X_k) from NN1 (`_nn_costate`);
2. NN2 (`_nn_identifier`) has been trained continuously on the channel errors e = X − Xᵃ;
3. the virtual plant predicts X_{k+1} = X_k + Δt(AX_k + BU_k + d̂(X_k) + K_τe_k);
4. LQR and NN1 give λ_{k+2} at X_{k+1};
5. one backward costate step gives λᵗ_{k+1}; 6. λ₂ᵗ = λᵗ_{k+1} − λ₁; NN1 is updated in
   closed form (eq. NN2_Weight) and U_k = −R⁻¹Bᵀ(λ₁ + λ₂) (plus the LQR tracker's
   feed-forward, zero for an HCW reference).

Between samples the plant, the virtual plant and the NN2 weights are one ODE integrated by
diffrax (Dopri8, the `Integrator` settings). The whole closed loop is one `lax.scan` whose
carry holds the plant state and every network weight; it is jitted once per (model, N,
network sizes, posing) and `vmap`s over scenarios and over every hyper-parameter array.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._common.custom_types import Array, Float, Scalar
from sff_jax._common.status import Status
from sff_jax._control.lqr import lqr_tracker, weight_matrices
from sff_jax._control.lqr_nn.costate import (
    POSINGS,
    CostateStep,
    RBFNetwork,
    closed_form_update,
    control_from_costate,
)
from sff_jax._control.lqr_nn.identifier import (
    ACCELERATION_ROWS,
    BASIS_SIZE,
    BasisScales,
    IdentifierGains,
    basis,
    default_gains,
    identified,
    identified_full,
    identifier_rates,
)
from sff_jax._control.sdc import HILL_B
from sff_jax._dynamics.model import InertialTruth, Model, default_plant, get_model
from sff_jax._dynamics.simulate import Integrator
from sff_jax._scenario.params import ScenarioParams
from sff_jax._scenario.relative_orbit import initial_state, relative_orbit_state, target_state
from sff_jax._scoring.solution import Solution, score

_ACC = np.asarray(ACCELERATION_ROWS)


class LQRNNSettings(eqx.Module):
    """Every hyper-parameter of the LQR + NN controller. Arrays (vmappable); the network sizes
    and `posing` are static."""

    gains: IdentifierGains
    """NN2: K_τ, β, γ, Θ."""
    rbf: RBFNetwork
    """NN1: centres and widths."""
    r1: Scalar
    """R₁ ≥ 0, the weight on |W_c − W_p|² in NN1's update (dimensionless in φ)."""
    posing: str = eqx.field(static=True, default="cancel")
    """Costate posing of NN1's target: "cancel" or "thesis" (see `_nn_costate`)."""


def basis_scales(params: ScenarioParams) -> BasisScales:
    """The basis' scales from the nominal model: L = max(ρ_initial, ρ_final, 1 m)."""
    d = params.dynamics
    length = jnp.maximum(jnp.maximum(params.initial.rho, params.final.rho), 1e-3)
    return BasisScales(length=length, rate=d.mean_motion, radius=d.a,
                       latitude0=d.argp + d.nu0)


def default_settings(params: ScenarioParams, *, centres: int = 8, posing: str = "cancel",
                     r1: float = 1e-3) -> LQRNNSettings:
    """Defaults: `default_gains()`; NN1 with `centres` Gaussians of width 1 (scaled state)
    placed half on the initial and half on the final relative orbit at evenly spaced times of
    the transfer (the states the deputy passes), R₁ = 1e-3."""
    if posing not in POSINGS:
        raise ValueError(f"posing {posing!r}: choose one of {', '.join(POSINGS)}")
    if centres < 2:
        raise ValueError(f"centres = {centres}: need at least 2 (initial and final orbit)")
    scale = basis_scales(params).state
    w = params.dynamics.mean_motion
    half = centres // 2
    t_a = jnp.linspace(0.0, 1.0, half) * params.tf
    t_b = jnp.linspace(0.0, 1.0, centres - half) * params.tf
    pts = jnp.concatenate([
        jax.vmap(lambda t: relative_orbit_state(params.initial, t, w))(t_a),
        jax.vmap(lambda t: relative_orbit_state(params.final, t, w))(t_b)]) / scale
    rbf = RBFNetwork(centres=pts, widths=jnp.ones(centres))
    return LQRNNSettings(gains=default_gains(), rbf=rbf, r1=jnp.asarray(r1, jnp.float64),
                         posing=posing)


class LQRNNRun(eqx.Module):
    """A closed-loop LQR + NN run on the grid t_k = kΔt (k = 0…N)."""

    ts: Float[Array, " N+1"]
    states: Float[Array, "N+1 6"]
    """Plant Hill states, km and km/s."""
    controls: Float[Array, "N 3"]
    """U_k, km/s²."""
    virtual_states: Float[Array, "N+1 6"]
    """Virtual-plant states Xᵃ."""
    weights: Float[Array, "N+1 3 18"]
    """NN2 weights Ŵ (km/s², per channel)."""
    disturbance: Float[Array, "N 3"]
    """The plant's actual d at (t_k, X_k): its Hill-frame acceleration minus (AX_k + BU_k)."""
    identified_disturbance: Float[Array, "N 3"]
    """NN2's d̂ at (t_k, X_k), km/s²."""
    lambda2: Float[Array, "N 6"]
    """NN1's λ₂ used at each step."""
    rbf_weights: Float[Array, "n 6"]
    """NN1's final weights."""
    success: Array


def _actual_disturbance(model: Model, plant, A, t, x, U):
    """d = d/dt(Hill state) − AX − BU in the acceleration rows: the Hill-frame rate of the
    plant's own state mapped through `to_hill` (a JVP), exact for every model."""
    X, X_dot = jax.jvp(lambda s: model.to_hill(s, plant), (x,),
                       (model.vector_field(t, x, U, plant),))
    return (X_dot - A @ X - HILL_B @ U)[_ACC]


def _closed_loop(model: Model, params: ScenarioParams, settings: LQRNNSettings,
                 integrator: Integrator, X0=None, sense=None, act=None) -> LQRNNRun:
    """The closed loop from the Hill state `X0` (default the scenario's). A guided flight
    (`sff_jax.fly`) passes `sense(k) -> navigation offset (6,)`, added to every state the
    controller and its identifier see over [t_k, t_k + Δt) (the virtual plant starts at the
    first estimate), and `act(k, U) -> (command, acceleration)`: the command the thrusters are
    given for the controller's U (saturated at a limit), which the networks are told and the
    run records, and what the plant feels (thrust errors, an unmodelled acceleration). The
    recorded `states` are the plant's, without the offset."""
    tracker, care = lqr_tracker(params)
    A, target = tracker.A, tracker.target
    Q, R = weight_matrices(params)
    step_spec = CostateStep(A=A, B=HILL_B, P=care.P, Q=Q, R=R, dt=params.dt,
                            posing=settings.posing)
    scales = basis_scales(params)
    gains = settings.gains
    plant = params.plant
    dt = params.dt

    def lqr_part(t, X):
        x_d = target.state(t)
        feedforward = HILL_B.T @ (A @ x_d - target.rate(t))
        return care.P @ (X - x_d), X - x_d, feedforward

    def field(t, z, args):
        U, U_plant, offset = args
        x, Xa, W = z
        X = model.to_hill(x, plant) + offset
        Xa_dot, W_dot = identifier_rates(gains, scales, A, t, X, Xa, W, U)
        return model.vector_field(t, x, U_plant, plant), Xa_dot, W_dot

    def step(carry, k):
        x, Xa, W, Wc, ok = carry
        t = k * dt
        offset = jnp.zeros(6) if sense is None else sense(k)
        X_true = model.to_hill(x, plant)
        X = X_true + offset
        lam1, _, ff = lqr_part(t, X)
        phi = settings.rbf.features(X / scales.state)
        d_now = identified(W, basis(scales, t, X))
        lam2_pre = step_spec.extra_costate(Wc.T @ phi, d_now)
        U_pre = control_from_costate(R, HILL_B, lam1 + lam2_pre) - ff
        # Steps 3–6: predict with the virtual plant, take one costate step back from there.
        X_next = X + dt * (A @ X + HILL_B @ U_pre + HILL_B @ d_now + gains.k_tau * (X - Xa))
        t_next = t + dt
        _, e_next, _ = lqr_part(t_next, X_next)
        U_lqr = control_from_costate(R, HILL_B, lam1) - ff
        e_nominal = X + dt * (A @ X + HILL_B @ U_lqr) - target.state(t_next)
        nn1_next = Wc.T @ settings.rbf.features(X_next / scales.state)
        if settings.posing == "thesis":  # only the printed posing has a ∂d̂/∂X term
            d_jac = jax.jacfwd(lambda s: identified_full(W, basis(scales, t_next, s)))(X_next)
        else:
            d_jac = jnp.zeros((6, 6))
        Wc = closed_form_update(Wc, phi, step_spec.target(lam1, e_next, e_nominal, nn1_next, d_jac),
                                settings.r1)
        lam2 = step_spec.extra_costate(Wc.T @ phi, d_now)
        U = control_from_costate(R, HILL_B, lam1 + lam2) - ff
        U, U_plant = (U, U) if act is None else act(k, U)
        (x_new, Xa_new, W_new), success = integrator.solve_interval(
            field, (x, Xa, W), (U, U_plant, offset), t, t_next)
        ok = ok & success
        record = (X_true, U, Xa, W, _actual_disturbance(model, plant, A, t, x, U_plant), d_now,
                  lam2)
        return (x_new, Xa_new, W_new, Wc, ok), record

    X0 = initial_state(params) if X0 is None else X0
    x0 = model.initial_state(X0, plant)
    n_c = settings.rbf.centres.shape[0]
    Xa0 = X0 if sense is None else X0 + sense(0)
    carry0 = (x0, Xa0, jnp.zeros((3, BASIS_SIZE)), jnp.zeros((n_c + 1, 6)), jnp.array(True))
    (x_f, Xa_f, W_f, Wc_f, ok), (Xs, Us, Xas, Ws, ds, dhs, lam2s) = jax.lax.scan(
        step, carry0, jnp.arange(params.n_steps))
    return LQRNNRun(
        ts=params.times, states=jnp.concatenate([Xs, model.to_hill(x_f, plant)[None]]),
        controls=Us, virtual_states=jnp.concatenate([Xas, Xa_f[None]]),
        weights=jnp.concatenate([Ws, W_f[None]]), disturbance=ds,
        identified_disturbance=dhs, lambda2=lam2s, rbf_weights=Wc_f, success=ok)


def _settings_or_default(params, settings):
    return default_settings(params) if settings is None else settings


@eqx.filter_jit
def simulate_lqr_nn(params: ScenarioParams, settings: LQRNNSettings | None = None, *,
                    model: str | Model = "truth") -> LQRNNRun:
    """The LQR + NN closed loop on the plant `model` (real plant chief `params.plant`), with
    every history (states, virtual states, NN2 weights, actual and identified disturbance,
    λ₂). `settings` default: `default_settings(params)`."""
    return _closed_loop(get_model(model), params, _settings_or_default(params, settings),
                        Integrator(throw=False))


def disturbance_relative_error(run: LQRNNRun, skip: int = 0) -> Array:
    """|d − d̂|/|d| over the run (Frobenius norms over steps k ≥ `skip` and the three
    channels)."""
    d, dh = run.disturbance[skip:], run.identified_disturbance[skip:]
    return jnp.linalg.norm(d - dh) / jnp.linalg.norm(d)


WARMUP_S = 100.0
"""The identifier starts from zero weights; `identified_disturbance_error_after_warmup` skips
the first 100 s."""


@eqx.filter_jit
def solve_lqr_nn(params: ScenarioParams, *, model: str | Model = "truth",
                 settings: LQRNNSettings | None = None, posing: str = "cancel") -> Solution:
    """LQR + NN (thesis chapter 8) closed loop on `model`, scored on the truth plant.
    `settings` default: `default_settings(params, posing=posing)`.

    `info`: `identified_disturbance_error` (|d − d̂|/|d| over the transfer),
    `identified_disturbance_error_after_warmup` (from t = 100 s), `virtual_terminal_error_km`
    (|position of Xᵃ(t_f) − X*(t_f)|, the identified plant's prediction), `care_residual`.
    """
    model = get_model(model)
    if settings is None:
        settings = default_settings(params, posing=posing)
    run = simulate_lqr_nn(params, settings, model=model)
    _, care = lqr_tracker(params)
    skip = jnp.minimum(jnp.round(WARMUP_S / params.dt), params.n_steps - 1).astype(int)
    d, dh = run.disturbance, run.identified_disturbance
    keep = (jnp.arange(params.n_steps) >= skip)[:, None]
    after = jnp.linalg.norm(jnp.where(keep, d - dh, 0.0)) / jnp.linalg.norm(
        jnp.where(keep, d, 0.0))
    virtual_error = jnp.linalg.norm((run.virtual_states[-1] - target_state(params))[0::2])
    info = {"identified_disturbance_error": disturbance_relative_error(run),
            "identified_disturbance_error_after_warmup": after,
            "virtual_terminal_error_km": virtual_error, "care_residual": care.residual}
    status = jnp.maximum(jnp.where(run.success, Status.CONVERGED, Status.FAILED), care.status)
    truth_states = run.states if type(model) is InertialTruth else None
    return score("lqr-nn", params, run.controls, run.states, status, 1, info=info,
                 truth_states=truth_states, plant=default_plant(model))
