"""A re-plan of MPSP or G-MPSP from an estimated state at t_k over the remaining horizon,
written as the full-horizon problem with the controls before k frozen (docs/guidance.md,
the re-plan).

The map is rolled out on the whole grid with the state reset to the estimate at step k
(`reset_rollout`), so X_k…X_N depend only on U_k…U_{N−1}; the sensitivities B_j of the frozen
steps j < k are masked to zero and those controls are put back after each update. The
closed-form update (thesis eq. MPSP_CNTRL) then is exactly the update of the problem
min ½Σ_{j≥k} U_jᵀR U_j subject to Y_N = X*(t_f) from X_k = the estimate, with every array the
shape of the whole transfer: one compiled program serves every instant k. Under `vmap` the
iteration runs batch last on chunks of scenarios, as an open-loop solve does
(`iterations_batch_last`).
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Array
from sff_jax._dynamics.discrete import DiscreteMap
from sff_jax._dynamics.model import Model
from sff_jax._scenario.params import ScenarioParams
from sff_jax._scenario.relative_orbit import target_state
from sff_jax._static_programming.batch_last import (
    chunk_sensitivities,
    iterations_batch_last,
    map_last,
    update_last,
)
from sff_jax._static_programming.fuel import update_rule
from sff_jax._static_programming.gmpsp import (
    _sensitivities,
    _solver_chiefs,
    fixed_step_rollout,
    fixed_step_rollout_last,
    gmpsp_chunk_sensitivities,
)
from sff_jax._static_programming.iteration import IterationOptions, closed_form_update
from sff_jax._static_programming.mpsp import initial_guess, mpsp_sensitivities, uses_batch_last


class Start(eqx.Module):
    """Where a plan starts: the model state `x` (n,) at step `k` (int32); the controls before
    k are frozen. k = 0 is a plan of the whole transfer from `x`."""

    k: Array
    x: Array


def _free(U, start_k):
    """Where the steps of `U` (N, m[, G]) are free (j ≥ k), broadcastable against it:
    (N, 1) or (N, 1, G) for `start_k` () or (G,)."""
    return jnp.arange(U.shape[0]).reshape((-1,) + (1,) * (U.ndim - 1)) >= start_k


def _masked_update(B, U, start_k, dY, r_k, limits, update):
    """`update(B, U, dY, r_k, limits)` with the sensitivities B_j of the frozen steps j < k
    zeroed, and those controls left at zero. Either layout: `B` (N, p, m[, G]), `U`
    (N, m[, G]), `start_k` () or (G,)."""
    free = _free(U, start_k)
    U_new, cond, infeasible = update(jnp.where(free[:, None], B, 0.0), jnp.where(free, U, 0.0),
                                     dY, r_k, limits)
    return jnp.where(free, U_new, 0.0), cond, infeasible


class Planner(eqx.Module):
    """The (re-)plans of one flight: MPSP or G-MPSP on `model` for the scenario `params`,
    with the chief's quantities at every (sub-)step evaluated once. `plan(U, start, options)`
    iterates from the controls `U` (N, 3) towards X*(t_f) from `start`; `guess` is the
    chapter-6 LQR guess of the nominal transfer."""

    params: ScenarioParams
    model: Model
    scheme: str = eqx.field(static=True)
    """"mpsp-euler", "mpsp-rk4" or "gmpsp-<forward>-<backward>"."""
    chiefs: tuple
    guess_chiefs: tuple
    batch_last: bool = eqx.field(static=True)

    @staticmethod
    def build(solver, model: Model, params: ScenarioParams) -> "Planner":
        """The planner of `solver` (an `MPSP` or `GMPSP` with fixed-step integrations)."""
        dyn, n, dt = params.dynamics, params.n_steps, params.dt
        batch_last = uses_batch_last(model, solver.batch_last)
        if solver.method == "mpsp":
            chiefs = DiscreteMap(model, solver.scheme).chiefs(n, dyn, dt)
            return Planner(params, model, f"mpsp-{solver.scheme}", chiefs, chiefs, batch_last)
        if "adaptive" in (solver.forward, solver.backward):
            raise ValueError("a guided G-MPSP re-plans on its fixed-step forward map and "
                             "adjoint: GMPSP(forward='adaptive') or backward='adaptive' cannot "
                             "be flown; use a tableau")
        guess, fwd, adj = _solver_chiefs(model, dyn, n, dt, solver.forward, solver.backward)
        return Planner(params, model, f"gmpsp-{solver.forward}-{solver.backward}", (fwd, adj),
                       guess, batch_last)

    def guess(self) -> Array:
        """The chapter-6 LQR guess (N, 3) of the nominal transfer."""
        scheme = self.scheme.split("-")[1] if self.scheme.startswith("mpsp") else "rk4"
        return initial_guess(DiscreteMap(self.model, scheme), self.params, "lqr",
                             chiefs=self.guess_chiefs, batch_last=self.batch_last)

    def _functions(self):
        """(single evaluate, single update, chunk evaluate, chunk update) in the signatures
        of `iterations_batch_last`, with `x0` a `Start`."""
        m = self.model
        if self.scheme.startswith("mpsp"):
            fmap = DiscreteMap(m, self.scheme.split("-")[1])

            def rollout(U, start, chiefs, dyn, dt):
                return fmap.rollout(start.x, U, dyn, dt, chiefs, reset=(start.k, start.x))

            def rollout_last(U, start, chiefs, dyn, dt):
                return map_last(fmap).rollout(start.x, U, dyn, dt, chiefs,
                                              reset=(start.k, start.x))

            def sens(U, states, chiefs, dyn, dt):
                return mpsp_sensitivities(fmap, dyn, dt, U, states, chiefs)

            def sens_last(U, states, chiefs, dyn, dt):
                return chunk_sensitivities(fmap, U, states, chiefs, dyn, dt)
        else:
            _, forward, backward = self.scheme.split("-")

            def rollout(U, start, chiefs, dyn, dt):
                return fixed_step_rollout(m, dyn, start.x, U, dt, forward, chiefs[0],
                                          reset=(start.k, start.x))

            def rollout_last(U, start, chiefs, dyn, dt):
                return fixed_step_rollout_last(m, U, start.x, chiefs[0], dyn, dt, forward,
                                               reset=(start.k, start.x))

            def sens(U, states, chiefs, dyn, dt):
                return _sensitivities(m, dyn, dt, U, states, backward, chiefs[1], None)

            def sens_last(U, states, chiefs, dyn, dt):
                return gmpsp_chunk_sensitivities(m, backward, U, states, chiefs[1], dyn, dt)

        to_hill_last = jax.vmap(m.to_hill, in_axes=-1, out_axes=-1)

        def evaluate_with(roll, to_hill):
            def evaluate(U, start, chiefs, dyn, dt):
                states = roll(U, start, chiefs, dyn, dt)
                return states, to_hill(states[-1], dyn)

            return evaluate

        def update_with(sensitivities, update):
            def masked(U, states, start, dY, chiefs, dyn, dt, r_k, limits):
                B = sensitivities(U, states, chiefs, dyn, dt)
                return _masked_update(B, U, start.k, dY, r_k, limits, update)

            return masked

        return (evaluate_with(rollout, m.to_hill), update_with(sens, closed_form_update),
                evaluate_with(rollout_last, to_hill_last), update_with(sens_last, update_last))

    def plan(self, U: Array, start: Start, options: IterationOptions):
        """Iterate from the controls `U` (N, 3; those before `start.k` stay as they are)
        under `options`: an `IterationResult` (controls, model states under them (those
        before k are the map's under zero controls and mean nothing), status, update count,
        and the history of the remaining problem)."""
        iterations = iterations_batch_last(*self._functions(), options,
                                           batched=self.batch_last)
        p = self.params
        # The iteration carries the free controls alone (the frozen ones as zeros: after the
        # reset nothing depends on them), so its stopping rules and effort history are those
        # of the remaining problem; the frozen controls are put back afterwards.
        free = _free(U, start.k)
        result = iterations(jnp.where(free, U, 0.0), start, self.chiefs, p.dynamics, p.dt,
                            p.dt * p.r_weight, target_state(p), update_rule(p))
        return eqx.tree_at(lambda r: r.controls, result,
                           jnp.where(free, result.controls, U))
