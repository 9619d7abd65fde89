"""A guided flight on the truth plant under errors: MPSP or G-MPSP re-planning from the
estimated state at guidance instants, or a feedback controller flown on the estimate
(docs/guidance.md).

One flight is one jitted function of the scenario, the errors and a PRNG key; a Monte Carlo
is its `vmap` over keys. There is no Python loop over instants or steps: the flight is a scan
over guidance intervals (a re-plan, under a `lax.cond` on the interval index, then a scan over
the interval's control steps on the plant), so one compiled program serves every run.
"""

import dataclasses
import functools
import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Array, Float
from sff_jax._common.status import Status
from sff_jax._dynamics.model import Model, default_plant, get_model
from sff_jax._dynamics.simulate import Integrator
from sff_jax._guidance.draws import (
    Draws,
    actuate,
    disturbance,
    draw,
    estimate,
    true_initial_state,
)
from sff_jax._guidance.names import DEFAULT_REPLAN_ITERATIONS
from sff_jax._guidance.replan import Planner, Start
from sff_jax._scenario.params import ErrorParams, ScenarioParams
from sff_jax._scenario.relative_orbit import initial_state, target_state
from sff_jax._scenario.scenario import Errors, Scenario
from sff_jax._scoring.solution import control_metrics

MIN_REPLAN_STEPS = 2
"""The fewest control steps a re-plan may have left: six terminal conditions need at least six
free control components (two steps of three)."""


