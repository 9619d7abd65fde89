"""Differentiable MPSP / G-MPSP solves: `jax.grad` of what a solve returns.

Two ways to differentiate the converged controls U*(p) with respect to the scenario's numbers p:

* **implicit** (default): at convergence U* is a KKT point of the discrete problem the method
  solves, min ½ r_k Σ_k |U_k|² subject to Y_N(U, p) = X*(t_f; p), with r_k = Δt·r (thesis eq.
  MPSP_CNTRL is the Newton step on these conditions). With the Lagrangian
  L = ½ r_k Σ|U_k|² + νᵀ(Y_N − X*), the conditions F(U, ν, p) = (r_k U + Jᵀν, Y_N − X*) = 0,
  J = ∂Y_N/∂U, define U*(p) and ν*(p); their derivative is one linear solve with the KKT
  matrix [[H, Jᵀ], [J, 0]], H = r_k I + ∇²_UU(νᵀY_N). The solve is matrix-free: J by p = 6
  reverse passes, H·v by forward-over-reverse products, and a projected conjugate-gradient
  iteration on the null space of J preconditioned by r_k I (H − r_k I is the dynamics'
  curvature, small against r_k, so a few products suffice). Nothing is backpropagated
  through the iterations, so the cost does not grow with their number.
* **unrolled**: differentiate through a fixed number K of MPSP updates from the guess (plain
  reverse mode through everything, the LQR guess included). Right for a solve stopped early on
  purpose (a fixed budget of K updates is then the function being differentiated); at
  convergence it agrees with the implicit derivative (tested), at K times the cost and memory.

G-MPSP's iteration uses adjoint sensitivities (≈ J to ~1e-11); its implicit derivative uses the
exact J of its own forward map (one fixed Dopri8 step per control interval), so both methods are
differentiated as the discrete problems they converge on. A non-converged solve has no optimum
to differentiate: its gradient is NaN (and `throw=True` raises instead).
"""

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp

from . import _small_linalg as small_linalg
from ._custom_types import Array, Float
from ._discrete import DiscreteMap
from ._gmpsp import (
    ADJOINT,
    FORWARD,
    _solver_chiefs,
    _stage_chiefs,
    fixed_step_rollout,
    gmpsp_sensitivities,
    solve_gmpsp,
)
from ._models import MODELS
from ._mpsp import initial_guess, mpsp_sensitivities, solve_mpsp
from ._params import ScenarioParams
from ._relative_orbit import initial_state, target_state
from ._simulate import Integrator, simulate
from ._solution import control_metrics
from ._static_programming import IterationOptions, closed_form_update
from ._status import Status

MODES = ("implicit", "unrolled")
GRADIENT_METHODS = ("mpsp", "gmpsp")


@dataclasses.dataclass(frozen=True)
class SolveConfig:
    """What is solved (hashable: the static part of a differentiable solve).

    `method` "mpsp" (discrete map `scheme` "rk4"/"euler") or "gmpsp" (one fixed Dopri8 step
    per interval forward, Bosh3 adjoint); `model` a key of `MODELS`; `guess` "lqr"/"zero";
    `max_iter` the iteration budget (None: the solver's default).
    """

    method: str = "mpsp"
    model: str = "kepler"
    scheme: str = "rk4"
    guess: str = "lqr"
    max_iter: int | None = None

    def __post_init__(self):
        if self.method not in GRADIENT_METHODS:
            raise ValueError(f"unknown method {self.method!r} for gradients: choose one of "
                             f"{', '.join(GRADIENT_METHODS)}")
        if self.model not in MODELS:
            raise ValueError(f"unknown model {self.model!r}: choose one of {', '.join(MODELS)}")

    @property
    def options(self) -> IterationOptions:
        return IterationOptions() if self.max_iter is None else IterationOptions(
            max_iter=int(self.max_iter))


def map_chiefs(config: SolveConfig, params: ScenarioParams):
    """The chief's quantities at every (sub-)step time of the method's map (Kepler solves,
    independent of U: computed once and passed to `terminal_output`)."""
    model = MODELS[config.model]
    if config.method == "mpsp":
        return DiscreteMap(model, config.scheme).chiefs(params.n_steps, params.dynamics,
                                                        params.dt)
    return _stage_chiefs(model, params.dynamics, params.n_steps, params.dt, FORWARD, False)


