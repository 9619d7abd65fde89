"""Plant simulation with diffrax: control histories (zero-order hold), feedback laws, free drift.

Every function takes a `Model`, its `DynamicsParams`, and the deputy's Hill state at t = 0, and
returns Hill states (whatever the model's own state is). They are compiled once per (model,
shapes, tolerances, law): numbers (Δt, states, controls, parameters) are always traced, so new
values never recompile. All may be `jax.vmap`-ped over parameters and initial states.
Time t is measured from the scenario start (chief at ν = ν₀).
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from ._custom_types import Array, Control, Float, HillState, ScalarLike
from ._models import Model
from ._params import DynamicsParams

DEFAULT_RTOL = 1e-13
DEFAULT_ATOL = 1e-13
FeedbackLaw = Callable[[ScalarLike, HillState], Control]
"""u(t, X): control acceleration (km/s², Hill frame) from time (s) and Hill state."""


class Trajectory(eqx.Module):
    """A simulated trajectory on the grid t_k = k·Δt, k = 0…N."""

    ts: Float[Array, " N+1"]
    """Grid times, s."""
    states: Float[Array, "N+1 6"]
    """Hill states at the grid times, thesis order, km and km/s."""
    model_states: Float[Array, "N+1 n"]
    """The model's own states (equal to `states` for Hill-frame models)."""
    controls: Float[Array, "N 3"]
    """Control applied on [t_k, t_k+1) (km/s²); for a continuous feedback law, its value at t_k."""
    success: Array
    """True when every integration step succeeded (false only with `throw=False`)."""


def _f64(value) -> Array:
    # Numbers become traced float64 arrays, so a new value never triggers a recompile.
    return jnp.asarray(value, dtype=jnp.float64)


def _f64_tree(tree):
    return jax.tree.map(_f64, tree)


def _term(model: Model) -> diffrax.ODETerm:
    return diffrax.ODETerm(lambda t, x, args: model.vector_field(t, x, args[1], args[0]))


def _solve(model: Model, params: DynamicsParams, x0: Array, u: Control, t0, t1, saveat,
           rtol: float, atol: float, max_steps: int, throw: bool,
           dt0=None) -> diffrax.Solution:
    return diffrax.diffeqsolve(
        _term(model), diffrax.Dopri8(), t0, t1, dt0=dt0, y0=x0, args=(params, u),
        saveat=saveat, stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
        max_steps=max_steps, throw=throw)


def _zoh_scan(model, params, x0, dt, n_steps, control_at, rtol, atol, max_steps, throw):
    """Integrate interval by interval; `control_at(k, t_k, X_k)` gives the held control."""

    def step(carry, k):
        x, ok = carry
        t0 = k * dt
        u = control_at(k, t0, model.to_hill(x, params))
        sol = _solve(model, params, x, u, t0, t0 + dt, diffrax.SaveAt(t1=True), rtol, atol,
                     max_steps, throw, dt0=dt)
        x_next = sol.ys[-1]
        return (x_next, ok & (sol.result == diffrax.RESULTS.successful)), (x_next, u)

    ks = jnp.arange(n_steps)
    (_, ok), (xs, us) = jax.lax.scan(step, (x0, jnp.array(True)), ks)
    model_states = jnp.concatenate([x0[None], xs])
    states = jax.vmap(model.to_hill, in_axes=(0, None))(model_states, params)
    ts = dt * jnp.arange(n_steps + 1, dtype=jnp.float64)
    return Trajectory(ts=ts, states=states, model_states=model_states, controls=us, success=ok)