class Guidance(eqx.Module):
    """How a guided flight re-plans (all static).

    At every `every_s` seconds (a whole number of control steps) after t = 0 the method
    re-plans the remaining horizon from the estimated state, warm-started from the previous
    plan, with at most `replan_iterations` updates (default 1: one Newton step of the
    remaining problem per instant, the real-time iteration); once fewer than `min_horizon_s` seconds
    remain (default `every_s`; never fewer than two control steps) it flies the last plan
    out. `open_loop=True`: no re-plans, the
    first plan flown under the same errors. The first plan is a full solve (the solver's own
    `max_iter`) from the estimated initial state. The feedback controllers ignore these.

    The schedule is in control steps: `dt_s`, when given, is the step it is computed with
    (needed when Δt is traced, as when differentiating with respect to t_f, which keeps N and
    moves Δt); otherwise the scenario's own Δt.
    """

    every_s: float = eqx.field(static=True, default=100.0)
    """Seconds between re-plans (> 0, a whole number of control steps)."""
    min_horizon_s: float | None = eqx.field(static=True, default=None)
    """No re-plan with fewer seconds than this left (the last plan is flown out); None:
    `every_s`."""
    replan_iterations: int = eqx.field(static=True, default=DEFAULT_REPLAN_ITERATIONS)
    """Update budget of each re-plan (1 to 1000; default 1, the real-time iteration)."""
    open_loop: bool = eqx.field(static=True, default=False)
    """Fly the first plan without re-planning (the open-loop baseline, under the same errors)."""
    dt_s: float | None = eqx.field(static=True, default=None)
    """The control step the schedule is computed with, s; None: the scenario's Δt (give it when Δt
    is traced)."""

    def __check_init__(self):
        for name in ("every_s", "min_horizon_s", "dt_s"):
            value = getattr(self, name)
            if value is None and name != "every_s":
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not (
                    math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r}: must be a finite number of seconds > 0")
        r = self.replan_iterations
        if isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= 1000:
            raise ValueError(f"replan_iterations = {r!r}: need an integer in [1, 1000]")
        if not isinstance(self.open_loop, bool):
            raise ValueError(f"open_loop = {self.open_loop!r}: must be True or False")

    def schedule(self, n_steps: int, dt_s: float) -> tuple[int, int]:
        """(M, J): control steps per guidance interval and the number of re-plans (at steps
        M, 2M, …, JM, each with at least `min_horizon_s` left). Raises `ValueError` when
        `every_s` is not a whole number of steps."""
        dt_s = self.dt_s if self.dt_s is not None else dt_s
        ratio = self.every_s / dt_s
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ValueError(f"every_s = {self.every_s}: must be a whole number of control "
                             f"steps (Δt = {dt_s} s)")
        every = int(round(ratio))
        horizon = self.every_s if self.min_horizon_s is None else self.min_horizon_s
        # at least two steps left: six terminal conditions need six free control components
        min_steps = max(horizon / dt_s, MIN_REPLAN_STEPS)
        replans = 0 if self.open_loop else sum(
            1 for j in range(1, -(-n_steps // every)) if n_steps - j * every >= min_steps - 1e-9)
        return every, replans


class Flight(eqx.Module):
    """One guided flight on the truth plant. Arrays; under `vmap` each gains a batch axis."""

    method: str = eqx.field(static=True)
    """The method flown: the solver's label ("mpsp-rk4", "gmpsp", "sdre", …); static."""
    controls: Float[Array, "N 3"]
    """Thrust acceleration delivered on [t_k, t_k + Δt) after actuation errors, km/s²."""
    commands: Float[Array, "N 3"]
    """What the guidance commanded, km/s²."""
    disturbance: Float[Array, "3"]
    """The constant unmodelled Hill-frame acceleration of the run, km/s²."""
    initial_state: Float[Array, "6"]
    """The true initial Hill state (the nominal plus its dispersion)."""
    states: Float[Array, "N+1 6"]
    """The true Hill states on the plant at t_k."""
    target: Float[Array, "6"]
    """X*(t_f), the Hill state to reach (km, km/s)."""
    terminal_error: Float[Array, "6"]
    """X(t_f) − X*(t_f) on the truth plant (km, km/s)."""
    delta_v: Array
    """∫|thrust| dt of the delivered thrust, km/s."""
    effort: Array
    """∫|thrust|² dt, km²/s³."""
    replans: Array
    """Re-plans flown (the first plan not counted)."""
    plan_status: Array
    """`Status` of the first plan (0 for a feedback controller)."""
    plan_iterations: Array
    """Updates the first plan took (0 for a feedback controller)."""
    replan_status: Array
    """The worst `Status` over the re-plans (0 without re-plans)."""
    replan_iterations: Array
    """The most updates any re-plan took."""
    updates: Array
    """Updates of every plan together (the first plan's and every re-plan's; 0 for a
    feedback controller): what the flight's guidance computed."""
    success: Array
    """Whether every plant integration step succeeded."""

    @property
    def miss_km(self) -> Array:
        """|position part of `terminal_error`|, km."""
        return jnp.linalg.norm(self.terminal_error[..., 0::2], axis=-1)

    @property
    def miss_v_km_s(self) -> Array:
        """|velocity part of `terminal_error`|, km/s."""
        return jnp.linalg.norm(self.terminal_error[..., 1::2], axis=-1)


PLANT_INTEGRATOR = Integrator(throw=False, adjoint=diffrax.ForwardMode())
"""The plant's integration in a flight: adaptive Dopri8 at rtol = atol = 1e-13 per control
step, as every truth re-simulation, in forward mode (a flight is differentiated by `jax.jvp`:
its re-plans are while loops)."""


def _plant_step(plant: Model, params: ScenarioParams, draws: Draws, errors: ErrorParams,
                a_dist):
    """`step(x, k, command) -> (x_next, thrust, success)`: the plant over [t_k, t_k + Δt)
    under the delivered thrust plus the unmodelled acceleration."""
    def field(t, x, args):
        return plant.vector_field(t, x, args[1], args[0])

    def step(x, k, command):
        thrust = actuate(command, k, draws, errors)
        t0 = k * params.dt
        x_next, ok = PLANT_INTEGRATOR.solve_interval(field, x, (params.plant, thrust + a_dist),
                                                     t0, t0 + params.dt)
        return x_next, thrust, ok

    return step


def _flight(method, params, a_dist, X0, states, commands, thrusts, ok,
            plan=(0, 0), replan=(0, 0), replans=0, updates=0) -> Flight:
    """The `Flight` of true Hill `states` (N+1, 6) under the delivered `thrusts` (N, 3)."""
    target = target_state(params)
    effort, delta_v = control_metrics(thrusts, params.dt)
    i32 = functools.partial(jnp.asarray, dtype=jnp.int32)
    return Flight(
        method=method, controls=thrusts, commands=commands, disturbance=a_dist,
        initial_state=X0, states=states, target=target, terminal_error=states[-1] - target,
        delta_v=delta_v, effort=effort, replans=i32(replans), plan_status=i32(plan[0]),
        plan_iterations=i32(plan[1]), replan_status=i32(replan[0]),
        replan_iterations=i32(replan[1]), updates=i32(updates), success=ok)


def fly_guided(params: ScenarioParams, solver, model: Model, errors: ErrorParams, key,
               every: int, replans: int, replan_iterations: int) -> Flight:
    """MPSP or G-MPSP flown closed loop (see `fly`); `every` steps per guidance interval,
    `replans` re-plans."""
    n, dyn = params.n_steps, params.dynamics
    plant = default_plant(model)
    draws = draw(key, n)
    X0 = true_initial_state(initial_state(params), draws, errors)
    a_dist = disturbance(draws, errors)
    planner = Planner.build(solver, model, params)
    first = planner.plan(planner.guess(),
                         Start(k=jnp.asarray(0), x=model.initial_state(
                             estimate(X0, 0, draws, errors), dyn)), solver.options)
    again = dataclasses.replace(solver.options, max_iter=replan_iterations)
    step = _plant_step(plant, params, draws, errors, a_dist)
    n_segments = -(-n // every)

    def segment(carry, j):
        k0 = j * every

        def replan(c):
            x, U, states, worst, most, total, ok = c
            est = estimate(plant.to_hill(x, params.plant), k0, draws, errors)
            run = planner.plan(U, Start(k=k0, x=model.with_hill(states[k0], est, dyn)), again)
            # a re-plan that diverged or failed is not flown: the previous plan goes on
            bad = (run.status == Status.DIVERGED) | (run.status == Status.FAILED)
            return (x, jnp.where(bad, U, run.controls),
                    jnp.where(bad, states, run.model_states), jnp.maximum(worst, run.status),
                    jnp.maximum(most, run.iterations), total + run.iterations, ok)

        carry = jax.lax.cond((j >= 1) & (j <= replans), replan, lambda c: c, carry)
        x, U, states, worst, most, total, ok = carry

        def fly_step(c, i):
            x, ok = c
            k = k0 + i
            live = k < n
            k_live = jnp.minimum(k, n - 1)
            x_next, thrust, success = step(x, k_live, U[k_live])
            x = jnp.where(live, x_next, x)
            return (x, ok & (success | ~live)), (plant.to_hill(x, params.plant), thrust,
                                                 U[k_live])

        (x, ok), record = jax.lax.scan(fly_step, (x, ok), jnp.arange(every))
        return (x, U, states, worst, most, total, ok), record

    x_plant = plant.initial_state(X0, params.plant)
    carry = (x_plant, first.controls, first.model_states, jnp.asarray(0, jnp.int32),
             jnp.asarray(0), jnp.asarray(first.iterations), jnp.asarray(True))
    carry, (hill, thrusts, commands) = jax.lax.scan(segment, carry, jnp.arange(n_segments))
    _, _, _, worst, most, total, ok = carry
    hill, thrusts, commands = (a.reshape((-1,) + a.shape[2:])[:n]
                               for a in (hill, thrusts, commands))
    states = jnp.concatenate([X0[None], hill])
    return _flight(solver.label, params, a_dist, X0, states, commands, thrusts,
                   ok, plan=(first.status, first.iterations), replan=(worst, most),
                   replans=replans, updates=total)


def fly_feedback(params: ScenarioParams, controller, state0, model: Model,
                 errors: ErrorParams, key, method: str) -> Flight:
    """A sampled feedback controller `controller(t_k, X̂_k, c) -> (U_k, c)` flown on the
    plant `model` (the real plant's chief) from the estimate X̂_k at every step."""
    n = params.n_steps
    draws = draw(key, n)
    X0 = true_initial_state(initial_state(params), draws, errors)
    a_dist = disturbance(draws, errors)
    step = _plant_step(model, params, draws, errors, a_dist)
    if params.limits is not None:
        limits = params.limits

        def command(t, X, c):
            u, c = controller(t, X, c)
            return limits.clip(u), c
    else:
        command = controller

    def fly_step(carry, k):
        x, c, ok = carry
        est = estimate(model.to_hill(x, params.plant), k, draws, errors)
        u, c = command(k * params.dt, est, c)
        x, thrust, success = step(x, k, u)
        return (x, c, ok & success), (model.to_hill(x, params.plant), thrust, u)

    x0 = model.initial_state(X0, params.plant)
    (_, _, ok), (hill, thrusts, commands) = jax.lax.scan(
        fly_step, (x0, state0, jnp.asarray(True)), jnp.arange(n))
    states = jnp.concatenate([X0[None], hill])
    return _flight(method, params, a_dist, X0, states, commands, thrusts, ok)


def fly_lqr_nn(params: ScenarioParams, solver, model: Model, errors: ErrorParams,
               key) -> Flight:
    """LQR + NN (thesis ch. 8) flown on the plant `model` from the estimate at every step:
    its networks see the estimated state and are told the command; the plant gets the
    delivered thrust plus the unmodelled acceleration."""
    from sff_jax._control.lqr_nn.controller import _closed_loop, default_settings

    n = params.n_steps
    draws = draw(key, n)
    X0 = true_initial_state(initial_state(params), draws, errors)
    a_dist = disturbance(draws, errors)
    settings = solver.settings
    if settings is None:
        settings = default_settings(params, posing=solver.posing)

    def act(k, u):
        u = u if params.limits is None else params.limits.clip(u)
        return u, actuate(u, k, draws, errors) + a_dist

    def sense(k):
        return estimate(jnp.zeros(6), k, draws, errors)

    run = _closed_loop(model, params, settings, PLANT_INTEGRATOR, X0=X0, sense=sense, act=act)
    thrusts = jax.vmap(lambda k, u: actuate(u, k, draws, errors))(jnp.arange(n), run.controls)
    return _flight("lqr-nn", params, a_dist, X0, run.states, run.controls,
                   thrusts, run.success)


def fly(params: ScenarioParams | Scenario, solver, *, key, errors=None,
        guidance: Guidance | None = None, model: str | Model | None = None) -> Flight:
    """Fly one transfer closed loop on the truth plant under errors (docs/guidance.md).

    **Arguments:**
    - `params`: a `ScenarioParams` or a `Scenario` (its `[errors]` are used when `errors` is
      None).
    - `solver`: `MPSP(...)` or `GMPSP(...)` (guidance: re-plans from the estimated state at
      the instants of `guidance`), or `LQR()`, `SDRE(...)`, `FiniteSDRE(...)`, `LQRNN(...)`
      (feedback on the estimate at every control step).
    - `key`: the run's PRNG key (`jax.random.PRNGKey`, or `run_key(seed, run)` as a Monte
      Carlo draws them); the same key gives every method the same draws.
    - `errors`: an `Errors`, an `ErrorParams` (arrays: vmap or differentiate), or None (the
      scenario's, else none).
    - `guidance`: a `Guidance` (default: re-plan every 100 s).
    - `model`: the model the method plans on (default the inertial truth); guided flights
      fly on the truth plant, feedback controllers on `model`.

    **Returns:** a `Flight`. Works under `jit`, `vmap` (over keys, errors, parameters) and
    `jax.jvp`/`jax.jacfwd`; reverse mode is not supported (the re-plans are while loops).
    """
    from sff_jax._solve.solvers import AbstractIterativeSolver, AbstractSolver

    if not isinstance(solver, AbstractSolver):
        raise TypeError(f"solver must be a solver object such as sff_jax.MPSP(), not "
                        f"{solver!r}")
    if isinstance(params, Scenario):
        if errors is None:
            errors = params.errors
        params = params.params()
    if errors is None:
        errors = Errors()
    if isinstance(errors, Errors):
        errors = errors.params()
    if not isinstance(errors, ErrorParams):
        raise TypeError(f"errors must be an Errors or ErrorParams, not {errors!r}")
    guidance = Guidance() if guidance is None else guidance
    if not isinstance(guidance, Guidance):
        raise TypeError(f"guidance must be a Guidance, not {guidance!r}")
    model = get_model("truth" if model is None else model)
    if isinstance(solver, AbstractIterativeSolver):
        dt_s = guidance.dt_s
        if dt_s is None:
            try:
                dt_s = float(params.dt)
            except jax.errors.ConcretizationTypeError:
                raise ValueError("the scenario's Δt is traced here: give the guidance "
                                 "schedule's step as Guidance(..., dt_s=...)") from None
        every, replans = guidance.schedule(params.n_steps, dt_s)
        return _fly_guided(params, solver, model, errors, key, every, replans,
                           guidance.replan_iterations)
    if solver.method == "lqr-nn":
        return _fly_lqr_nn(params, solver, model, errors, key)
    controller, state0 = solver.feedback(params)
    return _fly_feedback(params, controller, state0, model, errors, key, solver.method)


_fly_guided = eqx.filter_jit(fly_guided)
_fly_feedback = eqx.filter_jit(fly_feedback)
_fly_lqr_nn = eqx.filter_jit(fly_lqr_nn)
