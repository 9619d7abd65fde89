"""Plant simulation with diffrax: control histories (zero-order hold), feedback laws, free drift.

Every function takes a `Model`, its `DynamicsParams`, and the deputy's Hill state at t = 0, and
returns Hill states (whatever the model's own state is). They are compiled once per (model,
shapes, tolerances, law): numbers (Δt, states, controls, parameters) are always traced, so new
values never recompile. All may be `jax.vmap`-ped over parameters and initial states.
Time t is measured from the scenario start (chief at ν = ν₀).

diffrax is imported when a simulation is first built, not with the package: a process that
loads its solver programs whole (`sff_jax._runtime.program_store`) never needs it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Array, Control, Float, HillState, ScalarLike
from sff_jax._dynamics.model import Model, get_model
from sff_jax._scenario.params import DynamicsParams

if TYPE_CHECKING:
    import diffrax

DEFAULT_RTOL = 1e-13
DEFAULT_ATOL = 1e-13
FeedbackLaw = Callable[[ScalarLike, HillState], Control]
"""u(t, X): control acceleration (km/s², Hill frame) from time (s) and Hill state."""


class Integrator(eqx.Module):
    """Dopri8 settings shared by every simulation (static: a change recompiles): adaptive with
    `rtol`/`atol` by default, or `fixed_steps` equal steps per solve."""

    rtol: float = eqx.field(static=True, default=DEFAULT_RTOL)
    atol: float = eqx.field(static=True, default=DEFAULT_ATOL)
    max_steps: int = eqx.field(static=True, default=4096)
    """Step budget of one solve (per control interval for ZOH simulations)."""
    throw: bool = eqx.field(static=True, default=True)
    """Raise on failure; with False the status is returned (needed under `vmap`)."""
    adjoint: diffrax.AbstractAdjoint | None = eqx.field(static=True, default=None)
    """How derivatives pass through the solves: None, `diffrax.RecursiveCheckpointAdjoint()`,
    supports reverse mode; `diffrax.ForwardMode()` supports forward mode (`jax.jvp`,
    `jax.jacfwd`)."""
    fixed_steps: int = eqx.field(static=True, default=0)
    """0: adaptive. k > 0: exactly k equal Dopri8 steps per solve (no error control; for
    short intervals where one eighth-order step is already at rounding level)."""

    def solve_interval(self, field, x0, args, t0, t1):
        """One solve of dx/dt = field(t, x, args) from t0 to t1 (t1 < t0 integrates backwards).

        **Returns:** `(x(t1), success)`: the state pytree at t1 and a bool array.

        The solve runs in normalised time s = (t − t0)/(t1 − t0) ∈ [0, 1], dx/ds = (t1 − t0)·field,
        first trial step the whole interval (adaptive) or 1/`fixed_steps`. The adaptive steps are
        the same as in t (the error control sees the same states); what changes is that diffrax's
        check on the sign of the first step is decided at trace time, so the compiled program holds
        no host callback and JAX's persistent compilation cache can store it.
        """
        import diffrax

        h = t1 - t0

        def scaled(s, x, a):
            return jax.tree.map(lambda dx: h * dx, field(t0 + s * h, x, a))

        sol = self.solve(scaled, x0, args, 0.0, 1.0, diffrax.SaveAt(t1=True), dt0=1.0)
        return (jax.tree.map(lambda leaf: leaf[-1], sol.ys),
                sol.result == diffrax.RESULTS.successful)

    def solve(self, field, x0, args, t0, t1, saveat, dt0=None) -> diffrax.Solution:
        import diffrax

        if self.fixed_steps:
            controller = diffrax.ConstantStepSize()
            dt0, max_steps = (t1 - t0) / self.fixed_steps, self.fixed_steps
        else:
            controller = diffrax.PIDController(rtol=self.rtol, atol=self.atol)
            max_steps = self.max_steps
        return diffrax.diffeqsolve(
            diffrax.ODETerm(field), diffrax.Dopri8(), t0, t1, dt0=dt0, y0=x0, args=args,
            saveat=saveat, stepsize_controller=controller, max_steps=max_steps,
            throw=self.throw,
            adjoint=diffrax.RecursiveCheckpointAdjoint() if self.adjoint is None else self.adjoint)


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


def _controlled_field(model: Model):
    return lambda t, x, args: model.vector_field(t, x, args[1], args[0])


def _zoh_scan(model, params, x0, dt, n_steps, control_at, cstate0, integrator: Integrator):
    """Integrate interval by interval. `control_at(k, t_k, X_k, c) -> (U_k, c)` gives the
    control held on [t_k, t_k + Δt) and updates the controller state c."""
    field = _controlled_field(model)

    def step(carry, k):
        x, c, ok = carry
        t0 = k * dt
        u, c = control_at(k, t0, model.to_hill(x, params), c)
        x_next, success = integrator.solve_interval(field, x, (params, u), t0, t0 + dt)
        ok = ok & success
        return (x_next, c, ok), (x_next, u)

    ks = jnp.arange(n_steps)
    (_, c, ok), (xs, us) = jax.lax.scan(step, (x0, cstate0, jnp.array(True)), ks)
    model_states = jnp.concatenate([x0[None], xs])
    states = jax.vmap(model.to_hill, in_axes=(0, None))(model_states, params)
    ts = dt * jnp.arange(n_steps + 1, dtype=jnp.float64)
    traj = Trajectory(ts=ts, states=states, model_states=model_states, controls=us, success=ok)
    return traj, c


def simulate(model: Model, params: DynamicsParams, X0: HillState,
             controls: Float[Array, "N 3"], dt: ScalarLike, *, rtol: float = DEFAULT_RTOL,
             atol: float = DEFAULT_ATOL, max_steps: int = 4096, throw: bool = True,
             adjoint: diffrax.AbstractAdjoint | None = None,
             fixed_steps: int = 0) -> Trajectory:
    """Simulate `model` under a control history held constant on each [t_k, t_k + Δt).

    **Arguments:** `X0` the Hill state at t = 0 (6,); `controls` (N, 3) km/s² in the Hill frame;
    `dt` the step Δt (s); `rtol`, `atol`, `max_steps`, `throw`, `adjoint`, `fixed_steps`: see
    `Integrator` (`max_steps` and `fixed_steps` per interval).

    Each interval is its own adaptive solve, so the integrator never steps across a control
    discontinuity.
    """
    integrator = _integrator(rtol, atol, max_steps, throw, adjoint, fixed_steps)
    model = get_model(model)  # a user model's interface checked by shapes
    return _simulate(model, _f64_tree(params), _f64(X0), _f64(controls), _f64(dt), integrator)


@eqx.filter_jit
def _simulate(model, params, X0, controls, dt, integrator):
    x0 = model.initial_state(X0, params)
    return _zoh_scan(model, params, x0, dt, controls.shape[0],
                     lambda k, t, X, c: (controls[k], c), None, integrator)[0]


def simulate_feedback(model: Model, params: DynamicsParams, X0: HillState, law: FeedbackLaw,
                      dt: ScalarLike, n_steps: int, *, sampled: bool = True,
                      rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
                      max_steps: int = 4096, throw: bool = True,
                      adjoint: diffrax.AbstractAdjoint | None = None) -> Trajectory:
    """Simulate `model` in closed loop with the feedback law `law(t, X_hill) -> U`.

    `sampled=True` (digital control, as in the thesis): U_k = law(t_k, X_k) is held on
    [t_k, t_k + Δt). `sampled=False`: the law acts continuously inside the vector field, the
    states are saved on the grid and `max_steps` is the budget per Δt. `law` must be
    JAX-traceable and hashable (a module-level function or a `jax.tree_util.Partial`).
    `rtol`, `atol`, `throw`, `adjoint`: see `Integrator`.
    """
    integrator = _integrator(rtol, atol, max_steps if sampled else max_steps * n_steps, throw,
                             adjoint)
    model = get_model(model)  # a user model's interface checked by shapes
    return _simulate_feedback(model, _f64_tree(params), _f64(X0), law, _f64(dt), n_steps,
                              sampled, integrator)


@eqx.filter_jit
def _simulate_feedback(model, params, X0, law, dt, n_steps, sampled, integrator):
    x0 = model.initial_state(X0, params)
    if sampled:
        return _zoh_scan(model, params, x0, dt, n_steps, lambda k, t, X, c: (law(t, X), c),
                         None, integrator)[0]

    def field(t, x, args):
        return model.vector_field(t, x, law(t, model.to_hill(x, params)), params)

    import diffrax

    ts = dt * jnp.arange(n_steps + 1, dtype=jnp.float64)
    sol = integrator.solve(field, x0, None, ts[0], ts[-1], diffrax.SaveAt(ts=ts), dt0=dt)
    states = jax.vmap(model.to_hill, in_axes=(0, None))(sol.ys, params)
    controls = jax.vmap(law)(ts[:-1], states[:-1])
    return Trajectory(ts=ts, states=states, model_states=sol.ys, controls=controls,
                      success=sol.result == diffrax.RESULTS.successful)


def simulate_controller(model: Model, params: DynamicsParams, X0: HillState,
                        controller: Callable, state0, dt: ScalarLike, n_steps: int, *,
                        rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
                        max_steps: int = 4096, throw: bool = True,
                        adjoint: diffrax.AbstractAdjoint | None = None):
    """Simulate `model` under a sampled controller with internal state.

    `controller(t_k, X_k, c) -> (U_k, c)` is called once per step with the Hill state; U_k is
    held on [t_k, t_k + Δt); `c` is any pytree (initially `state0`) the controller carries, e.g.
    a plan or a worst-status record. `controller` must be hashable (an `equinox.Module`
    holding its arrays works and never recompiles for new numbers).

    **Returns:** `(Trajectory, final controller state)`. Options: see `Integrator`.
    """
    integrator = _integrator(rtol, atol, max_steps, throw, adjoint)
    model = get_model(model)  # a user model's interface checked by shapes
    return _simulate_controller(model, _f64_tree(params), _f64(X0), controller, state0,
                                _f64(dt), n_steps, integrator)


@eqx.filter_jit
def _simulate_controller(model, params, X0, controller, state0, dt, n_steps, integrator):
    x0 = model.initial_state(X0, params)
    return _zoh_scan(model, params, x0, dt, n_steps,
                     lambda k, t, X, c: controller(t, X, c), state0, integrator)


def propagate(model: Model, params: DynamicsParams, X0: HillState, ts: Float[Array, " K"], *,
              rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL, max_steps: int = 65536,
              throw: bool = True,
              adjoint: diffrax.AbstractAdjoint | None = None) -> Float[Array, "K 6"]:
    """Free drift (U = 0) from the Hill state `X0` at t = 0: Hill states at the times `ts` (s,
    increasing, ts[-1] > 0), one adaptive solve. Options: see `Integrator`."""
    integrator = _integrator(rtol, atol, max_steps, throw, adjoint)
    model = get_model(model)  # a user model's interface checked by shapes
    return _propagate(model, _f64_tree(params), _f64(X0), _f64(ts), integrator)


@eqx.filter_jit
def _propagate(model, params, X0, ts, integrator):
    import diffrax

    x0 = model.initial_state(X0, params)
    sol = integrator.solve(_controlled_field(model), x0, (params, jnp.zeros(3)), jnp.zeros(()),
                           ts[-1], diffrax.SaveAt(ts=ts))
    return jax.vmap(model.to_hill, in_axes=(0, None))(sol.ys, params)


MAX_DRIFT_ORBITS = 1e5
"""The longest free drift `sff-jax simulate` integrates, in chief orbits (~10^7 Dopri8 steps)."""


def drift_orbits(span_s: float, a_km: float, mu_km3_s2: float) -> float:
    """How many chief orbits (period 2π·sqrt(a³/μ)) a span of `span_s` seconds covers; inf when
    the period underflows to 0 s, 0 when it overflows."""
    try:
        period = 2.0 * math.pi * math.sqrt(a_km**3 / mu_km3_s2)
    except OverflowError:
        return 0.0
    return span_s / period if period > 0 else math.inf


def drift_step_budget(span_s: float, a_km: float, e: float, mu_km3_s2: float) -> int:
    """A step budget for one adaptive free-drift solve over `span_s` seconds about a chief of
    semi-major axis `a_km` and eccentricity `e`: 65536 steps per chief orbit (Dopri8 at
    rtol = atol = 1e-13 takes ~10² per orbit at moderate e; the budget is only a bound, the
    loop stops at t_f), at least 65536, more for e near 1 where perigee passes need small
    steps."""
    orbits = drift_orbits(span_s, a_km, mu_km3_s2)
    orbits = math.ceil(orbits) if math.isfinite(orbits) else 1
    per_orbit = 65536 * max(1, math.ceil(1.0 / max(1.0 - e, 1e-6) ** 1.5 / 8))
    return int(min(max(orbits, 1) * per_orbit, 2**31 - 1))


def _integrator(rtol, atol, max_steps, throw, adjoint, fixed_steps=0) -> Integrator:
    return Integrator(rtol=float(rtol), atol=float(atol), max_steps=int(max_steps),
                      throw=bool(throw), adjoint=adjoint, fixed_steps=int(fixed_steps))