def terminal_output(config: SolveConfig, params: ScenarioParams, U: Float[Array, "N 3"],
                    chiefs=None):
    """Y_N(U, p): the Hill state at t_f on the map the method converges on (6,)."""
    model = MODELS[config.model]
    dyn, dt = params.dynamics, params.dt
    chiefs = map_chiefs(config, params) if chiefs is None else chiefs
    x0 = model.initial_state(initial_state(params), dyn)
    if config.method == "mpsp":
        states = DiscreteMap(model, config.scheme).rollout(x0, U, dyn, dt, chiefs)
    else:
        states = fixed_step_rollout(model, dyn, x0, U, dt, FORWARD, chiefs)
    return model.to_hill(states[-1], dyn)


def _solve(config: SolveConfig, params: ScenarioParams):
    """The method's own solve (no truth re-simulation): controls, status, iterations."""
    common = dict(model=config.model, guess=config.guess, options=config.options, verify=False)
    if config.method == "mpsp":
        sol = solve_mpsp(params, scheme=config.scheme, **common)
    else:
        sol = solve_gmpsp(params, **common)
    return sol.controls, sol.status, sol.iterations


def _jacobian(config, params, U, chiefs):
    """J = ∂Y_N/∂U (6, N·m): for MPSP the eq. b_coeff recursion (`mpsp_sensitivities`, the
    solver's own B_k, at U), for G-MPSP by 6 reverse passes through its forward map."""
    if config.method == "mpsp":
        model = MODELS[config.model]
        dyn, dt = params.dynamics, params.dt
        fmap = DiscreteMap(model, config.scheme)
        x0 = model.initial_state(initial_state(params), dyn)
        states = fmap.rollout(x0, U, dyn, dt, chiefs)
        B = mpsp_sensitivities(fmap, dyn, dt, U, states, chiefs)  # (N, 6, m)
        return jnp.moveaxis(B, 1, 0).reshape(6, -1)
    return jax.jacrev(lambda u: terminal_output(config, params, u, chiefs))(U).reshape(6, -1)


def _multipliers(config, params, U, chiefs):
    """J (p, N·m) and the least-squares ν of r_k U + Jᵀν = 0 (exact at a KKT point)."""
    J = _jacobian(config, params, U, chiefs)
    r_k = params.dt * params.r_weight
    nu = -small_linalg.solve(J @ J.T, J @ (r_k * U.reshape(-1)))
    return J, nu


def _kkt_adjoint(config, params, U, J, nu, U_bar, chiefs, tol: float = 1e-11,
                 max_iter: int = 60):
    """(a, b) with H a + Jᵀb = Ū, J a = 0: projected preconditioned CG (see module doc)."""
    r_k = params.dt * params.r_weight
    JJt = J @ J.T
    shape = U.shape

    def project(v):
        return v - J.T @ small_linalg.solve(JJt, J @ v)

    def grad_nu_y(u):  # Jᵀν as a flat vector, the curvature part of ∇_U L
        _, pullback = jax.vjp(lambda uu: terminal_output(config, params, uu, chiefs), u)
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


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def implicit_controls(config: SolveConfig, params: ScenarioParams):
    """(U* (N, 3), status, iterations) of the solve, differentiable in `params` by implicit
    differentiation of the KKT conditions (module doc). NaN gradient unless converged."""
    return _solve(config, params)


def _implicit_fwd(config, params):
    U, status, iterations = _solve(config, params)
    return (U, status, iterations), (params, U, status)


def _implicit_bwd(config, residuals, cotangents):
    params, U, status = residuals
    U_bar = cotangents[0]
    chiefs = map_chiefs(config, params)
    J, nu = _multipliers(config, params, U, chiefs)
    a, b = _kkt_adjoint(config, params, U, J, nu, U_bar, chiefs)

    def weighted_conditions(p):
        """aᵀ(r_k U + Jᵀν) + bᵀ(Y_N − X*) at fixed U, ν, as a function of p."""
        r_k = p.dt * p.r_weight
        Y, Ja = jax.jvp(lambda u: terminal_output(config, p, u), (U,), (a,))
        return r_k * jnp.vdot(a, U) + jnp.dot(nu, Ja) + jnp.dot(b, Y - target_state(p))

    p_bar = jax.grad(weighted_conditions)(params)
    scale = jnp.where(status == Status.CONVERGED, -1.0, jnp.nan)
    return (jax.tree.map(lambda leaf: scale * leaf, p_bar),)


implicit_controls.defvjp(_implicit_fwd, _implicit_bwd)


