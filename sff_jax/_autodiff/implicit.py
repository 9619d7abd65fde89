"""Differentiable MPSP / G-MPSP solves: `jax.grad` of what a solve returns.

Two ways to differentiate the converged controls U*(p) with respect to the numbers p of the
problem: every leaf of the `ScenarioParams` and every array parameter of the model (a
user-written `Model`'s drag coefficient). `sff_jax.solve` picks one by its `adjoint=`:

* **implicit** (`ImplicitAdjoint`, the default): at convergence U* is a KKT point of the
  discrete problem the method solves, min ½ r_k Σ_k |U_k|² subject to Y_N(U, p) = X*(t_f; p),
  with r_k = Δt·r (thesis eq. MPSP_CNTRL is the Newton step on these conditions). With
  the Lagrangian L = ½ r_k Σ|U_k|² + νᵀ(Y_N − X*), the conditions
  F(U, ν, p) = (r_k U + Jᵀν, Y_N − X*) = 0, J = ∂Y_N/∂U, define U*(p) and ν*(p);
  their derivative is one linear solve with the KKT
  matrix [[H, Jᵀ], [J, 0]], H = r_k I + ∇²_UU(νᵀY_N). The solve is matrix-free: J by p = 6
  reverse passes, H·v by forward-over-reverse products, and a projected conjugate-gradient
  iteration on the null space of J preconditioned by r_k I (H − r_k I is the dynamics'
  curvature, small against r_k, so a few products suffice). Nothing is backpropagated
  through the iterations, so the cost does not grow with their number.
* **unrolled** (`UnrolledAdjoint(iterations=K)`): plain reverse mode through the solver's own
  iteration driver run as a fixed-length scan of K steps (`iterate(unrolled=True)`: the same
  stopping rules and statuses, each scenario frozen once done) and through the LQR guess. Right
  for a solve stopped early on purpose (a budget of K updates is then the function being
  differentiated); at convergence it agrees with the implicit derivative (tested), at K times
  the cost and memory.

G-MPSP's iteration uses adjoint sensitivities (≈ J to ~1e-11); its implicit derivative uses the
exact J of its own forward map (one fixed Dopri8 step per control interval), so both methods are
differentiated as the discrete problems they converge on. A non-converged solve has no optimum
to differentiate: its gradient is NaN (and `throw=True` raises instead). So is, for now, the
implicit gradient of a solve whose control limit (`[limits]`) is active at the optimum; the
unrolled adjoint refuses a scenario with limits (the bounded update's Newton loop is a
`while_loop`, which reverse mode cannot differentiate).
"""

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common import small_linalg as small_linalg
from sff_jax._common.status import Status
from sff_jax._scenario.relative_orbit import target_state


class AbstractAdjoint(eqx.Module):
    """How `sff_jax.solve` differentiates an iterative solve (MPSP, G-MPSP)."""


class ImplicitAdjoint(AbstractAdjoint):
    """Implicit differentiation of the KKT conditions at the converged controls (module doc):
    the cost of a few solve-sized passes, independent of the iteration count. NaN gradients
    unless the solve converged. `cg_tol`, `cg_max_iter`: the projected conjugate-gradient
    solve of the KKT system (relative residual, iteration cap)."""

    cg_tol: float = eqx.field(static=True, default=1e-11)
    cg_max_iter: int = eqx.field(static=True, default=60)


class UnrolledAdjoint(AbstractAdjoint):
    """Reverse mode through the iteration itself, run as a scan of `iterations` steps (default
    the solver's `max_iter`) with the solve's stopping rules (module doc)."""

    iterations: int | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if self.iterations is not None and self.iterations < 1:
            raise ValueError(f"UnrolledAdjoint(iterations={self.iterations}): need >= 1")


def terminal_output(solver, params, model, U, chiefs=None):
    """Y_N(U, p): the Hill state at t_f on the map the solver converges on (6,)."""
    states = solver.forward_states(params, model, U, chiefs)
    return model.to_hill(states[-1], params.dynamics)


def _multipliers(solver, params, model, U, chiefs):
    """J (p, N·m) and the least-squares ν of r_k U + Jᵀν = 0 (exact at a KKT point)."""
    J = solver.jacobian(params, model, U, chiefs)
    r_k = params.dt * params.r_weight
    nu = -small_linalg.solve(J @ J.T, J @ (r_k * U.reshape(-1)))
    return J, nu


def _kkt_adjoint(solver, params, model, U, J, nu, U_bar, chiefs, tol, max_iter):
    """(a, b) with H a + Jᵀb = Ū, J a = 0: projected preconditioned CG (see module doc)."""
    r_k = params.dt * params.r_weight
    JJt = J @ J.T
    shape = U.shape

    def project(v):
        return v - J.T @ small_linalg.solve(JJt, J @ v)

    def grad_nu_y(u):  # Jᵀν as a flat vector, the curvature part of ∇_U L
        _, pullback = jax.vjp(lambda uu: terminal_output(solver, params, model, uu, chiefs), u)
        return pullback(nu)[0].reshape(-1)

    def hvp(v):
        return r_k * v + jax.jvp(grad_nu_y, (U,), (v.reshape(shape),))[1]

    g = project(U_bar.reshape(-1))
    g_norm = jnp.linalg.norm(g)

    def cond(state):
        r, k = state[2], state[5]
        return (jnp.linalg.norm(r) > tol * g_norm) & (k < max_iter)

    def body(state):
        a, Ha, r, d, rz, k = state
        Hd = hvp(d)
        alpha = rz / jnp.dot(d, Hd)
        a, Ha = a + alpha * d, Ha + alpha * Hd
        r = project(r - alpha * Hd)
        rz_new = jnp.dot(r, r) / r_k
        d = r / r_k + (rz_new / rz) * d
        return a, Ha, r, d, rz_new, k + 1

    zero = jnp.zeros_like(g)
    init = (zero, zero, g, g / r_k, jnp.dot(g, g) / r_k, jnp.array(0))
    a, Ha, _, _, _, _ = jax.lax.while_loop(cond, body, init)
    b = small_linalg.solve(JJt, J @ (U_bar.reshape(-1) - Ha))
    return a.reshape(shape), b


