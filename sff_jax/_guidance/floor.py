"""The floor the navigation error sets on a guided flight's miss (docs/guidance.md).

After its last re-plan at t_J the deputy flies that plan out. The plan was made for the
estimate X̂ = X + ε, so under its controls the true state reaches X*(t_f) − Φ(t_f, t_J)ε to
first order, Φ the state-transition matrix of the plant along the transfer: the miss of a
guidance that made no other error is |Φ_r ε|, Φ_r the position rows. Its distribution, for
ε with the navigation's 1σ per component, is what no re-planning at that rate can beat.
"""

import jax
import numpy as np

from sff_jax._dynamics.discrete import DiscreteMap
from sff_jax._dynamics.model import MODELS
from sff_jax._guidance.flight import Guidance
from sff_jax._scenario.scenario import Errors, Scenario


def transition_matrix(scenario: Scenario, k: int) -> np.ndarray:
    """Φ(t_f, t_k) (6, 6) of the truth plant (RK4 map at Δt, the real plant's chief) along
    the nominal MPSP-RK4 transfer, Hill state to Hill state."""
    from sff_jax._solve.solvers import MPSP, solve

    params = scenario.params()
    truth = MODELS["truth"]
    sol = solve(params, MPSP(), verify=False)
    fmap = DiscreteMap(truth, "rk4")
    dyn = params.plant
    x0 = truth.initial_state(sol.states[0], dyn)
    chiefs = fmap.chiefs(params.n_steps, dyn, params.dt)
    base = fmap.rollout(x0, sol.controls, dyn, params.dt, chiefs)

    def final(X):
        start = truth.with_hill(base[k], X, dyn)
        states = fmap.rollout(x0, sol.controls, dyn, params.dt, chiefs, reset=(k, start))
        return truth.to_hill(states[-1], dyn)

    return np.asarray(jax.jacfwd(final)(truth.to_hill(base[k], dyn)))


def navigation_floor(scenario: Scenario, guidance: Guidance, errors: Errors | None = None,
                     samples: int = 100_000, seed: int = 0) -> dict | None:
    """The navigation floor's median and 99th percentile (km) at the schedule's last
    re-plan, from `samples` draws of ε; None when the schedule has no re-plan or the
    navigation is perfect."""
    errors = scenario.errors if errors is None else errors
    if errors is None or (errors.nav_r_km == 0 and errors.nav_v_km_s == 0):
        return None
    every, replans = guidance.schedule(scenario.n_steps, scenario.dt_s)
    if replans == 0:
        return None
    k = replans * every
    phi = transition_matrix(scenario, k)
    sigma = np.array([errors.nav_r_km, errors.nav_v_km_s] * 3)
    eps = np.random.default_rng(seed).standard_normal((samples, 6)) * sigma
    miss = np.linalg.norm(eps @ phi[0::2].T, axis=1)
    return {"last_replan_s": k * scenario.dt_s, "p50": float(np.median(miss)),
            "p99": float(np.percentile(miss, 99)), "samples": samples}
