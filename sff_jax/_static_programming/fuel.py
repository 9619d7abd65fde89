"""The minimum-fuel update of MPSP and G-MPSP (docs/fuel.md): Δv = Σ_k Δt|U_k|_n, exactly.

One iteration linearises the terminal output, Y_N ≈ Y_N⁰ + Σ B_k(U_k − U_k⁰), as the energy
update does (thesis eq. MPSP_CNTRL), and takes the control history of least Δv that meets the
linearised terminal condition:

    min Σ_k Δt|U_k|_n   subject to   Σ_k B_k U_k = c,   U_k ∈ 𝒰 (with `[limits]`),

|·|_n the ball's 2-norm (one steerable thruster) or the box's 1-norm (a thruster pair per Hill
axis). That is a linear (box) or second-order-cone (ball) program whose solution is not unique
in general and jumps with B: an outer iteration that took it exactly would chatter between
neighbouring burn steps. Instead the update solves the regularised subproblem

    min Σ_k Δt(|U_k|_n + ½ε|U_k|²)   subject to the same,

whose solution is unique and continuous in B: it is the bounded subproblem of
`sff_jax._static_programming.bounds` with weight r_k = εΔt and dead zone κ = 1/ε, per step
U_k(ν) = P_𝒰(S_κ(B_kᵀν/r_k)) (a dead zone, a ramp of slope 1, a saturation), and λ = ν has
p = 6 components: one semismooth Newton root find over the sums the energy kernels form.

**Exactness.** For a fixed ε the regularised optimum Δv_ε exceeds the fuel optimum Δv* by at
most ½ε Σ_k Δt|U_k*|² ≤ ½ε·max_k|U_k*|·Δv* (compare both optima in the regularised cost), so
ε·u_ref = `FINAL_EPS` = 1e-10, u_ref the limit u_max or the controls' peak, bounds the
relative Δv error by 5e-11. For the box (a linear program) regularisation is moreover exact
once ε is small enough (Mangasarian & Meyer, 1979; Friedlander & Tseng, 2007): the
regularised optimum is then a vertex of the fuel problem itself, with at most p components
strictly inside their bounds, fixed by the p terminal equations. At a fixed point of the
outer iteration the controls satisfy the KKT conditions of the discrete fuel problem
Σ_k Δt(|U_k|_n + ½ε|U_k|²) → min subject to Y_N(U) = X*(t_f), U ∈ 𝒰.

**Continuation.** The dual function at ε = FINAL_EPS/u_ref is flat where every step coasts and
steep on the burns; Newton from far away cannot cross that. So each update first tries the
final ε from the multiplier that explains the current controls (at the outer fixed point it
is the answer) and, where that does not converge, runs the continuation ε·u_ref = 1, 1e-2, …,
FINAL_EPS, each level warm-started from the last (ν tends to the fuel problem's multiplier as
ε → 0, so it barely moves between levels).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._common.custom_types import Array
from sff_jax._scenario.params import ControlLimits, ScenarioParams
from sff_jax._static_programming.bounds import (
    NEWTON_MAX_ITER,
    DeadZone,
    _expand,
    _size,
    bounded_update,
    warm_start,
)

FINAL_EPS = 1e-6
"""ε·u_ref of the regularised subproblem the update solves (module docstring: the relative Δv
error is at most half of it times max|U*|/u_ref)."""
LEVELS = 10.0 ** -np.arange(0.0, 7.0, 1.0)
"""ε·u_ref of the continuation's levels, ending at FINAL_EPS."""
LEVEL_RTOL = 1e-8
"""A level is solved when |c − Σ_k B_kU_k| ≤ LEVEL_RTOL × u_ref Σ_k|B_k| per component."""
FAST_ITERATIONS = 8
"""Newton budget of the attempt at the final ε from the current controls' multiplier: near the
fixed point it converges in a few steps; otherwise the continuation takes over."""
STEP_RTOL = 1e-12
"""The active-set step's terminal residual, in the units of LEVEL_RTOL."""
DUAL_RTOL = 1e-10
"""The active-set step's tolerance on q_k = |B_kᵀν|_*/Δt against 1 (`_active_set_step`)."""


