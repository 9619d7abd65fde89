"""Model Predictive Static Programming (thesis chapter 6) on any model and discrete map.

Per iteration: roll the discrete map F out under the current controls (one scan), take the
per-step Jacobians ∂F/∂X, ∂F/∂U of every step at once (`DiscreteMap.jacobians`: `jax.jacfwd`
vmapped over time), run the backward recursion W_k = W_{k+1}∂F_k/∂X_k, B_k = W_{k+1}∂F_k/∂U_k
from W_N = ∂h/∂X_N (thesis eq. b_coeff) in one scan, and apply the closed-form update. The
output map h is the model's map to the Hill state (identity for the Hill models; ECI →
osculating Hill for the truth).
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Array
from sff_jax._control.lqr import lqr_tracker
from sff_jax._dynamics.discrete import DiscreteMap
from sff_jax._dynamics.model import Model, default_plant, get_model, is_builtin
from sff_jax._scenario.params import DynamicsParams, ScenarioParams
from sff_jax._scenario.relative_orbit import initial_state, target_state
from sff_jax._scoring.solution import Solution, score
from sff_jax._static_programming.batch_last import (
    batched_iterations,
    batched_linear_feedback_rollout,
)
from sff_jax._static_programming.fuel import update_rule
from sff_jax._static_programming.iteration import IterationOptions, closed_form_update

GUESSES = ("lqr", "zero")
DEFAULT_OPTIONS = IterationOptions()


def lqr_guess(fmap: DiscreteMap, params: ScenarioParams, chiefs=None,
              batch_last: bool = True) -> jax.Array:
    """The chapter-6 guess: the LQR tracker flown closed loop through the discrete map.
    `chiefs`: `fmap.chiefs(N, params.dynamics, Δt)` if the caller has them already.

    The tracker is linear in the state, U_k = −K·X_k + ref_k with ref_k = its output at X = 0
    (the reference and feed-forward terms, computed for all steps at once); under vmap the
    closed loop runs batch last (`batched_linear_feedback_rollout`). `batch_last=False` keeps
    the one-scenario scan under vmap too: needed to differentiate through the guess in reverse
    mode, which `custom_vmap` does not support."""
    tracker, _ = lqr_tracker(params)
    dyn = params.dynamics
    x0 = fmap.model.initial_state(initial_state(params), dyn)
    if chiefs is None:
        chiefs = fmap.chiefs(params.n_steps, dyn, params.dt)
    ts = params.dt * jnp.arange(params.n_steps, dtype=jnp.float64)
    ref = jax.vmap(lambda t: tracker(t, jnp.zeros(6), None)[0])(ts)
    rollout = batched_linear_feedback_rollout(fmap, batched=batch_last)
    return rollout(tracker.K, ref, x0, chiefs, dyn, params.dt)


def initial_guess(fmap: DiscreteMap, params: ScenarioParams, guess: str, controls0=None,
                  chiefs=None, batch_last: bool = True):
    """The starting control history (N, 3): `controls0` if given, else the LQR guess or zero
    (`chiefs`, `batch_last`: see `lqr_guess`)."""
    if controls0 is not None:
        return jnp.asarray(controls0, dtype=jnp.float64)
    if guess == "lqr":
        return lqr_guess(fmap, params, chiefs, batch_last)
    if guess == "zero":
        return jnp.zeros((params.n_steps, 3))
    raise ValueError(f"unknown guess {guess!r}: choose one of {', '.join(GUESSES)}")


def _matmul_elementwise(a, b):
    """(p, n) @ (n, m) as a broadcast product and sum: XLA fuses it into one elementwise loop,
    several times faster on CPU than a small `dot`, and it stays fused under `vmap`."""
    return (a[:, :, None] * b[None, :, :]).sum(axis=1)


def mpsp_sensitivities(fmap: DiscreteMap, dyn: DynamicsParams, dt, U, states, chiefs):
    """B_k = ∂Y_N/∂U_k (N, 6, 3) by the backward recursion of eq. b_coeff:
    W_N = ∂h/∂X_N, B_k = W_{k+1}∂F_k/∂U_k, W_k = W_{k+1}∂F_k/∂X_k, one reverse scan, with the
    per-step Jacobians of all steps at once (`DiscreteMap.jacobians`; time step `dt`, s)."""
    A, Bu = fmap.jacobians(chiefs, states, U, dyn, dt)
    W_N = jax.jacfwd(fmap.model.to_hill)(states[-1], dyn)

    def back(W, AB):
        A_k, Bu_k = AB
        return _matmul_elementwise(W, A_k), _matmul_elementwise(W, Bu_k)

    _, B = jax.lax.scan(back, W_N, (A, Bu), reverse=True)
    return B


class Run(eqx.Module):
    """What an MPSP/G-MPSP iteration leaves: the controls (N, 3), the model states under them
    (N+1, n, the model's own state), the `Status` code, the update count and the history."""

    controls: Array
    model_states: Array
    status: Array
    iterations: Array
    history: dict


def uses_batch_last(model: Model, batch_last: bool) -> bool:
    """The batch-last kernels (custom_vmap) serve the built-in models, which carry no arrays;
    a user model with parameters of its own takes the generic path (plain vmap), which also
    lets reverse mode see those parameters."""
    return batch_last and is_builtin(model)


def mpsp_run(params: ScenarioParams, model: Model, *, scheme: str = "rk4", guess: str = "lqr",
             controls0=None, options: IterationOptions = DEFAULT_OPTIONS,
             batch_last: bool = True, unrolled: bool = False) -> Run:
    """The MPSP iteration on `model` discretised by `scheme`, from the guess (`initial_guess`)
    to the stopping rules of `options`. `unrolled=True` runs the same driver as a fixed-length
    scan that reverse mode can differentiate (`iterate`), on the one-scenario code."""
    batch_last = uses_batch_last(model, batch_last) and not unrolled
    fmap = DiscreteMap(model, scheme)
    dyn = params.dynamics
    x0 = model.initial_state(initial_state(params), dyn)
    chiefs = fmap.chiefs(params.n_steps, dyn, params.dt)
    U0 = initial_guess(fmap, params, guess, controls0, chiefs, batch_last)

    # The iteration carries the states of its last evaluation, which the next update
    # linearises about (the Hill models' Euler kernel rolls out inside its update instead:
    # `states` is then `()`). Under vmap the whole iteration runs batch last
    # (`batched_iterations`).
    def single_update(U, states, x0, dY, chiefs, dyn, dt, r_k, limits):
        if isinstance(states, tuple):
            states = fmap.rollout(x0, U, dyn, dt, chiefs)
        B = mpsp_sensitivities(fmap, dyn, dt, U, states, chiefs)
        return closed_form_update(B, U, dY, r_k, limits)

    iterations = batched_iterations(fmap, single_update, options, batched=batch_last,
                                    unrolled=unrolled)
    result = iterations(U0, x0, chiefs, dyn, params.dt, params.dt * params.r_weight,
                        target_state(params), update_rule(params))
    states = result.model_states
    if isinstance(states, tuple):  # the fused Euler kernel carries none
        states = fmap.rollout(x0, result.controls, dyn, params.dt, chiefs)
    return Run(controls=result.controls, model_states=states, status=result.status,
               iterations=result.iterations, history=result.history)


@eqx.filter_jit
def solve_mpsp(params: ScenarioParams, *, model: str | Model = "truth", scheme: str = "rk4",
               guess: str = "lqr", controls0=None,
               options: IterationOptions = DEFAULT_OPTIONS, batch_last: bool = True,
               verify: bool = True) -> Solution:
    """MPSP solve of the scenario: minimum ½Σ U_kᵀR_kU_k (R_k = Δt·R) with the hard terminal
    constraint h(X_N) = X*(t_f), on `model` discretised by `scheme` ("euler" or "rk4").

    The reference the public `sff_jax.solve(params, MPSP(...))` runs (with its adjoint).
    `guess`: "lqr" (default) or "zero", or pass `controls0` (N, 3). The returned `Solution`
    has per-iteration `history`; its terminal error is re-simulated on the truth plant.
    Under `jax.vmap`, the whole iteration runs batch last on chunks of scenarios
    (`sff_jax._static_programming.batch_last.batched_iterations`; `batch_last=False`: plain
    vmap of the one-scenario code, same results to rounding).
    `verify=False` skips the truth-plant re-simulation (truth errors NaN; for timing).
    """
    model = get_model(model)
    run = mpsp_run(params, model, scheme=scheme, guess=guess, controls0=controls0,
                   options=options, batch_last=batch_last)
    hill = jax.vmap(model.to_hill, in_axes=(0, None))(run.model_states, params.dynamics)
    return score(f"mpsp-{scheme}", params, run.controls, hill, run.status, run.iterations,
                 history=run.history, verify=verify, plant=default_plant(model))
