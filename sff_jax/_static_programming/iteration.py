"""What MPSP (ch. 6) and G-MPSP (ch. 7) share: the closed-form update and the iteration driver.

Both linearise the terminal output about the current control history, dY_N ≈ Σ B_k dU_k, and
take the control history of least weighted norm that meets the linearised constraint
(thesis eq. MPSP_CNTRL): U_k = R_k⁻¹B_kᵀA_λ⁻¹(dY_N − b_λ), A_λ = −Σ B_kR_k⁻¹B_kᵀ,
b_λ = Σ B_kU_k⁰. They differ only in how the sensitivities B_k are computed.

At a fixed point, dY_N = 0 and U_k = R_k⁻¹B_kᵀν: exactly the KKT conditions of
min ½ΣU_kᵀR_kU_k subject to Y_N(U) = Y*, so a converged MPSP solve is a stationary point of the
same problem an NLP solver sees.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common import small_linalg as small_linalg
from sff_jax._common.custom_types import Array, Float
from sff_jax._common.status import Status
from sff_jax._scenario.params import ControlLimits
from sff_jax._scenario.relative_orbit import separation_error_pct
from sff_jax._static_programming.bounds import bounded_update, warm_start
from sff_jax._static_programming.fuel import FuelRule, fuel_update

COND_LIMIT = 1e14
"""Condition number of A_λ beyond which the update is refused (status FAILED)."""
INFEASIBLE_STREAK = 2
"""Consecutive updates whose bounded subproblem is proven infeasible before the iteration
stops `infeasible` (one such update can come from a linearisation far from the optimum)."""


class IterationOptions(eqx.Module):
    """Stopping rules (all must hold): |position part of dY| ≤ `pos_tol_km`, |velocity part|
    ≤ `vel_tol_km_s`, |%ρ_e| ≤ `rho_tol_pct` (dropped for a target with ρ_d = 0, where %ρ_e is
    undefined), and the last update changed the controls by
    ≤ `du_tol` relative (max-norm), so the returned history is the converged one."""

    max_iter: int = eqx.field(static=True, default=30)
    pos_tol_km: float = eqx.field(static=True, default=1e-9)
    vel_tol_km_s: float = eqx.field(static=True, default=1e-12)
    rho_tol_pct: float = eqx.field(static=True, default=1e-6)
    du_tol: float = eqx.field(static=True, default=1e-8)


def closed_form_update(B: Float[Array, "N p m"], U: Float[Array, "N m"], dY: Float[Array, " p"],
                       r_k: Array, limits: ControlLimits | None = None) -> tuple:
    """One MPSP/G-MPSP update (thesis eq. MPSP_CNTRL) with R_k = r_k·I; with `limits`, the
    bounded subproblem of `sff_jax._static_programming.bounds`, from the unbounded multiplier.

    **Returns:** the new controls (N, m), cond₁(A_λ) (1-norm condition number) and whether the
    bounded subproblem was proven infeasible (False without limits).
    """
    A_acc = jnp.einsum("kpm,kqm->pq", B, B)
    b_lam = jnp.einsum("kpm,km->p", B, U)
    nu, cond = small_linalg.solve_and_cond1(-A_acc / r_k, dY - b_lam)
    return _controls(B, dY, r_k, b_lam, nu, cond, limits, U)


def _controls(B, dY, r_k, b_acc, nu, cond, limits, U=None):
    """U = R⁻¹Bᵀν (unbounded), or the bounded subproblem from the better of ν and the
    multiplier of the current controls `U` (`bounds.warm_start`), or with a `FuelRule` in
    place of the limits the minimum-fuel update (`sff_jax._static_programming.fuel`); either
    layout."""
    if isinstance(limits, FuelRule):
        U_new, infeasible = fuel_update(B, b_acc - dY, limits, U, nu / r_k)
        return U_new, cond, infeasible
    if limits is None:
        U_new = jnp.einsum("kpm...,p...->km...", B, nu) / r_k
        return U_new, cond, jnp.zeros(cond.shape, dtype=bool)
    warm = None if U is None else warm_start(B, U, r_k, limits)
    sub = bounded_update(B, b_acc - dY, r_k, limits, nu, warm=warm)
    return sub.controls, cond, sub.infeasible


def multipliers_last(dY, r_k, A_acc, b_acc):
    """ν (p, G) of eq. MPSP_CNTRL, A_λν = dY − b with A_λ = −A/r_k, and cond₁(A_λ) (G,)."""
    A_lam = jnp.moveaxis(-A_acc / r_k, -1, 0)  # (G, p, p)
    rhs = jnp.moveaxis(dY - b_acc, -1, 0)
    nu, cond = jax.vmap(small_linalg.solve_and_cond1)(A_lam, rhs)
    return jnp.moveaxis(nu, 0, -1), cond


def closed_form_update_last(B, dY, r_k, A_acc, b_acc, limits: ControlLimits | None = None,
                            U=None):
    """The closed-form update (thesis eq. MPSP_CNTRL) from the accumulated sums, batch last;
    with `limits` (`u_max` (G,)), the bounded subproblem from the unbounded multiplier.

    `B` (N, p, m, G) sensitivities, `dY` (p, G), `r_k` (G,), `A_acc` (p, p, G) = Σ_k B_kB_kᵀ,
    `b_acc` (p, G) = Σ_k B_kU_k, `U` (N, m, G) the current controls (with limits: a warm
    start). **Returns:** U_new (N, m, G), cond₁(A_λ) (G,), infeasible (G,).
    """
    nu, cond = multipliers_last(dY, r_k, A_acc, b_acc)
    return _controls(B, dY, r_k, b_acc, nu, cond, limits, U)


class IterationResult(eqx.Module):
    controls: Array
    model_states: Array
    status: Array
    iterations: Array
    history: dict


HISTORY_COMPONENTS = ("dY_x_km", "dY_xdot_km_s", "dY_y_km", "dY_ydot_km_s", "dY_z_km",
                      "dY_zdot_km_s")
"""History keys of the terminal error's six components Y(U) − X*(t_f) on the solver's model
(Hill order), per iteration: the thesis' iteration-wise table (label table:1)."""
HISTORY_KEYS = ("dY_pos_km", "dY_vel_km_s", "rho_error_pct", "effort", *HISTORY_COMPONENTS)
"""Every key of an iterative solve's `history` (arrays (max_iter + 1, *batch); iteration 0 is
the guess, NaN after the last update): |dY| of position (km) and velocity (km/s), %ρ_e, the
effort (km²/s³) and the six components of dY."""


