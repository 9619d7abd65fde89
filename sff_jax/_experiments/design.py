"""A gradient-driven design experiment: the final phase θ_f that minimises Δv.

For a target relative orbit of size ρ_f, the final phase θ_f (where on that orbit the deputy
arrives) is free to the designer; Δv = ∫|U|dt of the converged MPSP optimum depends on it
smoothly. `optimise_final_phase` runs Adam (optax) on θ_f for a whole batch of chief
eccentricities at once (one vmapped implicit gradient per step); `grid_final_phase` evaluates
the same objective on a θ_f grid (brute force, no derivatives) to verify it.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sff_jax._common.status import Status
from sff_jax._scenario.keys import params_with
from sff_jax._scenario.scenario import Scenario
from sff_jax._solve.solvers import MPSP, AbstractSolver, solve

DEFAULT_SOLVER = MPSP()
"""MPSP-RK4 (on the Kepler model, LQR guess)."""
DEFAULT_MODEL = "kepler"


@dataclasses.dataclass(frozen=True)
class PhaseDesign:
    """Result for each scenario of the batch (arrays of shape (B,))."""

    theta_f_deg: np.ndarray
    delta_v: np.ndarray
    """Δv at the optimum (km/s)."""
    converged: np.ndarray
    """Whether the solve at the optimum converged."""
    history_deg: np.ndarray
    """θ_f per Adam step, (steps + 1, B)."""


def _objective(scenarios: list[Scenario], solver: AbstractSolver):
    """Δv(θ_f, base, guess) for the scenarios' common layout (with the status and the
    converged controls), and their stacked params. `guess`: "lqr" or an (N, 3) history."""
    build = params_with(scenarios[0], ("deputy.final.theta_deg",))
    bases = jax.tree.map(lambda *v: jnp.stack(v), *[s.params() for s in scenarios])

    def delta_v(theta_deg, base, guess="lqr"):
        sol = solve(build(theta_deg[None], base), solver, model=DEFAULT_MODEL, guess=guess,
                    verify=False)
        return sol.delta_v, (sol.status, sol.controls)
    return delta_v, bases


def optimise_final_phase(scenarios: list[Scenario], theta0_deg, *, steps: int = 60,
                         learning_rate: float = 4.0,
                         solver: AbstractSolver = DEFAULT_SOLVER) -> PhaseDesign:
    """Adam on θ_f (degrees) from `theta0_deg` (B,), all scenarios per step in one vmapped
    value-and-gradient call (implicit differentiation of the converged MPSP solve); the step
    size decays from `learning_rate` (degrees) to 10 % of it over `steps` (cosine).

    Each step's solves start from the previous step's converged controls (the first from the
    LQR guess): θ_f moves by a few degrees a step, so MPSP needs fewer iterations than from
    the LQR guess; the implicit gradient depends on the optimum alone, not on the start."""
    delta_v, bases = _objective(scenarios, solver)
    value_and_grad = jax.vmap(jax.value_and_grad(delta_v, has_aux=True))
    optimiser = optax.adam(optax.cosine_decay_schedule(learning_rate, steps, alpha=0.1))
    theta = jnp.asarray(theta0_deg, dtype=jnp.float64)
    state = optimiser.init(theta)
    history = [np.asarray(theta)]

    @jax.jit
    def step(theta, state, guess):
        """(Δv, status) at θ, and the next θ, Adam state and guess."""
        (dv, (status, controls)), grad = value_and_grad(theta, bases, guess)
        grad = jnp.where(status == Status.CONVERGED, grad, 0.0)  # NaN-safe: hold a failed one
        updates, state = optimiser.update(grad, state, theta)
        return (dv, status), (optax.apply_updates(theta, updates), state, controls)

    guess = jax.jit(jax.vmap(lambda t, b: delta_v(t, b)[1][1]))(theta, bases)
    for _ in range(steps):
        _, (theta, state, guess) = step(theta, state, guess)
        history.append(np.asarray(theta))
    (dv, status), _ = step(theta, state, guess)  # the values at the last θ (update unused)
    return PhaseDesign(theta_f_deg=np.asarray(theta), delta_v=np.asarray(dv),
                       converged=np.asarray(status) == Status.CONVERGED,
                       history_deg=np.stack(history))


def grid_final_phase(scenarios: list[Scenario], grid_deg, *,
                     solver: AbstractSolver = DEFAULT_SOLVER) -> np.ndarray:
    """Δv on the θ_f grid for each scenario, (B, G): one vmapped solve over batch × grid."""
    delta_v, bases = _objective(scenarios, solver)
    grid = jnp.asarray(grid_deg, dtype=jnp.float64)
    over_grid = jax.vmap(lambda t, b: delta_v(t, b)[0], in_axes=(0, None))
    return np.asarray(jax.jit(jax.vmap(over_grid, in_axes=(None, 0)))(grid, bases))
