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
to differentiate: its gradient is NaN (and `throw=True` raises instead).

**Control limits** (`[limits]`): the implicit derivative holds the active set fixed. On a
saturated axis (box) the control is ±u_max and moves only with u_max; on a saturated step
(ball) U_k = u_max·û_k and the step is free in the tangent plane of the sphere, where the
Lagrangian gains the curvature η_k = |J_kᵀν|/u_max − r_k of |U_k|² = u_max². The same projected
CG runs on the free directions; the derivative with respect to u_max (a scenario key) enters
through the saturated controls. Right away from active-set changes (where the optimum is not
differentiable). The unrolled adjoint refuses a scenario with limits (the bounded update's
Newton loop is a `while_loop`, which reverse mode cannot differentiate).
"""

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.custom_derivatives import CustomVJPPrimal, SymbolicZero

from sff_jax._common import small_linalg as small_linalg
from sff_jax._common.status import Status
from sff_jax._scenario.params import saturated
from sff_jax._scenario.relative_orbit import target_state


class AbstractAdjoint(eqx.Module):
    """How `sff_jax.solve` differentiates an iterative solve (MPSP, G-MPSP)."""


class ImplicitAdjoint(AbstractAdjoint):
    """Implicit differentiation of the KKT conditions at the converged controls (module doc):
    the cost of a few solve-sized passes, independent of the iteration count. NaN gradients
    unless the solve converged. `cg_tol`, `cg_max_iter`: the projected conjugate-gradient
    solve of the KKT system (relative residual, iteration cap)."""

    cg_tol: float = eqx.field(static=True, default=1e-11)
    """Relative residual at which the projected conjugate-gradient solve of the KKT system (on the
    null space of J) stops."""
    cg_max_iter: int = eqx.field(static=True, default=60)
    """Iteration cap of that conjugate-gradient solve."""


class UnrolledAdjoint(AbstractAdjoint):
    """Reverse mode through the iteration itself, run as a scan of `iterations` steps (default
    the solver's `max_iter`) with the solve's stopping rules (module doc)."""

    iterations: int | None = eqx.field(static=True, default=None)
    """Updates differentiated through (≥ 1); None: the solver's `max_iter`. Fewer than the solve
    needs give the derivative of an unconverged iterate."""

    def __check_init__(self):
        if self.iterations is not None and self.iterations < 1:
            raise ValueError(f"UnrolledAdjoint(iterations={self.iterations}): need >= 1")


def terminal_output(solver, params, model, U, chiefs=None):
    """Y_N(U, p): the Hill state at t_f on the map the solver converges on (6,)."""
    states = solver.forward_states(params, model, U, chiefs)
    return model.to_hill(states[-1], params.dynamics)


class _ActiveSet(eqx.Module):
    """The control limit's active set at the optimum, frozen for the derivative (module doc).
    `free(v)` projects a control history (N, 3) onto the directions the optimum may move in
    (box: the unsaturated axes; ball: every axis of an unsaturated step, the tangent plane of a
    saturated one); `along` (N, 3) is how an active control moves per unit of u_max (±1 on a
    saturated axis, the unit control û_k on a saturated step, 0 elsewhere); `eta` (N,) the
    ball's extra curvature |J_kᵀν|/u_max − r_k on a saturated step (0 elsewhere)."""

    saturated: jax.Array
    along: jax.Array
    ball: bool = eqx.field(static=True)
    eta: jax.Array

    def free(self, v):
        if not self.ball:  # saturated (N, 3): per axis
            return jnp.where(self.saturated, 0.0, v)
        radial = jnp.sum(v * self.along, axis=-1, keepdims=True) * self.along
        return jnp.where(self.saturated, v - radial, v)  # saturated (N, 1): per step


def _active_set(params, U, Jt_nu):
    """The `_ActiveSet` of U (N, 3) under `params.limits` (everything free without limits);
    `Jt_nu` (N, 3) = J_kᵀν (for the ball's η)."""
    N = U.shape[0]
    if params.limits is None:
        return _ActiveSet(saturated=jnp.zeros(U.shape, bool), along=jnp.zeros_like(U),
                          ball=False, eta=jnp.zeros(N))
    u_max = params.limits.u_max
    on_limit = saturated(U, u_max, params.limits.norm, axis=-1)
    if params.limits.norm == "box":
        return _ActiveSet(saturated=on_limit, along=jnp.where(on_limit, jnp.sign(U), 0.0),
                          ball=False, eta=jnp.zeros(N))
    size = jnp.linalg.norm(U, axis=-1, keepdims=True)
    r_k = params.dt * params.r_weight
    eta = jnp.where(on_limit[:, 0], jnp.linalg.norm(Jt_nu, axis=-1) / u_max - r_k, 0.0)
    return _ActiveSet(saturated=on_limit,
                      along=jnp.where(on_limit, U / jnp.maximum(size, 1e-300), 0.0),
                      ball=True, eta=eta)


def _multipliers(solver, params, model, U, chiefs):
    """J (p, N·m), the least-squares ν of the free part of r_k U + Jᵀν = 0 (exact at a KKT
    point) and the active set of the control limit (`_ActiveSet`; all free without one)."""
    J = solver.jacobian(params, model, U, chiefs)
    r_k = params.dt * params.r_weight
    nu = -small_linalg.solve(J @ J.T, J @ (r_k * U.reshape(-1)))
    if params.limits is None:
        return J, nu, _active_set(params, U, None)
    # With a limit, ν solves the free rows only: P(r_k U + Jᵀν) = 0, P the free projection
    # (which depends on U alone); then the ball's η from Jᵀν.
    act = _active_set(params, U, jnp.zeros_like(U))
    JP = jax.vmap(lambda row: act.free(row.reshape(U.shape)).reshape(-1))(J)
    nu = -small_linalg.solve(JP @ JP.T, JP @ act.free(r_k * U).reshape(-1))
    return J, nu, _active_set(params, U, (J.T @ nu).reshape(U.shape))


def _kkt_adjoint(solver, params, model, U, J, nu, act, U_bar, chiefs, tol, max_iter):
    """(a, b) with P(H a + Jᵀb) = PŪ, J a = 0, a = Pa: projected preconditioned CG on the
    directions the optimum is free to move in (P = `act`'s projection, H with the ball's η on
    saturated steps; see module doc)."""
    r_k = params.dt * params.r_weight
    shape = U.shape

    def P(v):
        return act.free(v.reshape(shape)).reshape(-1)

    JP = jax.vmap(P)(J)  # J P (P is symmetric)
    JPJt = JP @ JP.T

    def project(v):
        v = P(v)
        return v - JP.T @ small_linalg.solve(JPJt, JP @ v)

    def grad_nu_y(u):  # Jᵀν as a flat vector, the curvature part of ∇_U L
        _, pullback = jax.vjp(lambda uu: terminal_output(solver, params, model, uu, chiefs), u)
        return pullback(nu)[0].reshape(-1)

    eta = jnp.repeat(act.eta, shape[-1])

    def hvp(v):
        return P(r_k * v + eta * v + jax.jvp(grad_nu_y, (U,), (v.reshape(shape),))[1])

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
    b = small_linalg.solve(JPJt, JP @ (P(U_bar.reshape(-1)) - Ha))
    return a.reshape(shape), b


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


def _primal_values(tree):
    """The values of `custom_vjp`'s `CustomVJPPrimal` leaves (`symbolic_zeros=True`)."""
    return jax.tree.map(lambda leaf: leaf.value, tree,
                        is_leaf=lambda x: isinstance(x, CustomVJPPrimal))


def _implicit_fwd(solver, guess, adjoint, model, params, controls0):
    model, params, controls0 = _primal_values((model, params, controls0))
    out = _run(solver, guess, model, params, controls0)
    return out, (model, params, out[0], out[2], controls0)


def _implicit_bwd(solver, guess, adjoint, residuals, cotangents):
    model, params, U, status, controls0 = residuals
    U_bar, states_bar = cotangents[0], cotangents[1]
    if isinstance(U_bar, SymbolicZero):
        U_bar = jnp.zeros_like(U)
    # The states are the solver's forward map under U: pull their cotangent back first (a
    # function of the controls alone, the effort say, leaves it a symbolic zero: no pass).
    through_states = None
    if not isinstance(states_bar, SymbolicZero):
        _, pull_states = jax.vjp(lambda u, m, p: solver.forward_states(p, m, u), U, model,
                                 params)
        U_bar_states, *through_states = pull_states(states_bar)
        U_bar = U_bar + U_bar_states
    chiefs = solver.map_chiefs(params, model)
    J, nu, act = _multipliers(solver, params, model, U, chiefs)
    a, b = _kkt_adjoint(solver, params, model, U, J, nu, act, U_bar, chiefs, adjoint.cg_tol,
                        adjoint.cg_max_iter)

    def controls_of(p):
        """U with its saturated part following u_max(p) (the free part held)."""
        if p.limits is None:
            return U
        return U + act.along * (p.limits.u_max - params.limits.u_max)

    def explicit_terms(m, p):
        """The parts of aᵀ(r_k U + Jᵀν) + bᵀ(Y_N − X*) − ŪᵀU(p) that involve no rollout."""
        u = controls_of(p)
        return (p.dt * p.r_weight * jnp.vdot(a, u) - jnp.dot(b, target_state(p))
                - jnp.vdot(U_bar, u))

    def pullback_of_terminal(delta, w):
        """∇_(model, p) of wᵀY_N(U(p) + δ; model, p)."""
        _, pull = jax.vjp(lambda m, p: terminal_output(solver, p, m, controls_of(p) + delta),
                          model, params)
        return pull(w)

    # ∇_(model, p) of νᵀ(J a) + bᵀY_N: the directional derivative of the pullback along
    # (δ, w) = (a, b) (it is linear in w), forward over reverse.
    _, through_map = jax.jvp(pullback_of_terminal, (jnp.zeros_like(U), nu), (a, b))
    explicit = jax.grad(explicit_terms, argnums=(0, 1))(model, params)
    model_bar, params_bar = jax.tree.map(jnp.add, explicit, through_map)
    scale = jnp.where(status == Status.CONVERGED, -1.0, jnp.nan)
    model_bar, params_bar = jax.tree.map(lambda k: scale * k, (model_bar, params_bar))
    if through_states is not None:
        model_bar, params_bar = jax.tree.map(jnp.add, (model_bar, params_bar),
                                             tuple(through_states))
    return model_bar, params_bar, jax.tree.map(jnp.zeros_like, controls0)


implicit_run.defvjp(_implicit_fwd, _implicit_bwd, symbolic_zeros=True)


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