def simulate(model: Model, params: DynamicsParams, X0: HillState,
             controls: Float[Array, "N 3"], dt: ScalarLike, *, rtol: float = DEFAULT_RTOL,
             atol: float = DEFAULT_ATOL, max_steps: int = 4096, throw: bool = True) -> Trajectory:
    """Simulate `model` under a control history held constant on each [t_k, t_k + Δt).

    **Arguments:** `X0` the Hill state at t = 0 (6,); `controls` (N, 3) km/s² in the Hill frame;
    `dt` the step Δt (s); `rtol`, `atol` the adaptive Dopri8 tolerances; `max_steps` per
    interval; `throw=False` reports failures in `Trajectory.success` instead of raising.

    Each interval is its own adaptive solve, so the integrator never steps across a control
    discontinuity.
    """
    return _simulate(model, _f64_tree(params), _f64(X0), _f64(controls), _f64(dt), rtol, atol,
                     max_steps, throw)


@eqx.filter_jit
def _simulate(model, params, X0, controls, dt, rtol, atol, max_steps, throw):
    x0 = model.initial_state(X0, params)
    return _zoh_scan(model, params, x0, dt, controls.shape[0], lambda k, t, X: controls[k],
                     rtol, atol, max_steps, throw)


def simulate_feedback(model: Model, params: DynamicsParams, X0: HillState, law: FeedbackLaw,
                      dt: ScalarLike, n_steps: int, *, sampled: bool = True,
                      rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
                      max_steps: int = 4096, throw: bool = True) -> Trajectory:
    """Simulate `model` in closed loop with the feedback law `law(t, X_hill) -> U`.

    `sampled=True` (digital control, as in the thesis): U_k = law(t_k, X_k) is held on
    [t_k, t_k + Δt). `sampled=False`: the law acts continuously inside the vector field and the
    states are saved on the grid. `law` must be a JAX-traceable function (hashable when passed
    to this jitted function, e.g. a module-level function or a `jax.tree_util.Partial`).
    """
    return _simulate_feedback(model, _f64_tree(params), _f64(X0), law, _f64(dt), n_steps,
                              sampled, rtol, atol, max_steps, throw)


@eqx.filter_jit
def _simulate_feedback(model, params, X0, law, dt, n_steps, sampled, rtol, atol, max_steps,
                       throw):
    x0 = model.initial_state(X0, params)
    if sampled:
        return _zoh_scan(model, params, x0, dt, n_steps, lambda k, t, X: law(t, X), rtol, atol,
                         max_steps, throw)

    def field(t, x, args):
        return model.vector_field(t, x, law(t, model.to_hill(x, params)), params)

    ts = dt * jnp.arange(n_steps + 1, dtype=jnp.float64)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field), diffrax.Dopri8(), ts[0], ts[-1], dt0=dt, y0=x0,
        saveat=diffrax.SaveAt(ts=ts), stepsize_controller=diffrax.PIDController(rtol=rtol,
                                                                                 atol=atol),
        max_steps=max_steps * n_steps, throw=throw)
    states = jax.vmap(model.to_hill, in_axes=(0, None))(sol.ys, params)
    controls = jax.vmap(law)(ts[:-1], states[:-1])
    return Trajectory(ts=ts, states=states, model_states=sol.ys, controls=controls,
                      success=sol.result == diffrax.RESULTS.successful)


def propagate(model: Model, params: DynamicsParams, X0: HillState, ts: Float[Array, " K"], *,
              rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL, max_steps: int = 65536,
              throw: bool = True) -> Float[Array, "K 6"]:
    """Free drift (U = 0) from the Hill state `X0` at t = 0: Hill states at the times `ts` (s,
    increasing, ts[-1] > 0), one adaptive solve."""
    return _propagate(model, _f64_tree(params), _f64(X0), _f64(ts), rtol, atol, max_steps, throw)


@eqx.filter_jit
def _propagate(model, params, X0, ts, rtol, atol, max_steps, throw):
    x0 = model.initial_state(X0, params)
    sol = _solve(model, params, x0, jnp.zeros(3), jnp.zeros(()), ts[-1],
                 diffrax.SaveAt(ts=ts), rtol, atol, max_steps, throw)
    return jax.vmap(model.to_hill, in_axes=(0, None))(sol.ys, params)
