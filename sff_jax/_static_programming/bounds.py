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
(u_max/|v|)(I − v̂v̂ᵀ) outside), regularised per component. The full step is taken when it
halves the scaled residual |∇g|/tol; otherwise the largest of a few trial steps, evaluated at
once, that passes Armijo on g. It starts from the better of the unbounded multiplier and the
one that explains the current controls, so an update whose unbounded solution is admissible
ends at once, and one at the outer iteration's fixed point after one Newton step (which takes
up the outer iteration's last terminal error). At ∇g = 0, U_k = P_𝒰(B_kᵀν/r_k) with
ΣB_kU_k = c: the KKT conditions of the bounded subproblem; at the fixed point of the outer
iteration they are those of the bounded discrete problem.

**Infeasible.** c lies outside the reachable set S = {Σ_k B_kU_k : U_k ∈ 𝒰} exactly when some
direction d has dᵀc > σ_S(d) = u_max Σ_k |B_kᵀd|_* (|·|₁ for the box, |·|₂ for the ball): a
separating hyperplane. Then g grows without bound along d and the Newton iterate ν runs off
in that direction; the update reports `infeasible` when d = ν/|ν| certifies it. That is
evidence about the linearised problem; the iteration driver reports the transfer infeasible
when it holds on consecutive updates (`iteration.INFEASIBLE_STREAK`).

**A dead zone** (`DeadZone`, the fuel objective of `sff_jax._static_programming.fuel`): with
the stage cost r_k(½|U|² + κ|U|_n) (|·|_n the ball's 2-norm or the box's 1-norm) the minimiser
over each step becomes U_k(ν) = P_𝒰(S_κ(B_kᵀν/r_k)), S_κ the shrinkage (box: per axis,
sign(v)·max(|v| − κ, 0); ball: v·max(1 − κ/|v|, 0)): a dead zone, a ramp, a saturation. g
gains −r_kκΣ|U_k|_n, D_k is the derivative of P_𝒰∘S_κ, and everything else above holds as
written; `u_max` may then be absent (no limit: no saturation, no infeasibility).