def iterate(U0: Float[Array, "N m ..."], evaluate: Callable, update: Callable,
            target: Float[Array, "p ..."], dt: Array, options: IterationOptions,
            unrolled: bool = False) -> IterationResult:
    """Run the MPSP iteration from the guess `U0`.

    `evaluate(U) -> (model states, Y_N (p,))` simulates the method's model;
    `update(U, model_states, dY) -> (U_new (N, m), cond(A_λ), infeasible)` is the method's
    sensitivities followed by `closed_form_update` (infeasible: the bounded subproblem was
    proven unreachable; `INFEASIBLE_STREAK` such updates in a row end the solve
    `infeasible`). History (length `max_iter` + 1, entry 0
    the guess, NaN past the last iterate): `dY_pos_km`, `dY_vel_km_s`, `rho_error_pct`,
    `effort` (∫|U|²dt) of each evaluated iterate.

    Every array may carry trailing batch axes G (one scenario: none): then `U0` is (N, m, G),
    `target` and Y_N (p, G), `dt` and cond (G,), the history (max_iter + 1, G), and each
    scenario stops on its own rules (its carry frozen once it is done, as `vmap` of this
    function would do) while the loop runs until every scenario is done. This is how the
    batch-last MPSP kernels run the whole iteration on a chunk of scenarios
    (`sff_jax._static_programming.batch_last.batched_iterations`).

    `unrolled=True` runs the same body as a `lax.scan` of exactly `max_iter` + 1 steps, each
    scenario's carry frozen once it is done: the same stopping rules, statuses and history as
    the `while_loop`, in a form reverse mode differentiates (the unrolled adjoint).

    The loop's first pass evaluates the guess (its update is skipped by a `lax.cond` on a
    scalar flag), so the compiled program holds one copy of `evaluate`; under a plain `vmap`
    of the one-scenario loop the flag is batched with the rest of the carry and that pass
    also computes one update it throws away.
    """
    n_hist = options.max_iter + 1
    batch = U0.shape[2:]
    nan = jnp.full((n_hist, *batch), jnp.nan)
    slots = jnp.arange(n_hist).reshape((n_hist,) + (1,) * len(batch))

    def norm(v):  # over the leading (component) axis
        return jnp.linalg.norm(v, axis=0)

    def rho_pct(Y):
        return separation_error_pct(Y[0::2], target[0::2])

    rendezvous = norm(target[0::2]) == 0  # %ρ_e undefined: the position tolerance decides

    def record(hist, i, dY, Y, U):
        new = {"dY_pos_km": norm(dY[0::2]), "dY_vel_km_s": norm(dY[1::2]),
               "rho_error_pct": rho_pct(Y), "effort": jnp.sum(U**2, axis=(0, 1)) * dt}
        new |= {key: dY[j] for j, key in enumerate(HISTORY_COMPONENTS)}
        return {k: jnp.where(slots == i, new[k], hist[k]) for k in hist}

    # The guess is evaluated by the loop's first pass (`first`: no update before it), so the
    # program holds one copy of `evaluate` (a whole rollout of the map) instead of two.
    states_like, Y_like = jax.eval_shape(evaluate, U0)
    hist0 = {k: nan for k in HISTORY_KEYS}

    def converged(dY, Y, du):
        return ((norm(dY[0::2]) <= options.pos_tol_km)
                & (norm(dY[1::2]) <= options.vel_tol_km_s)
                & (rendezvous | (jnp.abs(rho_pct(Y)) <= options.rho_tol_pct))
                & (du <= options.du_tol))

    def running(carry):
        _, _, _, _, i, done, _, _, _ = carry
        return (~done) & (i < options.max_iter)

    def body(carry, first):
        U, states, Y, du, i, _, status, hist, streak = carry

        def updated(_):
            U_new, cond_num, infeasible = update(U, states, Y - target)
            bad = ~(cond_num < COND_LIMIT) | ~jnp.all(jnp.isfinite(U_new), axis=(0, 1))
            return jnp.where(bad, U, U_new), bad, infeasible.astype(bool)

        def guess(_):
            no = jnp.zeros(batch, dtype=bool)
            return U, no, no

        U_new, bad_update, infeasible = jax.lax.cond(first, guess, updated, None)
        streak = jnp.where(infeasible, streak + 1, 0)
        states_new, Y_new = evaluate(U_new)
        diverged = ~jnp.all(jnp.isfinite(Y_new), axis=0) & ~first
        du_new = jnp.where(first, jnp.inf,
                           jnp.max(jnp.abs(U_new - U), axis=(0, 1))
                           / jnp.maximum(jnp.max(jnp.abs(U_new), axis=(0, 1)), 1e-300))
        i_new = jnp.where(first, i, i + 1)
        hist = record(hist, i_new, Y_new - target, Y_new, U_new)
        done_ok = converged(Y_new - target, Y_new, du_new)
        unreachable = (streak >= INFEASIBLE_STREAK) & ~done_ok
        status = jnp.where(bad_update, Status.FAILED,
                           jnp.where(diverged, Status.DIVERGED,
                                     jnp.where(unreachable, Status.INFEASIBLE,
                                               jnp.where(done_ok, Status.CONVERGED,
                                                         Status.MAX_ITERATIONS))))
        status = status.astype(jnp.int32)
        done = bad_update | diverged | done_ok | unreachable
        new = (U_new, states_new, Y_new, du_new, i_new, done, status, hist, streak)
        if not batch and not unrolled:
            return new
        # A batch: scenarios already done keep their carry (trailing batch axes broadcast).
        active = first | running(carry)
        return jax.tree.map(lambda n, o: jnp.where(active, n, o), new, carry)

    init = (U0, jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), states_like),
            jnp.zeros(Y_like.shape, Y_like.dtype), jnp.full(batch, jnp.inf),
            jnp.broadcast_to(jnp.asarray(0), batch), jnp.zeros(batch, dtype=bool),
            jnp.full(batch, Status.MAX_ITERATIONS, dtype=jnp.int32), hist0,
            jnp.zeros(batch, dtype=jnp.int32))
    if unrolled:
        final, _ = jax.lax.scan(lambda c, first: (body(c, first), None), init,
                                jnp.arange(options.max_iter + 1) == 0)
    else:
        # (carry, first): `first` is a scalar of its own, so `lax.cond` branches on it
        # (under a plain `vmap` of this loop JAX batches it, and the cond becomes a select)
        final, _ = jax.lax.while_loop(
            lambda cf: cf[1] | jnp.any(running(cf[0])),
            lambda cf: (body(*cf), jnp.asarray(False)), (init, jnp.asarray(True)))
    U, states, _, _, i, _, status, hist, _ = final
    return IterationResult(controls=U, model_states=states, status=status, iterations=i,
                           history=hist)