class FuelRule(eqx.Module):
    """The fuel objective as the update sees it, passed down the iteration where the energy
    update takes its limits: the limits (or None), the control step Δt (...) s, and the norm."""

    limits: ControlLimits | None
    dt: Array
    norm: str = eqx.field(static=True)


def update_rule(params: ScenarioParams):
    """What the MPSP/G-MPSP update takes besides B, U and dY: the scenario's limits (energy),
    or its `FuelRule` (fuel)."""
    if not params.objective.fuel:
        return params.limits
    return FuelRule(limits=params.limits, dt=params.dt, norm=params.objective.norm)


def _peak(U, norm: str):
    """The largest |U_k,i| (box) or |U_k| (ball) of U (N, m, ...): (...)."""
    size = jnp.abs(U).max(axis=1) if norm == "box" else jnp.linalg.norm(U, axis=1)
    return size.max(axis=0)


def fuel_update(B, c, rule: FuelRule, U, nu_energy):
    """The minimum-fuel update (module docstring): controls (N, m, ...) and whether the
    linearised terminal condition is proven unreachable within the limits (...).

    `B` (N, p, m, ...) sensitivities, `c` (p, ...) = Σ_k B_kU_k − dY the linearised terminal
    condition, `U` (N, m, ...) the current controls, `nu_energy` (p, ...) the energy update's
    multiplier for weight 1 (ν of ½Σ|U_k|²: U_k = B_kᵀν), a start for the first level."""
    norm, limits = rule.norm, rule.limits
    if limits is not None:
        u_ref = jnp.broadcast_to(limits.u_max, c.shape[1:])
    else:
        energy = jnp.einsum("kpm...,p...->km...", B, nu_energy)
        u_ref = jnp.maximum(_peak(U, norm), _peak(energy, norm))
        u_ref = jnp.where(u_ref > 0, u_ref, 1.0)

    scale = u_ref * jnp.abs(B).sum(axis=(0, 2))  # (p, ...): as the Newton tolerance's

    def solve(eps_scaled, *starts, warm=False, max_iter=NEWTON_MAX_ITER):
        eps = eps_scaled / u_ref
        r_k = eps * rule.dt
        zone = DeadZone(kappa=1.0 / eps, norm=norm, u_scale=u_ref)
        w = warm_start(B, U, r_k, limits, zone) if warm else None
        out = bounded_update(B, c, r_k, limits, *starts, warm=w, zone=zone, max_iter=max_iter)
        out = eqx.tree_at(lambda o: o.newton_iterations, out,
                          jnp.broadcast_to(out.newton_iterations, c.shape[1:]))
        # A level counts as solved when its terminal residual is within LEVEL_RTOL: below
        # that the rounding of v − κ (module docstring) decides, and `_finish` takes over.
        residual = jnp.max(jnp.abs(c - (B * out.controls[:, None]).sum(axis=(0, 2))) / scale,
                           axis=0)
        return eqx.tree_at(lambda o: o.converged, out, residual <= LEVEL_RTOL)

    def newton():
        return _newton_path(solve, B, c, U, rule, nu_energy, u_ref)

    step, ok = _active_set_step(B, c, U, rule, u_ref, scale)
    # Per scenario: the active-set step where it holds, the Newton path elsewhere (run only
    # when some scenario needs it).
    out, infeasible = jax.lax.cond(jnp.all(ok), lambda: (step, jnp.zeros(ok.shape, bool)),
                                   newton)
    return jnp.where(_expand(ok, step), step, out), infeasible & ~ok


