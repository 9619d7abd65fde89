"""Control bounds in the MPSP/G-MPSP update: the per-iteration subproblem with |u| limits.

One iteration of MPSP/G-MPSP linearises the terminal output, Y_N ≈ Y_N⁰ + Σ B_k(U_k − U_k⁰),
and takes the least-effort control history that meets the linearised terminal condition
(thesis eq. MPSP_CNTRL is the unbounded case, solved in closed form). With bounds the update is

    min ½ Σ_k r_k |U_k|²   subject to   Σ_k B_k U_k = c,   U_k ∈ 𝒰,

c = Σ_k B_k U_k⁰ − dY (p,), 𝒰 the box |u_i| ≤ u_max per Hill axis or the ball |u| ≤ u_max.
Its dual has p = 6 variables: for a multiplier ν the minimiser over each U_k is the projection
U_k(ν) = P_𝒰(B_kᵀν / r_k) (exact because the weight is isotropic, R_k = r_k·I), and the
concave dual function g(ν) = νᵀc + Σ_k r_k(½|U_k|² − v_kᵀU_k), v_k = B_kᵀν/r_k, has gradient
∇g = c − Σ_k B_k U_k(ν). The update solves ∇g = 0 by a semismooth Newton iteration:
J = Σ_k B_k D_k B_kᵀ / r_k with D_k ∈ ∂P_𝒰(v_k) (box: the unsaturated axes; ball: I inside,
(u_max/|v|)(I − v̂v̂ᵀ) outside), regularised, and a backtracking (Armijo) step on g chosen
among ten halvings evaluated at once. It starts from the unbounded multiplier, so an update
whose unbounded solution is admissible ends at once. At ∇g = 0, U_k = P_𝒰(B_kᵀν/r_k) with
ΣB_kU_k = c: the KKT conditions of the bounded subproblem; at the fixed point of the outer
iteration they are those of the bounded discrete problem.

**Infeasible.** c lies outside the reachable set S = {Σ_k B_kU_k : U_k ∈ 𝒰} exactly when some
direction d has dᵀc > σ_S(d) = u_max Σ_k |B_kᵀd|_* (|·|₁ for the box, |·|₂ for the ball): a
separating hyperplane. Then g grows without bound along d and the Newton iterate ν runs off
in that direction; the update reports `infeasible` when d = ν/|ν| certifies it. That is
evidence about the linearised problem; the iteration driver reports the transfer infeasible
when it holds on consecutive updates (`iteration.INFEASIBLE_STREAK`).

Every array may carry trailing batch axes (the batch-last kernels' layout): `B` (N, p, m, ...),
`c` (p, ...), `r_k` and `u_max` (...). One implementation serves both layouts.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Array
from sff_jax._scenario.params import ControlLimits

NEWTON_MAX_ITER = 60
NEWTON_RTOL = 1e-13
"""|∇g|_∞ ≤ NEWTON_RTOL × (u_max Σ_k |B_k| row sums): the subproblem's terminal condition to
rounding of the largest change the bounded controls can make."""
_STEPS = 0.5 ** jnp.arange(10.0)


class BoundedUpdate(eqx.Module):
    """The bounded subproblem's answer: controls (N, m, ...), multiplier ν (p, ...), whether
    the Newton iteration met its tolerance, and whether a separating direction proves the
    linearised terminal condition unreachable."""

    controls: Array
    multiplier: Array
    converged: Array
    infeasible: Array
    newton_iterations: Array


def project(v, u_max, norm: str):
    """P_𝒰(v) for v (N, m, ...) and u_max (...)."""
    if norm == "box":
        return jnp.clip(v, -u_max, u_max)
    size = jnp.linalg.norm(v, axis=1, keepdims=True)
    return v * jnp.minimum(1.0, u_max / jnp.maximum(size, 1e-300))


def _projection_jacobian_times(v, u_max, norm: str, w):
    """D·w for D ∈ ∂P_𝒰(v), with v and w (N, m, ...)."""
    if norm == "box":
        return jnp.where(jnp.abs(v) < u_max, w, 0.0)
    size = jnp.maximum(jnp.linalg.norm(v, axis=1, keepdims=True), 1e-300)
    v_hat = v / size
    along = jnp.sum(w * v_hat, axis=1, keepdims=True)
    return jnp.where(size <= u_max, w, (u_max / size) * (w - along * v_hat))


def _dual(nu, B, c, r_k, u_max, norm):
    """g(ν), U(ν) and ∇g(ν) (see the module docstring)."""
    v = jnp.einsum("kpm...,p...->km...", B, nu) / r_k
    U = project(v, u_max, norm)
    value = jnp.einsum("p...,p...->...", nu, c) + r_k * jnp.sum(0.5 * U**2 - v * U, axis=(0, 1))
    grad = c - jnp.einsum("kpm...,km...->p...", B, U)
    return value, U, grad, v


def _support(d, B, u_max, norm):
    """σ_S(d) = u_max Σ_k |B_kᵀd|_* (dual norm of 𝒰's): the largest dᵀΣB_kU_k over 𝒰."""
    w = jnp.einsum("kpm...,p...->km...", B, d)
    per_step = jnp.abs(w).sum(axis=1) if norm == "box" else jnp.linalg.norm(w, axis=1)
    return u_max * per_step.sum(axis=0)


def bounded_update(B, c, r_k, limits: ControlLimits, nu0) -> BoundedUpdate:
    """Solve the bounded subproblem (module docstring) from the multiplier `nu0` (p, ...):
    `B` (N, p, m, ...) sensitivities, `c` (p, ...) the linearised terminal condition,
    `r_k` (...) the control weight r·Δt, `limits.u_max` (...) km/s²."""
    u_max, norm = limits.u_max, limits.norm
    p = B.shape[1]
    batch = c.shape[1:]
    scale = u_max * jnp.abs(B).sum(axis=(0, 2))  # (p, ...): largest |ΣB_kU_k| per component
    tol = NEWTON_RTOL * jnp.maximum(scale, 1e-300)
    eye = jnp.eye(p).reshape((p, p) + (1,) * len(batch))
    # Regulariser: 1e-12 of the unbounded Hessian's mean eigenvalue (J is singular when
    # every control of some direction is saturated).
    A_full = jnp.einsum("kpm...,kqm...->pq...", B, B) / r_k
    mu = 1e-12 * jnp.trace(A_full, axis1=0, axis2=1) / p + 1e-300

    def done_of(grad):
        return jnp.all(jnp.abs(grad) <= tol, axis=0)

    value0, U0, grad0, _ = _dual(nu0, B, c, r_k, u_max, norm)

    def running(carry):
        i, _, _, _, _, done = carry
        return jnp.any(~done) & (i < NEWTON_MAX_ITER)

    def body(carry):
        i, nu, value, U, grad, done = carry
        v = jnp.einsum("kpm...,p...->km...", B, nu) / r_k
        # J = Σ_k B_k D_k B_kᵀ / r_k, from D_k applied to the p columns B_kᵀe_q.
        DBt = jax.vmap(lambda w: _projection_jacobian_times(v, u_max, norm, w))(
            jnp.moveaxis(B, 1, 0))  # (p, N, m, ...): D_k B_kᵀe_q
        J = jnp.einsum("kpm...,qkm...->pq...", B, DBt) / r_k + mu * eye
        step = _solve(J, grad)
        trial_nu = nu[None] + _STEPS.reshape((-1,) + (1,) * nu.ndim) * step[None]
        trials = jax.vmap(lambda n: _dual(n, B, c, r_k, u_max, norm)[:3])(trial_nu)
        slope = jnp.einsum("p...,p...->...", grad, step)
        ok = trials[0] >= value[None] + 1e-4 * _STEPS.reshape((-1,) + (1,) * len(batch)) * slope
        # The largest step that passes (the smallest one if none does: progress or nothing).
        pick = jnp.argmax(ok, axis=0)
        new_value, new_U, new_grad = (_pick(a, pick) for a in trials)
        new_nu = _pick(trial_nu, pick)
        accept = jnp.any(ok, axis=0)
        new = (new_nu, new_value, new_U, new_grad)
        keep = (nu, value, U, grad)
        frozen = done | ~accept
        out = jax.tree.map(lambda n, o: jnp.where(_expand(frozen, n), o, n), new, keep)
        nu, value, U, grad = out
        return i + 1, nu, value, U, grad, done | done_of(grad) | ~accept

    init = (jnp.asarray(0), nu0, value0, U0, grad0, done_of(grad0))
    i, nu, _, U, grad, _ = jax.lax.while_loop(running, body, init)
    converged = done_of(grad)
    size = jnp.linalg.norm(nu, axis=0)
    d = nu / jnp.maximum(size, 1e-300)
    lhs = jnp.einsum("p...,p...->...", d, c)
    infeasible = ~converged & (lhs > _support(d, B, u_max, norm) * (1 + 1e-9))
    return BoundedUpdate(controls=U, multiplier=nu, converged=converged, infeasible=infeasible,
                         newton_iterations=i)


def _expand(flag, like):
    """`flag` (...) broadcast against `like` (leading axes, then the same trailing batch)."""
    return flag.reshape((1,) * (like.ndim - flag.ndim) + flag.shape)


def _pick(a, index):
    """a[index[b], ..., b] for a (T, ..., *batch) and index (*batch)."""
    batch_ndim = index.ndim
    idx = index.reshape((1,) + (1,) * (a.ndim - 1 - batch_ndim) + index.shape)
    return jnp.take_along_axis(a, jnp.broadcast_to(idx, (1,) + a.shape[1:]), axis=0)[0]


def _solve(J, rhs):
    """J⁻¹rhs for J (p, p, ...) and rhs (p, ...)."""
    if J.ndim == 2:
        return jnp.linalg.solve(J, rhs)
    Jb = jnp.moveaxis(J.reshape(J.shape[:2] + (-1,)), -1, 0)
    rb = jnp.moveaxis(rhs.reshape(rhs.shape[:1] + (-1,)), -1, 0)
    out = jnp.linalg.solve(Jb, rb[..., None])[..., 0]
    return jnp.moveaxis(out, 0, -1).reshape(rhs.shape)