def _bound_active(params, U):
    """Whether a control limit is active anywhere in U (N, 3): the KKT conditions above are
    then not the ones that hold (the active set's are not implemented yet), so the implicit
    gradient is NaN rather than wrong."""
    if params.limits is None:
        return jnp.asarray(False)
    size = jnp.abs(U) if params.limits.norm == "box" else jnp.linalg.norm(U, axis=-1)
    return jnp.any(size >= params.limits.u_max * (1 - 1e-9))


def _run(solver, guess, model, params, controls0):
    run = solver.run(params, model, guess=guess, controls0=controls0)
    return run.controls, run.model_states, run.status, run.iterations, run.history


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1, 2))
def implicit_run(solver, guess: str, adjoint: ImplicitAdjoint, model, params, controls0):
    """(U* (N, 3), model states (N+1, n), status, iterations, history) of the solver's
    iteration, differentiable in `model` and `params` by implicit differentiation of the KKT
    conditions (module doc); the controls and the states carry gradients, the guess
    `controls0` none. NaN gradient unless converged."""
    return _run(solver, guess, model, params, controls0)


def _implicit_fwd(solver, guess, adjoint, model, params, controls0):
    out = _run(solver, guess, model, params, controls0)
    return out, (model, params, out[0], out[2], controls0)


def _implicit_bwd(solver, guess, adjoint, residuals, cotangents):
    model, params, U, status, controls0 = residuals
    U_bar, states_bar = cotangents[0], cotangents[1]
    # The states are the solver's forward map under U: pull their cotangent back first.
    _, pull_states = jax.vjp(lambda u, m, p: solver.forward_states(p, m, u), U, model, params)
    U_bar_states, model_bar_states, params_bar_states = pull_states(states_bar)
    U_bar = U_bar + U_bar_states
    chiefs = solver.map_chiefs(params, model)
    J, nu = _multipliers(solver, params, model, U, chiefs)
    a, b = _kkt_adjoint(solver, params, model, U, J, nu, U_bar, chiefs, adjoint.cg_tol,
                        adjoint.cg_max_iter)

    def weighted_conditions(m, p):
        """aᵀ(r_k U + Jᵀν) + bᵀ(Y_N − X*) at fixed U, ν, as a function of (model, p)."""
        r_k = p.dt * p.r_weight
        Y, Ja = jax.jvp(lambda u: terminal_output(solver, p, m, u), (U,), (a,))
        return r_k * jnp.vdot(a, U) + jnp.dot(nu, Ja) + jnp.dot(b, Y - target_state(p))

    model_bar, params_bar = jax.grad(weighted_conditions, argnums=(0, 1))(model, params)
    scale = jnp.where((status == Status.CONVERGED) & ~_bound_active(params, U), -1.0, jnp.nan)
    model_bar = jax.tree.map(lambda k, s: scale * k + s, model_bar, model_bar_states)
    params_bar = jax.tree.map(lambda k, s: scale * k + s, params_bar, params_bar_states)
    return model_bar, params_bar, jax.tree.map(jnp.zeros_like, controls0)


implicit_run.defvjp(_implicit_fwd, _implicit_bwd)


def unrolled_run(solver, guess: str, adjoint: UnrolledAdjoint, model, params, controls0):
    """The same outputs as `implicit_run`, differentiable by plain reverse mode through the
    solver's iteration driver run as a fixed-length scan (module doc)."""
    if adjoint.iterations is not None:
        solver = dataclasses.replace(solver, max_iter=int(adjoint.iterations))
    if params.limits is not None:
        raise ValueError("UnrolledAdjoint: a scenario with [limits] is not supported (the "
                         "bounded update is a while_loop); use the implicit adjoint")
    run = solver.run(params, model, guess=guess, controls0=controls0, unrolled=True)
    return run.controls, run.model_states, run.status, run.iterations, run.history


def differentiable_run(solver, guess, adjoint, model, params, controls0):
    """`implicit_run` or `unrolled_run` by the type of `adjoint`."""
    if isinstance(adjoint, ImplicitAdjoint):
        return implicit_run(solver, guess, adjoint, model, params, controls0)
    if isinstance(adjoint, UnrolledAdjoint):
        return unrolled_run(solver, guess, adjoint, model, params, controls0)
    raise TypeError(f"adjoint must be ImplicitAdjoint() or UnrolledAdjoint(...), not "
                    f"{type(adjoint).__name__}")
