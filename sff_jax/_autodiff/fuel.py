"""The minimum-fuel solve's derivative: ∂Δv*/∂p through the converged multipliers.

At a converged fuel solve U* is a KKT point of min Σ_k Δt|U_k|_n subject to Y_N(U, p) = X*(p)
and U ∈ 𝒰(u_max) (docs/fuel.md). With L(U, ν, p) = Δt Σ_k|U_k|_n + νᵀ(Y_N(U, p) − X*(p)), the
optimal value's derivative is the envelope theorem's, dΔv*/dp = ∂L/∂p at (U*, ν*), the
saturated controls moving with u_max (so that a limit key is differentiated as the bound it
is). ν* solves the stationarity conditions on the directions the optimum is free to move in,
Δt s_k + J_kᵀν = 0 with s_k the cost's gradient (ball: Û_k; box: sign U_k,i): every
component of a step that burns below the limit (ball), every burning component below the
limit (box), and across the thrust of a saturated ball step ((I − ÛÛᵀ)J_kᵀν = 0), in least
squares (exact at a KKT point). That is one Jacobian J (6 reverse passes) and a 6×6 solve;
nothing is differentiated through the iteration.

The fuel optimum is piecewise smooth in p (burns start and end at steps), and its controls
are not differentiated here: a fuel solve carries a derivative in `info["fuel_km_s"]` (and in
`delta_v` for the ball, where they are the same number); every other field of its `Solution`
has NaN derivatives, and a non-converged solve has a NaN derivative throughout.
"""

import jax
import jax.numpy as jnp

from sff_jax._common import small_linalg
from sff_jax._common.status import Status
from sff_jax._scenario.params import SATURATION_RTOL
from sff_jax._scenario.relative_orbit import target_state
from sff_jax._static_programming.fuel import fuel_metric


def _stationarity(params, U, J):
    """ν* (6,) and how the active controls move per unit of u_max, `along` (N, 3)."""
    norm, dt = params.objective.norm, params.dt
    N = U.shape[0]
    Jk = J.reshape(6, N, 3)
    u_max = None if params.limits is None else params.limits.u_max
    if norm == "box":
        burning = U != 0
        on_limit = (jnp.zeros_like(burning) if u_max is None
                    else jnp.abs(U) >= u_max * (1 - SATURATION_RTOL))
        weight = (burning & ~on_limit).astype(U.dtype)  # (N, 3)
        rows = Jk * weight[None]
        M = jnp.einsum("pki,qki->pq", rows, Jk)
        rhs = -jnp.einsum("pki,ki->p", rows, dt * jnp.sign(U))
        along = jnp.where(on_limit, jnp.sign(U), 0.0)
        return small_linalg.solve(M, rhs), along
    size = jnp.linalg.norm(U, axis=1, keepdims=True)
    unit = U / jnp.maximum(size, 1e-300)
    burning = size > 0
    on_limit = (jnp.zeros_like(burning) if u_max is None
                else size >= u_max * (1 - SATURATION_RTOL))
    free = (burning & ~on_limit).astype(U.dtype)  # (N, 1): every component
    across = on_limit.astype(U.dtype)  # (N, 1): the tangent plane
    eye = jnp.eye(3)
    P = free[:, :, None] * eye + across[:, :, None] * (eye - unit[:, :, None] * unit[:, None])
    JP = jnp.einsum("pki,kij->pkj", Jk, P)
    M = jnp.einsum("pki,qki->pq", JP, Jk)
    rhs = -jnp.einsum("pki,ki->p", JP, dt * unit * free)
    along = jnp.where(on_limit, unit, 0.0)
    return small_linalg.solve(M, rhs), along


def fuel_solution(solver, guess, adjoint, model, params, controls0, verify):
    """The fuel solve's `Solution` (module docstring): the iteration on stopped parameters,
    scored, with `info["fuel_km_s"]` = Σ_k Δt|U_k|_n carrying the envelope derivative."""
    from sff_jax._autodiff.implicit import UnrolledAdjoint
    from sff_jax._scoring.solution import score

    if isinstance(adjoint, UnrolledAdjoint):
        raise ValueError("UnrolledAdjoint: a fuel objective is not supported (its update is a "
                         "while_loop); the default implicit adjoint differentiates its Δv")
    from sff_jax._dynamics.model import default_plant

    fixed_params, fixed_model = jax.lax.stop_gradient((params, model))
    run = solver.run(fixed_params, fixed_model, guess=guess, controls0=controls0)
    U = jax.lax.stop_gradient(run.controls)
    hill = jax.vmap(model.to_hill, in_axes=(0, None))(run.model_states, fixed_params.dynamics)
    solution = score(solver.label, fixed_params, U, hill, run.status, run.iterations,
                     history=run.history, verify=verify, plant=default_plant(fixed_model))
    chiefs = solver.map_chiefs(fixed_params, fixed_model)
    J = solver.jacobian(fixed_params, fixed_model, U, chiefs)
    nu, along = _stationarity(fixed_params, U, J)
    nu = jax.lax.stop_gradient(nu)
    u_max0 = None if params.limits is None else fixed_params.limits.u_max

    # The cost's gradient s (Û_k or sign U_k,i; 0 where a step coasts): Δt Σ s·u is the cost
    # itself to first order about U* (and avoids |u|'s undefined derivative at u = 0).
    if params.objective.norm == "box":
        s = jnp.sign(U)
    else:
        s = U / jnp.maximum(jnp.linalg.norm(U, axis=1, keepdims=True), 1e-300)

    def lagrangian(m, p):
        u = U if p.limits is None else U + along * (p.limits.u_max - u_max0)
        states = solver.forward_states(p, m, u)
        Y = m.to_hill(states[-1], p.dynamics)
        return p.dt * jnp.sum(s * u) + jnp.dot(nu, Y - target_state(p))

    value = fuel_metric(U, fixed_params.dt, params.objective.norm)
    L = lagrangian(model, params)
    fuel = _with_derivative(value, L, run.status == Status.CONVERGED)
    info = dict(solution.info, fuel_km_s=fuel)
    solution = jax.tree.map(
        lambda a: _nan_derivative(a, L) if jnp.issubdtype(jnp.result_type(a), jnp.floating)
        else a, solution)
    fields = {"info": info}
    if params.objective.norm == "ball":
        fields["delta_v"] = fuel
    return _replace(solution, **fields)


@jax.custom_jvp
def _with_derivative(value, link, converged):
    """`value`, with `link`'s derivative where the solve converged and NaN elsewhere."""
    del link, converged
    return value


@_with_derivative.defjvp
def _with_derivative_jvp(primals, tangents):
    value, _, converged = primals
    scale = jnp.where(converged, 1.0, jnp.nan)
    return value, scale * tangents[1]


@jax.custom_jvp
def _nan_derivative(x, link):
    """`x`, with a NaN derivative wherever `link` has one (a field not differentiated)."""
    del link
    return x


@_nan_derivative.defjvp
def _nan_derivative_jvp(primals, tangents):
    x, _ = primals
    return x, jnp.full_like(x, jnp.nan) * tangents[1]


def _replace(solution, **fields):
    import equinox as eqx

    names = tuple(fields)
    return eqx.tree_at(lambda s: tuple(getattr(s, n) for n in names), solution,
                       tuple(fields[n] for n in names))