def unrolled_controls(config: SolveConfig, params: ScenarioParams, iterations: int):
    """U after exactly `iterations` MPSP/G-MPSP updates from the guess, differentiable by
    plain reverse mode through every update (and the guess). Returns (U, status, iterations)
    like `implicit_controls`; status CONVERGED when the last update changed U by ≤ du_tol and
    the terminal error meets the solver's tolerances."""
    model = MODELS[config.model]
    dyn, dt = params.dynamics, params.dt
    fmap = DiscreteMap(model, config.scheme if config.method == "mpsp" else "rk4")
    if config.method == "mpsp":
        chiefs = guess_chiefs = fmap.chiefs(params.n_steps, dyn, dt)
    else:
        guess_chiefs, fwd_chiefs, adj_chiefs = _solver_chiefs(model, dyn, params.n_steps, dt,
                                                              FORWARD, ADJOINT)
    U0 = initial_guess(fmap, params, config.guess, chiefs=guess_chiefs,
                       batch_last=False)  # differentiated
    x0 = model.initial_state(initial_state(params), dyn)
    r_k = dt * params.r_weight
    target = target_state(params)
    if config.method == "mpsp":
        def states_of(U):
            return fmap.rollout(x0, U, dyn, dt, chiefs)

        def sensitivities(U, states):
            return mpsp_sensitivities(fmap, dyn, dt, U, states, chiefs)
    else:
        integrator = Integrator(throw=False)

        def states_of(U):
            return fixed_step_rollout(model, dyn, x0, U, dt, FORWARD, fwd_chiefs)

        def sensitivities(U, states):
            return gmpsp_sensitivities(model, params, U, states, ADJOINT, adj_chiefs,
                                       integrator)

    def update(U, _):
        states = states_of(U)
        dY = model.to_hill(states[-1], dyn) - target
        U_new, _ = closed_form_update(sensitivities(U, states), U, dY, r_k)
        return U_new, None

    U_prev, _ = jax.lax.scan(update, U0, None, length=iterations - 1) if iterations > 1 \
        else (U0, None)
    U, _ = update(U_prev, None)
    opts = config.options
    dY = terminal_output(config, params, U) - target
    du = jnp.max(jnp.abs(U - U_prev)) / jnp.maximum(jnp.max(jnp.abs(U)), 1e-300)
    ok = ((jnp.linalg.norm(dY[0::2]) <= opts.pos_tol_km)
          & (jnp.linalg.norm(dY[1::2]) <= opts.vel_tol_km_s) & (du <= opts.du_tol))
    status = jnp.where(ok, Status.CONVERGED, Status.MAX_ITERATIONS).astype(jnp.int32)
    return U, status, jnp.asarray(iterations)


class DifferentiableSolution(eqx.Module):
    """What a differentiable solve returns; every array field differentiable in `params`."""

    controls: Float[Array, "N 3"]
    """Converged control history U* (km/s²)."""
    effort: Array
    """∫|U|² dt (km²/s³), as `Solution.effort`."""
    delta_v: Array
    """∫|U| dt (km/s)."""
    terminal_error: Array
    """|position error at t_f| on the truth plant (km) — differentiable through diffrax."""
    status: Array
    """`Status` code of the solve; gradients are NaN unless CONVERGED."""
    iterations: Array


def differentiable_solve(params: ScenarioParams, config: SolveConfig = SolveConfig(), *,
                         mode: str = "implicit", iterations: int | None = None,
                         throw: bool = False, truth: bool = True) -> DifferentiableSolution:
    """Solve and return outputs that `jax.grad`/`jax.jacfwd`-free reverse mode differentiates
    with respect to every leaf of `params`; works under `jit` and `vmap`.

    `mode`: "implicit" (KKT implicit function, default) or "unrolled" (through `iterations`
    updates). `throw=True` raises (under jit: an `EquinoxRuntimeError`) when the solve did not
    converge, instead of returning NaN gradients with its status. `truth=False` skips the
    truth-plant re-simulation (`terminal_error` NaN).
    """
    if mode == "implicit":
        U, status, its = implicit_controls(config, params)
    elif mode == "unrolled":
        if iterations is None or iterations < 1:
            raise ValueError("mode='unrolled' needs iterations >= 1")
        U, status, its = unrolled_controls(config, params, int(iterations))
    else:
        raise ValueError(f"unknown mode {mode!r}: choose one of {', '.join(MODES)}")
    if throw:
        U = eqx.error_if(U, status != Status.CONVERGED,
                         "the solve did not converge: its gradient is undefined")
    effort, delta_v = control_metrics(U, params.dt)
    if truth:
        sim = simulate(MODELS["truth"], params.plant, initial_state(params), U, params.dt,
                       throw=False)
        err = jnp.linalg.norm((sim.states[-1] - target_state(params))[0::2])
    else:
        err = jnp.asarray(jnp.nan)
    return DifferentiableSolution(controls=U, effort=effort, delta_v=delta_v,
                                  terminal_error=err, status=status, iterations=its)
