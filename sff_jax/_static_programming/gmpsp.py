"""Generalized MPSP (thesis chapter 7): continuous-time sensitivities by a backward adjoint.

Per iteration: the plant model is integrated forward under the current zero-order-hold
controls; then, interval by interval from t_f back to 0, the adjoint Ẇ = −W ∂f/∂X (rows of W
by `jax.vjp`, never a dense Jacobian) is integrated from W(t_f) = ∂h/∂X together with
S(t) = ∫_t^{t_{k+1}} W ∂f/∂U ds, so that B_k = ∫_{t_k}^{t_{k+1}} W(t) ∂f/∂U dt is the
quadrature matched to the ZOH control on [t_k, t_{k+1}) (thesis eqs. for B_c and A_λ, b_λ in
the ZOH parameterisation). The state is integrated backward with the adjoint, re-anchored at
the stored forward state X_{k+1} on every interval. The closed-form update is MPSP's.

Integration: by default one step per control interval of an explicit tableau, forward Dopri8
(local error ~(ωΔt)⁹: at rounding level for Δt of seconds about an orbit of hours) and
adjoint Bosh3. The plant's accuracy fixes where the iteration converges (the terminal
constraint is met on the integrated plant); the sensitivities only set how exactly the
converged controls satisfy the optimality conditions U_k = R_k⁻¹B_kᵀν, and the third-order
adjoint's error on B_k is ~3e-11 relative at Δt = 1 s (its effort agrees with a Dopri8
adjoint's to ~1e-12; `adjoint="dopri8"` costs 4× more per iteration for that last digit),
with the stages unrolled (`sff_jax._dynamics.rk`) and the chief's anomaly at every stage time
evaluated
once per solve. `forward="adaptive"` / `adjoint="adaptive"` use diffrax's adaptive Dopri8 with
`rtol`/`atol` instead. Either way, the converged controls are re-simulated on the adaptive
truth plant, so any integration error shows in the reported terminal error.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._dynamics.discrete import (
    RK4_NODES,
    STAGE_LOOP_MODELS,
    DiscreteMap,
    chiefs_at_nodes,
    reset_rollout,
)
from sff_jax._dynamics.model import Model, default_plant, get_model
from sff_jax._dynamics.rk import TABLEAUX, rk_step, rk_step_looped, stage_nodes
from sff_jax._dynamics.simulate import Integrator, simulate
from sff_jax._scenario.params import ScenarioParams
from sff_jax._scenario.relative_orbit import initial_state, target_state
from sff_jax._scoring.solution import Solution, score
from sff_jax._static_programming import batch_last as _batch_last
from sff_jax._static_programming.fuel import update_rule
from sff_jax._static_programming.hill_kernel import hill_gmpsp_chunk_update
from sff_jax._static_programming.iteration import (
    IterationOptions,
    closed_form_update,
    iterate,
)
from sff_jax._static_programming.mpsp import DEFAULT_OPTIONS, Run, initial_guess, uses_batch_last

INTEGRATIONS = ("adaptive", *TABLEAUX)
FORWARD = "dopri8"
"""Default integration of the forward plant over each ZOH interval (one Dopri8 step)."""
ADJOINT = "bosh3"
"""Default integration of the backward adjoint over each interval (one Bosh3 step)."""


def _stage_chiefs(model: Model, params, n_steps: int, dt, method: str, backward: bool):
    """The model's chief quantities at every stage time of every interval, leaves (N, s):
    forward stages t_k + c_i Δt, or backward ones t_{k+1} − c_i Δt."""
    c = stage_nodes(method)
    return chiefs_at_nodes(model, params, n_steps, dt, 1.0 - c if backward else c)


def _solver_chiefs(model: Model, params, n_steps: int, dt, forward: str, adjoint: str):
    """The chief quantities G-MPSP needs, from one vectorised evaluation (`chiefs_at_nodes`
    over the union of the nodes, so shared times are evaluated once): those of the RK4 guess
    (a tuple as `DiscreteMap.chiefs` gives), the forward stages (`_stage_chiefs(…, False)`, or
    None for the adaptive forward) and the backward ones (or a placeholder for the adaptive
    adjoint)."""
    parts = [np.asarray(RK4_NODES)]
    if forward != "adaptive":
        parts.append(stage_nodes(forward))
    if adjoint != "adaptive":
        parts.append(1.0 - stage_nodes(adjoint))
    stacked = chiefs_at_nodes(model, params, n_steps, dt, np.concatenate(parts))
    bounds = np.cumsum([0] + [len(p) for p in parts])
    columns = [jax.tree.map(lambda leaf, lo=lo, hi=hi: leaf[:, lo:hi], stacked)
               for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    guess = tuple(jax.tree.map(lambda leaf, i=i: leaf[:, i], columns[0])
                  for i in range(len(RK4_NODES)))
    fwd = None if forward == "adaptive" else columns[1]
    adj = jnp.zeros(n_steps) if adjoint == "adaptive" else columns[-1]
    return guess, fwd, adj


def _stepper(model: Model):
    """The Runge–Kutta step for `model`'s fixed-step integrations: the stages as a loop for
    `STAGE_LOOP_MODELS` (the inertial truth), unrolled for the others (`rk_step`)."""
    return rk_step_looped if type(model) in STAGE_LOOP_MODELS else rk_step


def fixed_step_rollout(model: Model, params, x0, U, dt, method: str, chiefs, reset=None):
    """Model states X_0…X_N (N+1, n): one `method` step per ZOH interval. `reset = (k, x_k)`:
    the state set to x_k at step k (a re-plan, `reset_rollout`)."""
    rk = _stepper(model)

    def step(chief, x, u):
        return rk(lambda c, y: model.field(c, y, u, params), chief, x, dt, method)

    return reset_rollout(step, x0, chiefs, U, reset)


def fixed_step_rollout_last(model: Model, U, x0, chiefs, dyn, dt, method: str, reset=None):
    """`fixed_step_rollout` for G scenarios, batch last: `U` (N, m, G), `x0` (n, G),
    `chiefs` leaves (N, s, G), `dyn` leaves (G,), `dt` (G,) → states (N+1, n, G)."""
    return fixed_step_rollout(_batch_last.model_last(model), dyn, x0, U, dt, method, chiefs,
                              reset)


def _adjoint_rhs(model: Model, params, chief, y, u, field=None):
    """(Ẋ, Ẇ, Ṡ) = (f, −W∂f/∂X, −W∂f/∂U), the rows of W pulled back by one `jax.vjp`; time
    runs backward, so S accumulates ∫ W ∂f/∂U over the interval. `field`: the vector field
    (default `model.field`; the batch-last kernel passes `field_last`)."""
    x, W, _ = y
    field = model.field if field is None else field
    fx, pullback = jax.vjp(lambda xx, uu: field(chief, xx, uu, params), x, u)
    Wfx, Wfu = jax.vmap(pullback)(W)
    return fx, -Wfx, -Wfu


def gmpsp_sensitivities(model: Model, params: ScenarioParams, U, states, method: str,
                        chiefs=None, integrator: Integrator | None = None):
    """B_k (N, 6, 3) from the backward adjoint over each ZOH interval: one `method` step per
    interval using the backward stage `chiefs` (`_stage_chiefs`), or, with
    `method="adaptive"`, diffrax's adaptive Dopri8 with `integrator`'s tolerances."""
    return _sensitivities(model, params.dynamics, params.dt, U, states, method, chiefs,
                          integrator)


def _sensitivities(model: Model, dyn, dt, U, states, method: str, chiefs, integrator):
    W_N = jax.jacfwd(model.to_hill)(states[-1], dyn)
    ks = jnp.arange(U.shape[0], dtype=jnp.float64)

    def back(W, xs):
        k, u, x_next, chief = xs
        t1 = (k + 1) * dt
        y0 = (x_next, W, jnp.zeros((W.shape[0], u.shape[0])))
        if method == "adaptive":
            def field(t, y, u_):
                return _adjoint_rhs(model, dyn, model.chief(t, dyn), y, u_)

            (_, W_k, S), _ = integrator.solve_interval(field, y0, u, t1, t1 - dt)
        else:
            _, W_k, S = _stepper(model)(lambda c, y: _adjoint_rhs(model, dyn, c, y, u), chief,
                                        y0, -dt, method)
        return W_k, S

    _, B = jax.lax.scan(back, W_N, (ks, U, states[1:], chiefs), reverse=True)
    return B


def gmpsp_chunk_update(model: Model, method: str, U, states, dY, chiefs, dyn, dt, r_k,
                       limits=None):
    """One G-MPSP update for G scenarios with the batch as the last axis of every array (the
    layout of `sff_jax._static_programming.batch_last`): `U` (N, m, G), `states` (N+1, n, G), `dY`
    (p, G),
    `chiefs` leaves (N, s, G), `dyn` leaves (G,), `dt`, `r_k` (G,). The same backward adjoint
    as `gmpsp_sensitivities` (fixed-step `method`), its right-hand side vmapped over the last
    axis, so a step's arithmetic runs over all G scenarios at once instead of over the six
    entries of one state (`gmpsp_chunk_sensitivities`). `limits`: as `chunk_update`'s.
    **Returns:** U_new (N, m, G), cond₁(A_λ) (G,), infeasible (G,)."""
    B = gmpsp_chunk_sensitivities(model, method, U, states, chiefs, dyn, dt)
    return _batch_last.update_last(B, U, dY, r_k, limits)


def gmpsp_chunk_sensitivities(model: Model, method: str, U, states, chiefs, dyn, dt):
    """B_k (N, p, m, G) of G scenarios, batch last, by the backward adjoint of
    `gmpsp_sensitivities` (arguments as `gmpsp_chunk_update`'s)."""
    field = _batch_last.field_last(model)

    def rhs(c, y, u, d):
        return _adjoint_rhs(model, d, c, y, u, field)
    W_N = jax.vmap(jax.jacfwd(model.to_hill), in_axes=-1, out_axes=-1)(states[-1], dyn)

    def back(W, xs):
        u, x_next, chief = xs
        y0 = (x_next, W, jnp.zeros((W.shape[0],) + u.shape))
        _, W_k, S = rk_step(lambda c, y: rhs(c, y, u, dyn), chief, y0, -dt, method)
        return W_k, S

    _, B = jax.lax.scan(back, W_N, (U, states[1:], chiefs), reverse=True)  # (N, p, m, G)
    return B


def check_integrations(forward: str, backward: str,
                       names: tuple[str, str] = ("forward", "backward")) -> None:
    """Refuse an integration name that is not one of `INTEGRATIONS` (`names`: how the caller
    calls the two arguments)."""
    for name, value in zip(names, (forward, backward), strict=True):
        if value not in INTEGRATIONS:
            raise ValueError(f"unknown {name} integration {value!r}: choose one of "
                             f"{', '.join(INTEGRATIONS)}")


def gmpsp_run(params: ScenarioParams, model: Model, *, guess: str = "lqr", controls0=None,
              options: IterationOptions = DEFAULT_OPTIONS, forward: str = FORWARD,
              backward: str = ADJOINT, rtol: float = 1e-12, atol: float = 1e-12,
              batch_last: bool = True, unrolled: bool = False) -> Run:
    """The G-MPSP iteration (see `solve_gmpsp`); `unrolled=True`: the fixed-length,
    differentiable form of the same driver (`iterate`), on the one-scenario code."""
    check_integrations(forward, backward)
    batch_last = uses_batch_last(model, batch_last) and not unrolled
    m = model
    dyn, dt, n = params.dynamics, params.dt, params.n_steps
    guess_chiefs, fwd_chiefs, adj_chiefs = _solver_chiefs(m, dyn, n, dt, forward, backward)
    U0 = initial_guess(DiscreteMap(m, "rk4"), params, guess, controls0, guess_chiefs,
                       batch_last)
    x0_hill = initial_state(params)
    x0 = m.initial_state(x0_hill, dyn)
    integrator = Integrator(rtol=rtol, atol=atol, throw=False)
    r_k = dt * params.r_weight
    chunk_kernel = hill_gmpsp_chunk_update if m.second_order else gmpsp_chunk_update

    def single_rollout(U, x0, chiefs, dyn, dt):
        return fixed_step_rollout(m, dyn, x0, U, dt, forward, chiefs)

    def chunk_rollout(U, x0, chiefs, dyn, dt):
        return fixed_step_rollout_last(m, U, x0, chiefs, dyn, dt, forward)

    def single_update(U, states, dY, adj_chiefs, dyn, dt, r_k, limits):
        B = _sensitivities(m, dyn, dt, U, states, backward, adj_chiefs, integrator)
        return closed_form_update(B, U, dY, r_k, limits)

    if forward != "adaptive" and backward != "adaptive":
        # Under vmap the whole iteration runs batch last, chunk by chunk (the fixed-step
        # forward rollout and the adjoint kernel called directly, with the acceleration-rows
        # structure for the second-order Hill models): `iterations_batch_last`.
        def evaluate_with(rollout, to_hill):
            def evaluate(U, x0, chiefs, dyn, dt):
                states = rollout(U, x0, chiefs[0], dyn, dt)
                return states, to_hill(states[-1], dyn)

            return evaluate

        def single(U, states, x0, dY, chiefs, dyn, dt, r_k, limits):
            return single_update(U, states, dY, chiefs[1], dyn, dt, r_k, limits)

        def chunk(U, states, x0, dY, chiefs, dyn, dt, r_k, limits):
            return chunk_kernel(m, backward, U, states, dY, chiefs[1], dyn, dt, r_k, limits)

        iterations = _batch_last.iterations_batch_last(
            evaluate_with(single_rollout, m.to_hill), single,
            evaluate_with(chunk_rollout, jax.vmap(m.to_hill, in_axes=-1, out_axes=-1)), chunk,
            options, batched=batch_last, unrolled=unrolled)
        result = iterations(U0, x0, (fwd_chiefs, adj_chiefs), dyn, dt, r_k,
                            target_state(params), update_rule(params))
        return Run(controls=result.controls, model_states=result.model_states,
                   status=result.status, iterations=result.iterations, history=result.history)

    # An adaptive forward or adjoint: the one-scenario loop (plain vmap), with a fixed-step
    # rollout or adjoint still batch last under vmap around each call.
    rollout = (_batch_last.batch_last(single_rollout, chunk_rollout) if batch_last
               else single_rollout)

    def evaluate(U):
        if forward == "adaptive":
            states = simulate(m, dyn, x0_hill, U, dt, rtol=rtol, atol=atol,
                              throw=False).model_states
        else:
            states = rollout(U, x0, fwd_chiefs, dyn, dt)
        return states, m.to_hill(states[-1], dyn)

    batched = (single_update if backward == "adaptive" or not batch_last
               else _batch_last.batch_last(
                   single_update, lambda *a: chunk_kernel(m, backward, *a)))

    def update(U, states, dY):
        return batched(U, states, dY, adj_chiefs, dyn, dt, r_k, update_rule(params))

    result = iterate(U0, evaluate, update, target_state(params), dt, options,
                     unrolled=unrolled)
    return Run(controls=result.controls, model_states=result.model_states,
               status=result.status, iterations=result.iterations, history=result.history)


@eqx.filter_jit
def solve_gmpsp(params: ScenarioParams, *, model: str | Model = "truth", guess: str = "lqr",
                controls0=None, options: IterationOptions = DEFAULT_OPTIONS,
                forward: str = FORWARD, adjoint: str = ADJOINT,
                rtol: float = 1e-12, atol: float = 1e-12, batch_last: bool = True,
                verify: bool = True) -> Solution:
    """G-MPSP solve: same problem and stopping rules as `solve_mpsp`, with the plant's
    continuous dynamics integrated over each control interval instead of a discrete map (the
    reference the public `sff_jax.solve(params, GMPSP(...))` runs).

    `forward` / `adjoint`: the tableau taking one step per control interval ("dopri8",
    "dopri5", "tsit5", "bosh3"), or "adaptive" (diffrax adaptive Dopri8 with `rtol`/`atol`).
    Under `jax.vmap`, with a fixed-step forward and adjoint, the whole iteration runs batch
    last on chunks of scenarios (`sff_jax._static_programming.batch_last.iterations_batch_last`
    with `fixed_step_rollout_last` and `gmpsp_chunk_update` or, for the second-order Hill
    models, `hill_gmpsp_chunk_update`; `batch_last=False`: plain vmap of the one-scenario code,
    same results to rounding).
    `verify=False` skips the truth-plant re-simulation (truth errors NaN; for timing).
    """
    check_integrations(forward, adjoint, names=("forward", "adjoint"))
    m = get_model(model)
    run = gmpsp_run(params, m, guess=guess, controls0=controls0, options=options,
                    forward=forward, backward=adjoint, rtol=rtol, atol=atol,
                    batch_last=batch_last)
    hill = jax.vmap(m.to_hill, in_axes=(0, None))(run.model_states, params.dynamics)
    return score("gmpsp", params, run.controls, hill, run.status, run.iterations,
                 history=run.history, verify=verify, plant=default_plant(m))
