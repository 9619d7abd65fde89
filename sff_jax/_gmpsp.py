"""Generalized MPSP (thesis chapter 7): continuous-time sensitivities by a backward adjoint.

Per iteration: the plant model is integrated forward with diffrax under the current
zero-order-hold controls; then, interval by interval from t_f back to 0, the adjoint
Ẇ = −W ∂f/∂X (rows of W by `jax.vjp`, never a dense Jacobian) is integrated from
W(t_f) = ∂h/∂X together with S(t) = ∫_t^{t_{k+1}} W ∂f/∂U ds, so that
B_k = ∫_{t_k}^{t_{k+1}} W(t) ∂f/∂U dt is the quadrature matched to the ZOH control on
[t_k, t_{k+1}) (thesis eqs. for B_c and A_λ, b_λ in the ZOH parameterisation). The state is
integrated backward with the adjoint, re-anchored at the stored forward state X_{k+1} on every
interval; by default each interval is one eighth-order Dopri8 step (local error ~(ωΔt)⁹), or
adaptive with `adaptive_adjoint=True`. The closed-form update is MPSP's.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from ._discrete import DiscreteMap
from ._models import MODELS, Model
from ._mpsp import DEFAULT_OPTIONS, initial_guess
from ._params import ScenarioParams
from ._relative_orbit import initial_state, target_state
from ._simulate import Integrator, simulate
from ._solution import Solution, score
from ._static_programming import IterationOptions, iterate


def _adjoint_field(model: Model, params):
    def field(t, y, u):
        x, W, _ = y
        fx, pullback = jax.vjp(lambda xx, uu: model.vector_field(t, xx, uu, params), x, u)
        Wfx, Wfu = jax.vmap(pullback)(W)
        return fx, -Wfx, -Wfu

    return field


def gmpsp_sensitivities(model: Model, params: ScenarioParams, U, states,
                        integrator: Integrator | None):
    """B_k (N, 6, 3) from the backward adjoint over each ZOH interval: adaptive with
    `integrator`, or (None) one eighth-order Dopri8 step per interval."""
    dyn, dt = params.dynamics, params.dt
    field = _adjoint_field(model, dyn)
    W_N = jax.jacfwd(model.to_hill)(states[-1], dyn)

    def back(W, k_u_x):
        k, u, x_next = k_u_x
        t1 = (k + 1) * dt
        y0 = (x_next, W, jnp.zeros((W.shape[0], u.shape[0])))
        if integrator is None:  # one Dopri8 step per interval: local error ~(ωΔt)⁹, no loop
            sol = diffrax.diffeqsolve(diffrax.ODETerm(field), diffrax.Dopri8(), t1, t1 - dt,
                                      dt0=-dt, y0=y0, args=u, saveat=diffrax.SaveAt(t1=True),
                                      stepsize_controller=diffrax.ConstantStepSize(),
                                      max_steps=1)
        else:
            sol = integrator.solve(field, y0, u, t1, t1 - dt, diffrax.SaveAt(t1=True), dt0=-dt)
        _, W_k, S = jax.tree.map(lambda leaf: leaf[-1], sol.ys)
        return W_k, S

    ks = jnp.arange(U.shape[0], dtype=jnp.float64)
    _, B = jax.lax.scan(back, W_N, (ks, U, states[1:]), reverse=True)
    return B


@eqx.filter_jit
def solve_gmpsp(params: ScenarioParams, *, model: str = "truth", guess: str = "lqr",
                controls0=None, options: IterationOptions = DEFAULT_OPTIONS,
                rtol: float = 1e-12, atol: float = 1e-12,
                adaptive_adjoint: bool = False) -> Solution:
    """G-MPSP solve: same problem and stopping rules as `solve_mpsp`, with the plant integrated
    by diffrax (adaptive Dopri8, `rtol`/`atol`) instead of a fixed discrete map. The adjoint
    takes one Dopri8 step per control interval (`adaptive_adjoint=True`: adaptive, same
    tolerances); the sensitivities only steer the iteration, the plant stays adaptive."""
    m = MODELS[model]
    dyn = params.dynamics
    integrator = Integrator(rtol=rtol, atol=atol) if adaptive_adjoint else None
    U0 = initial_guess(DiscreteMap(m, "rk4"), params, guess, controls0)
    x0_hill = initial_state(params)

    def evaluate(U):
        traj = simulate(m, dyn, x0_hill, U, params.dt, rtol=rtol, atol=atol, throw=False)
        return traj.model_states, traj.states[-1]

    result = iterate(U0, evaluate,
                     lambda U, states: gmpsp_sensitivities(m, params, U, states, integrator),
                     target_state(params), params.dt * params.r_weight, params.dt, options)
    hill = jax.vmap(m.to_hill, in_axes=(0, None))(result.model_states, dyn)
    return score("gmpsp", params, result.controls, hill, result.status, result.iterations,
                 history=result.history)