Every array may carry trailing batch axes (the batch-last kernels' layout): `B` (N, p, m, ...),
`c` (p, ...), `r_k` and `u_max` (...). One implementation serves both layouts.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._common.custom_types import Array
from sff_jax._scenario.params import ControlLimits, project_onto_limits, saturated

NEWTON_MAX_ITER = 30
NEWTON_RTOL = 1e-13
"""|∇g|_∞ ≤ NEWTON_RTOL × (u_max Σ_k |B_k| row sums): the subproblem's terminal condition to
rounding of the largest change the bounded controls can make. With the box the iteration also
stops after a full Newton step that keeps the saturation pattern (g is quadratic on each
pattern, so that step is exact); every norm stops after NEWTON_MAX_ITER steps."""
STALL_RTOL = 1e-14
"""A Newton step that changes no control by more than STALL_RTOL × u_max (a few units of
rounding) ends the iteration: the multiplier is then as exact as the controls can show."""
_STEPS = {"box": 0.25 ** np.arange(5.0), "ball": 0.5 ** np.arange(10.0)}
"""The line search's trial steps (all evaluated at once, elementwise): the box's piecewise
quadratic g takes full steps near the optimum; the ball's curved projection needs finer ones."""
_ZONE_STEPS = 0.1 ** np.arange(0.0, 12.0, 1.0)
"""With a dead zone, down to 1e-11: where every control of some direction sits in the zone, J
is singular there and the regularised Newton step is enormous along it."""


class DeadZone(eqx.Module):
    """The dead zone κ (...) of the stage cost r_k(½|U|² + κ|U|_n) (module docstring), the norm
    n ("ball" or "box") it is taken in, and `u_scale` (...) km/s², the size of the controls
    that scales the Newton tolerance where no limit gives one (the current controls' peak)."""

    kappa: Array
    norm: str = eqx.field(static=True)
    u_scale: Array


def shrink(v, kappa, norm: str):
    """S_κ(v) for v (N, m, ...): box, sign(v)·max(|v| − κ, 0) per axis; ball,
    v·max(1 − κ/|v|, 0) per step."""
    if norm == "box":
        return jnp.sign(v) * jnp.maximum(jnp.abs(v) - kappa, 0.0)
    size = jnp.linalg.norm(v, axis=1, keepdims=True)
    return v * jnp.maximum(1.0 - kappa / jnp.maximum(size, 1e-300), 0.0)


def _size(U, norm: str):
    """Σ over axes of |U_k,i| (box) or |U_k| (ball): (N, ...)."""
    return jnp.abs(U).sum(axis=1) if norm == "box" else jnp.linalg.norm(U, axis=1)


class BoundedUpdate(eqx.Module):
    """The bounded subproblem's answer: controls (N, m, ...), multiplier ν (p, ...), whether
    the Newton iteration met its tolerance, and whether a separating direction proves the
    linearised terminal condition unreachable."""

    controls: Array
    multiplier: Array
    converged: Array
    infeasible: Array
    newton_iterations: Array


def project(v, u_max, norm: str, zone: DeadZone | None = None):
    """P_𝒰(v) for v (N, m, ...) and u_max (...); with a dead zone, P_𝒰(S_κ(v)) (`u_max`
    None: no limit)."""
    if zone is not None:
        v = shrink(v, zone.kappa, zone.norm)
    if u_max is None:
        return v
    return project_onto_limits(v, u_max, norm, axis=1)


def _Bt(B, nu):
    """B_kᵀν for every step: (N, m, ...) from B (N, p, m, ...) and ν (p, ...), as a broadcast
    product and sum (XLA fuses it into one pass over B, in either layout)."""
    return (B * nu[None, :, None]).sum(axis=1)


def _BU(B, U):
    """Σ_k B_kU_k (p, ...) from B (N, p, m, ...) and U (N, m, ...), fused the same way."""
    return (B * U[:, None]).sum(axis=(0, 2))


def _newton_matrix(B, v, u_max, norm: str, r_k, zone: DeadZone | None = None):
    """J = Σ_k B_k D_k B_kᵀ / r_k (p, p, ...), D_k ∈ ∂P_𝒰(v_k): box, D_k = diag(|v_k,i| <
    u_max); ball, D_k = I inside and (u_max/|v_k|)(I − v̂v̂ᵀ) outside, so that
    J = Σ_k c_k B_kB_kᵀ − Σ_k e_k w_kw_kᵀ with w_k = B_kv̂_k. One fused pass over B.
    With a dead zone κ, D_k ∈ ∂(P_𝒰∘S_κ)(v_k): box, diag(κ < |v_k,i| < κ + u_max); ball,
    0 in the zone, (1 − κ/|v|)I + (κ/|v|)v̂v̂ᵀ on the ramp, (u_max/|v|)(I − v̂v̂ᵀ) beyond."""
    kappa = 0.0 if zone is None else zone.kappa
    top = jnp.inf if u_max is None else kappa + u_max
    if norm == "box":
        if zone is None:
            d = (jnp.abs(v) < u_max).astype(B.dtype)
        else:
            d = ((jnp.abs(v) > kappa) & (jnp.abs(v) < top)).astype(B.dtype)
        return (B[:, :, None] * B[:, None] * d[:, None, None]).sum(axis=(0, 3)) / r_k
    size = jnp.maximum(jnp.linalg.norm(v, axis=1), 1e-300)  # (N, ...)
    outside = size > top
    if zone is None:
        c = jnp.where(outside, u_max / size, 1.0)
        e = jnp.where(outside, u_max / size, 0.0)
    else:
        ramp = (size > kappa) & ~outside
        beyond = 0.0 if u_max is None else u_max / size
        c = jnp.where(ramp, 1.0 - kappa / size, jnp.where(outside, beyond, 0.0))
        e = jnp.where(ramp, -kappa / size, jnp.where(outside, beyond, 0.0))
    w = (B * (v / size[:, None])[:, None]).sum(axis=2)  # (N, p, ...)
    BB = (B[:, :, None] * B[:, None] * c[:, None, None, None]).sum(axis=(0, 3))
    return (BB - (w[:, :, None] * w[:, None] * e[:, None, None]).sum(axis=0)) / r_k


def _same_box_pattern(v, w, u_max, zone: DeadZone | None = None):
    """Whether v and w (N, m, ...) saturate the same axes (box limits) and, with a dead zone,
    leave the same axes in it."""
    kappa = 0.0 if zone is None else zone.kappa
    top = jnp.inf if u_max is None else kappa + u_max
    same = (jnp.abs(v) >= top) == (jnp.abs(w) >= top)
    if zone is not None:
        same &= (jnp.abs(v) <= kappa) == (jnp.abs(w) <= kappa)
    return jnp.all(same, axis=(0, 1))


def _value(nu, c, v, U, r_k, zone: DeadZone | None = None):
    """g(ν) from v = B_kᵀν/r_k and U = P(v): νᵀc + r_k Σ_k (½|U_k|² − v_kᵀU_k), with a dead
    zone also + r_kκΣ_k|U_k|_n."""
    inner = jnp.sum(0.5 * U**2 - v * U, axis=(0, 1))
    if zone is not None:
        inner = inner + zone.kappa * _size(U, zone.norm).sum(axis=0)
    return (nu * c).sum(axis=0) + r_k * inner


def _dual(nu, B, c, r_k, u_max, norm, zone=None):
    """g(ν), U(ν), ∇g(ν) = c − Σ_k B_kU_k(ν) and v (see the module docstring)."""
    v = _Bt(B, nu) / r_k
    U = project(v, u_max, norm, zone)
    return _value(nu, c, v, U, r_k, zone), U, c - _BU(B, U), v


def _support(d, B, u_max, norm):
    """σ_S(d) = u_max Σ_k |B_kᵀd|_* (dual norm of 𝒰's): the largest dᵀΣB_kU_k over 𝒰."""
    w = _Bt(B, d)
    per_step = jnp.abs(w).sum(axis=1) if norm == "box" else jnp.linalg.norm(w, axis=1)
    return u_max * per_step.sum(axis=0)


class WarmStart(eqx.Module):
    """The multiplier that explains the current controls (`warm_start`), with Σ_free B_kB_kᵀ
    (p, p, ...) of its least-squares fit and the free pattern (N, m, ...) it was fitted on."""

    multiplier: Array
    matrix: Array
    free: Array


def warm_start(B, U, r_k, limits: ControlLimits | None,
               zone: DeadZone | None = None) -> WarmStart:
    """The multiplier that explains the current controls `U` (N, m, ...) on their unsaturated
    entries, ν = argmin Σ_free |B_kᵀν/r_k − U_k|²: at a fixed point of the outer iteration it is
    the bounded optimum's ν, so the Newton iteration starting there ends at once (the
    unbounded multiplier is far from it once bounds are active). With the box, Σ_free B_kB_kᵀ
    is also the Newton matrix r_k·J at that multiplier when its saturation pattern is U's, and
    `bounded_update` then uses it instead of forming J again.

    With a dead zone the free entries are the nonzero unsaturated ones and their v is
    U + κ·sign(U) (box) or U + κÛ (ball); for the ball a saturated step adds that v is
    parallel to U there, (I − ÛÛᵀ)B_kᵀν = 0 (a burn arc's direction fixes ν but for scale)."""
    if limits is None:
        free = jnp.ones(U.shape, bool)
    else:
        free = jnp.broadcast_to(~saturated(U, limits.u_max, limits.norm, axis=1), U.shape)
    target = U
    if zone is not None:
        if zone.norm == "box":
            free = free & (U != 0)
            target = U + zone.kappa * jnp.sign(U)
        else:
            size = jnp.linalg.norm(U, axis=1, keepdims=True)
            unit = U / jnp.maximum(size, 1e-300)
            free = free & (size > 0)
            target = U + zone.kappa * unit
    weight = free.astype(U.dtype)
    if zone is not None and zone.norm == "ball" and limits is not None:
        # The burns' few free steps fix ν's scale, the many saturated steps only its
        # direction: the free steps' equations are held (weight 1e8) and the rest fitted.
        weight = weight * 1e8
    M = (B[:, :, None] * B[:, None] * weight[:, None, None]).sum(axis=(0, 3))
    if zone is not None and zone.norm == "ball" and limits is not None:
        on = (~free[:, :1] & (jnp.linalg.norm(U, axis=1, keepdims=True) > 0)).astype(U.dtype)
        BB = (B[:, :, None] * B[:, None] * on[:, None, None]).sum(axis=(0, 3))
        w = (B * (unit * on)[:, None]).sum(axis=2)  # (N, p, ...): B_kÛ_k on saturated steps
        M = M + BB - (w[:, :, None] * w[:, None]).sum(axis=0)
    rhs = r_k * _BU(B, target * weight)
    p = B.shape[1]
    eye = jnp.eye(p).reshape((p, p) + (1,) * (M.ndim - 2))
    ridge = (1e-12 * (B**2).sum(axis=(0, 2)) + 1e-300)[:, None] * eye
    return WarmStart(multiplier=_solve(M + ridge, rhs), matrix=M, free=free)


def bounded_update(B, c, r_k, limits: ControlLimits | None, *starts,
                   warm: WarmStart | None = None, zone: DeadZone | None = None,
                   max_iter: int = NEWTON_MAX_ITER) -> BoundedUpdate:
    """Solve the bounded subproblem (module docstring) from the best of the multipliers
    `starts` and `warm.multiplier` (each (p, ...); the one with the largest dual value g, per
    scenario):
    `B` (N, p, m, ...) sensitivities, `c` (p, ...) the linearised terminal condition,
    `r_k` (...) the control weight r·Δt, `limits.u_max` (...) km/s².

    With a dead zone `zone` (module docstring) `limits` may be None (no limit). `max_iter`:
    the Newton iteration's budget.

    Per Newton iteration B is read three times (J, the step's B_kᵀd, ∇g at the new point):
    the line search is elementwise, since v(ν + t·d) = v(ν) + t·B_kᵀd/r_k."""
    if limits is None:
        u_max, norm = None, zone.norm
    else:
        u_max, norm = limits.u_max, limits.norm
    p = B.shape[1]
    batch = c.shape[1:]
    u_size = zone.u_scale if u_max is None else u_max  # the controls' scale, km/s²
    scale = u_size * jnp.abs(B).sum(axis=(0, 2))  # (p, ...): largest |ΣB_kU_k| per component
    tol = NEWTON_RTOL * jnp.maximum(scale, 1e-300)
    eye = jnp.eye(p).reshape((p, p) + (1,) * len(batch))
    # Regulariser (J is singular when every control of some direction is saturated): 1e-12 of
    # the unbounded Hessian's diagonal, per component. The terminal components differ in unit
    # and size by orders of magnitude (km against km/s), so one multiple of the identity would
    # bias the small components' step; a diagonal in their own scale does not.
    mu = 1e-12 * (B**2).sum(axis=(0, 2)) / r_k + 1e-300  # (p, ...)
    if zone is not None and norm == "ball":
        # With a dead zone the ball's J is 1/r_k-sized only along the burns' directions; across
        # them (and on saturated steps) it is u/Δt-sized, with u ~ u_scale = ε·u_scale/r_k·Δt:
        # the regulariser is taken on that scale, or it would swamp those directions.
        mu = mu * (zone.u_scale / zone.kappa)

    def residual(grad):
        return jnp.max(jnp.abs(grad) / tol, axis=0)

    def done_of(grad):
        return residual(grad) <= 1.0

    starts = starts + ((warm.multiplier,) if warm is not None else ())
    value0, U0, grad0, v0 = _dual(starts[0], B, c, r_k, u_max, norm, zone)
    nu0 = starts[0]
    better = jnp.ones(value0.shape, bool)  # a lone start (the warm one alone) is the best
    for other in starts[1:]:
        value1, U1, grad1, v1 = _dual(other, B, c, r_k, u_max, norm, zone)
        better = value1 > value0
        nu0, value0, U0, grad0, v0 = (jnp.where(_expand(better, a), b, a) for a, b in (
            (nu0, other), (value0, value1), (U0, U1), (grad0, grad1), (v0, v1)))
    # Box: the first Newton matrix is the warm start's when every scenario starts from it
    # (the last start: `better` is its comparison) with its saturation pattern (at the outer
    # fixed point, the usual case).
    reuse = None
    if warm is not None and norm == "box":
        if zone is None:
            pattern = jnp.abs(v0) < u_max
        else:
            top = jnp.inf if u_max is None else zone.kappa + u_max
            pattern = (jnp.abs(v0) > zone.kappa) & (jnp.abs(v0) < top)
        reuse = jnp.all(better) & jnp.all(pattern == warm.free)

    trial = jnp.asarray(_STEPS[norm] if zone is None else _ZONE_STEPS)  # (NumPy constants:
    # importing starts no backend)
    steps = trial.reshape((-1,) + (1,) * len(batch))

    def running(carry):
        i, _, _, _, _, _, done = carry
        return jnp.any(~done) & (i < max_iter)

    def body(carry):
        i, nu, value, U, grad, v, done = carry
        if reuse is None:
            J = _newton_matrix(B, v, u_max, norm, r_k, zone)
        else:  # the warm start's matrix where it is this iterate's (module docstring)
            J = jax.lax.cond(reuse & (i == 0), lambda: warm.matrix / r_k,
                             lambda: _newton_matrix(B, v, u_max, norm, r_k, zone))
        step = _solve(J + mu[:, None] * eye, grad)
        dv = _Bt(B, step) / r_k
        full_nu, full_v = nu + step, v + dv
        full_U = project(full_v, u_max, norm, zone)
        full_grad = c - _BU(B, full_U)
        # The full step is taken when it halves the scaled residual |∇g|/tol (the semismooth
        # Newton's own merit; near the optimum the change in g is below the rounding of g
        # itself, so a test on g alone accepts or refuses steps at random there). Otherwise
        # the largest trial step that passes Armijo on g; none passing: the iteration stops
        # there. The trials are evaluated only when some scenario needs them.
        full = residual(full_grad) <= 0.5 * residual(grad)

        def full_steps():
            new = (full_nu, _value(full_nu, c, full_v, full_U, r_k, zone), full_U, full_grad,
                   full_v)
            return new, jnp.zeros(full.shape, jnp.int32), full

        def searched():
            trial_v = v[None] + trial.reshape((-1,) + (1,) * v.ndim) * dv[None]
            trial_nu = nu[None] + trial.reshape((-1,) + (1,) * nu.ndim) * step[None]
            trial_U = jax.vmap(lambda tv: project(tv, u_max, norm, zone))(trial_v)  # m: axis 1
            trial_value = jax.vmap(lambda n, tv, tu: _value(n, c, tv, tu, r_k, zone))(
                trial_nu, trial_v, trial_U)
            slope = (grad * step).sum(axis=0)
            ok = trial_value >= value[None] + 1e-4 * steps * slope
            if zone is not None:
                # With a dead zone g is the sum of terms of size Δv whose differences near the
                # optimum are below its rounding (ε small): a step that cuts the scaled
                # residual by a tenth passes too (looked at only where no step passed
                # Armijo: it reads B once per trial).
                def by_residual():
                    trial_grad = c[None] - jax.vmap(lambda tu: _BU(B, tu))(trial_U)
                    return ok | (jnp.max(jnp.abs(trial_grad) / tol[None], axis=1)
                                 <= 0.9 * residual(grad)[None])

                ok = jax.lax.cond(jnp.all(full | jnp.any(ok, axis=0)), lambda: ok, by_residual)
            pick = jnp.where(full, 0, jnp.argmax(ok, axis=0)).astype(jnp.int32)
            # The chosen step per scenario, applied afresh (an elementwise pass; cheaper than
            # gathering the chosen trial out of the (T, N, m, ...) trial arrays).
            chosen = trial[pick]
            new_nu, new_v = nu + chosen * step, v + chosen * dv
            new_U = project(new_v, u_max, norm, zone)
            new_value = (jax.nn.one_hot(pick, trial.shape[0], axis=0, dtype=value.dtype)
                         * trial_value).sum(axis=0)
            new_grad = jnp.where(full, full_grad, c - _BU(B, new_U))
            return (new_nu, new_value, new_U, new_grad, new_v), pick, full | jnp.any(ok, axis=0)

        new, pick, accept = jax.lax.cond(jnp.all(full), full_steps, searched)
        keep = (nu, value, U, grad, v)
        frozen = done | ~accept
        # Box: g is piecewise quadratic, so a full Newton step that leaves the saturation
        # pattern as it was is the exact maximiser (to rounding); more steps would only chase
        # rounding. (Not so for the ball, whose projection is curved: it runs to `tol`.)
        exact = ((pick == 0) & accept & _same_box_pattern(v, new[4], u_max, zone)
                 if norm == "box" else False)
        # Either norm: an accepted step that moved no control by more than rounding of u_max
        # leaves nothing for further steps to do but chase rounding.
        stalled = accept & (jnp.max(jnp.abs(new[2] - U), axis=(0, 1)) <= STALL_RTOL * u_size)
        nu, value, U, grad, v = jax.tree.map(
            lambda n, o: jnp.where(_expand(frozen, n), o, n), new, keep)
        return (i + 1, nu, value, U, grad, v,
                done | done_of(grad) | ~accept | exact | stalled)

    init = (jnp.asarray(0), nu0, value0, U0, grad0, v0, done_of(grad0))
    i, nu, _, U, grad, _, _ = jax.lax.while_loop(running, body, init)
    converged = done_of(grad)
    size = jnp.linalg.norm(nu, axis=0)
    d = nu / jnp.maximum(size, 1e-300)
    lhs = (d * c).sum(axis=0)
    # The certificate is looked for only where the iteration did not converge.
    if u_max is None:  # no limit: every terminal condition is reachable
        return BoundedUpdate(controls=U, multiplier=nu, converged=converged,
                             infeasible=jnp.zeros(converged.shape, bool), newton_iterations=i)
    infeasible = jax.lax.cond(
        jnp.all(converged), lambda: jnp.zeros(converged.shape, bool),
        lambda: ~converged & (lhs > _support(d, B, u_max, norm) * (1 + 1e-9)))
    return BoundedUpdate(controls=U, multiplier=nu, converged=converged, infeasible=infeasible,
                         newton_iterations=i)


def _expand(flag, like):
    """`flag` (...) broadcast against `like` (leading axes, then the same trailing batch)."""
    return flag.reshape((1,) * (like.ndim - flag.ndim) + flag.shape)


def _solve(J, rhs):
    """J⁻¹rhs for J (p, p, ...) and rhs (p, ...)."""
    if J.ndim == 2:
        return jnp.linalg.solve(J, rhs)
    Jb = jnp.moveaxis(J.reshape(J.shape[:2] + (-1,)), -1, 0)
    rb = jnp.moveaxis(rhs.reshape(rhs.shape[:1] + (-1,)), -1, 0)
    out = jnp.linalg.solve(Jb, rb[..., None])[..., 0]
    return jnp.moveaxis(out, 0, -1).reshape(rhs.shape)