def _active_set_step(B, c, U, rule: FuelRule, u_ref, scale):
    """The update at (or near) the outer fixed point, without a Newton iteration: the
    multiplier ν that explains the current controls (`warm_start` at the final ε), the thrust
    directions (signs) it gives the burning steps, their magnitudes re-solved from the
    terminal condition (`_finish`), and a check that ν, controls and pattern meet the
    subproblem's optimality conditions: q_k = |B_kᵀν|_*/Δt ≤ 1 where a step coasts, ≥ 1 where
    it saturates, 1 (to ε·u_ref) where it burns below the limit, and the terminal residual
    within STEP_RTOL. **Returns:** (controls, where it holds)."""
    norm, limits = rule.norm, rule.limits
    eps = FINAL_EPS / u_ref
    r_k = eps * rule.dt
    zone = DeadZone(kappa=1.0 / eps, norm=norm, u_scale=u_ref)
    nu = warm_start(B, U, r_k, limits, zone).multiplier
    Bt = (B * nu[None, :, None]).sum(axis=1)  # (N, m, ...)
    u_max = None if limits is None else limits.u_max
    if norm == "box":
        q, size, direction = jnp.abs(Bt) / rule.dt, jnp.abs(U), jnp.sign(Bt)
    else:
        q = jnp.linalg.norm(Bt, axis=1, keepdims=True) / rule.dt
        size = jnp.linalg.norm(U, axis=1, keepdims=True)
        direction = Bt / jnp.maximum(q * rule.dt, 1e-300)
    burning = size > 0
    on = jnp.zeros(size.shape, bool) if u_max is None else size >= u_max * (1 - 1e-12)
    free = burning & ~on
    U_dir = jnp.where(on, (0.0 if u_max is None else u_max) * direction,
                      jnp.where(free, size * direction, 0.0))
    U_new, finished = _finish(B, c, U_dir, limits, norm)
    holds = jnp.where(~burning, q <= 1 + DUAL_RTOL, True)
    holds &= jnp.where(on, q >= 1 - DUAL_RTOL, True)
    holds &= jnp.where(free, jnp.abs(q - 1) <= 2 * FINAL_EPS + DUAL_RTOL, True)
    residual = jnp.max(jnp.abs(c - (B * U_new[:, None]).sum(axis=(0, 2))) / scale, axis=0)
    ok = jnp.all(holds, axis=(0, 1)) & finished & (residual <= STEP_RTOL)
    return U_new, ok


def _newton_path(solve, B, c, U, rule, nu_energy, u_ref):
    """The regularised subproblem by semismooth Newton: the final ε from the current controls'
    multiplier, else the continuation; then `_finish`. **Returns:** (controls, infeasible)."""
    norm, limits = rule.norm, rule.limits
    final = solve(FINAL_EPS, warm=True, max_iter=FAST_ITERATIONS)

    def continuation():
        # The first level starts from the energy multiplier scaled so that the largest
        # |B_kᵀν|_*/Δt (the dual norm, which the fuel problem's multiplier holds at 1 on its
        # burns) is 2: the peak control is then u_ref, the rest of the profile in the zone.
        energy = jnp.einsum("kpm...,p...->km...", B, nu_energy)
        peak = _peak(energy, norm)
        start = nu_energy * (2.0 * rule.dt / jnp.where(peak > 0, peak, 1.0))
        first = solve(LEVELS[0], start, warm=True)

        def level(best, eps_scaled):
            out = solve(eps_scaled, best.multiplier)
            kept = jax.tree.map(lambda a, b: jnp.where(_expand(out.converged, a), a, b), out,
                                best)
            return kept, out.infeasible

        best, infeasible = jax.lax.scan(level, first, jnp.asarray(LEVELS[1:]))
        best = eqx.tree_at(lambda b: b.infeasible, best, infeasible[-1] & ~best.converged)
        # Per scenario: the fast attempt where it converged, the continuation elsewhere.
        return jax.tree.map(lambda a, b: jnp.where(_expand(final.converged, a), a, b), final,
                            best)

    out = jax.lax.cond(jnp.all(final.converged), lambda: final, continuation)
    return _finish(B, c, out.controls, limits, norm)[0], out.infeasible


def _finish(B, c, U, limits, norm: str):
    """The exact finish (module docstring) of the regularised solution `U` (N, m, ...): its
    pattern (which components or steps coast, which saturate) and, for the ball, its thrust
    directions Û_k are exact already, but its free magnitudes are v − κ·(sign or Û) with the
    rounding of two numbers of size κ = 1/ε. Here the free values solve the terminal condition
    on their own, Σ_free a_j w_j = c − Σ_saturated B_kU_k in least squares (w_j the free columns
    B_k,i of the box, the free steps' B_kÛ_k of the ball; a pseudo-inverse of the p×p Gram
    matrix in row-scaled units); kept where that keeps every sign and bound and leaves a
    smaller terminal residual, else the regularised solution stands."""
    B.shape[1]
    if norm == "box":
        on = U != 0
        if limits is not None:
            on = on & (jnp.abs(U) < limits.u_max * (1 - 1e-12))
        unit = jnp.ones_like(U)
        cols = B * on[:, None]  # (N, p, m, ...): one column per free component
        size = U
    else:
        size = jnp.linalg.norm(U, axis=1)  # (N, ...)
        on = size > 0
        if limits is not None:
            on = on & (size < limits.u_max * (1 - 1e-12))
        unit = U / jnp.maximum(size, 1e-300)[:, None]
        cols = ((B * unit[:, None]).sum(axis=2) * on[:, None])[:, :, None]  # (N, p, 1, ...)
    fixed = jnp.where(on[:, None] if norm == "ball" else on, 0.0, U)
    rest = c - (B * fixed[:, None]).sum(axis=(0, 2))
    row = jnp.sqrt((B**2).sum(axis=(0, 2))) + 1e-300  # (p, ...): per-component scale
    scaled = cols / row[None, :, None]
    gram = (scaled[:, :, None] * scaled[:, None]).sum(axis=(0, 3))  # (p, p, ...)
    lam = _pinv_solve(gram, rest / row)
    a = (scaled * lam[None, :, None]).sum(axis=1)  # (N, m or 1, ...)
    if norm == "box":
        polished = jnp.where(on, a, U)
        keeps = jnp.all(jnp.where(on, a * size > 0, True), axis=(0, 1))
    else:
        a = a[:, 0]
        polished = jnp.where(on[:, None], a[:, None] * unit, U)
        keeps = jnp.all(jnp.where(on, a > 0, True), axis=0)
    if limits is not None:
        keeps &= jnp.all(_size(polished, "box" if norm == "box" else "ball") <= (
            limits.u_max * (3 if norm == "box" else 1)), axis=0)
        if norm == "box":
            keeps &= jnp.all(jnp.abs(polished) <= limits.u_max, axis=(0, 1))

    def residual(V):
        return jnp.max(jnp.abs(c - (B * V[:, None]).sum(axis=(0, 2))) / row, axis=0)

    better = keeps & (residual(polished) <= residual(U))
    return jnp.where(_expand(better, U), polished, U), better


def _pinv_solve(M, rhs):
    """M⁺rhs for symmetric positive semi-definite M (p, p, ...) and rhs (p, ...): eigenvalues
    below 1e-12 of the largest are dropped."""
    p = M.shape[0]
    Mb = jnp.moveaxis(M.reshape(p, p, -1), -1, 0)
    rb = jnp.moveaxis(rhs.reshape(p, -1), -1, 0)
    w, V = jnp.linalg.eigh(Mb)
    keep = w > 1e-12 * w[:, -1:]
    coef = jnp.einsum("gji,gj->gi", V, rb) * jnp.where(keep, 1.0 / jnp.where(keep, w, 1.0), 0.0)
    out = jnp.einsum("gji,gi->gj", V, coef)
    return jnp.moveaxis(out, 0, -1).reshape(rhs.shape)


def fuel_metric(U, dt, norm: str):
    """Δv Σ_k Δt|U_k|_n of U (N, m, ...) in the objective's norm, km/s: (...)."""
    return _size(U, norm).sum(axis=0) * dt

