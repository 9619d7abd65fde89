"""`sff-jax simulate`: the free drift of a scenario's initial state to t_f."""

import argparse
import sys

from sff_jax._cli import names
from sff_jax._cli.common import (
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    EXIT_STATUSES,
    STATE_LABELS,
    UsageError,
    add_scenario_args,
    print_json,
    scenario_from_args,
)


def run(args) -> int:
    import jax.numpy as jnp
    import numpy as np

    from sff_jax._dynamics import model as models
    from sff_jax._dynamics.simulate import (
        MAX_DRIFT_ORBITS,
        drift_orbits,
        drift_step_budget,
        propagate,
    )
    from sff_jax._scenario.relative_orbit import initial_state, target_state

    scenario = scenario_from_args(args)
    model = models.MODELS[args.model]
    params = scenario.params()
    # The truth plant is the real plant (with any [plant] overrides); the other models are the
    # design model the controllers use.
    dynamics = params.plant if model.name == "truth" else params.dynamics
    x0 = initial_state(params)
    chief = scenario.plant_chief if model.name == "truth" else scenario.chief
    orbits = drift_orbits(scenario.tf_s, chief.a_km, scenario.mu_km3_s2)
    if orbits > MAX_DRIFT_ORBITS:
        raise UsageError(f"transfer.tf_s = {scenario.tf_s:g}: a free drift of {orbits:.3g} chief "
                         f"orbits is longer than the {MAX_DRIFT_ORBITS:g} orbits simulate "
                         "integrates (~10^7 adaptive steps, minutes); shorten it")
    budget = drift_step_budget(scenario.tf_s, chief.a_km, chief.e, scenario.mu_km3_s2)
    final = propagate(model, dynamics, x0, jnp.reshape(params.tf, (1,)), max_steps=budget,
                      throw=False)[-1]
    final = np.asarray(final)
    target = np.asarray(target_state(params))
    code = EXIT_OK
    if not np.all(np.isfinite(final)):  # reported, and the (non-finite) state still printed
        print(f"sff-jax: the free drift did not reach t_f = {scenario.tf_s:g} s on model "
              f"{model.name!r}: the integration failed (step budget {budget} exhausted, or the "
              "state diverged)", file=sys.stderr)
        code = EXIT_NOT_CONVERGED
    deviation = final - target
    position_error = float(np.linalg.norm(deviation[0::2]))
    velocity_error = float(np.linalg.norm(deviation[1::2]))
    if args.json:
        print_json({
            "model": model.name, "scenario": scenario.name, "tf_s": scenario.tf_s,
            "initial_state": np.asarray(x0).tolist(), "final_state": final.tolist(),
            "target_state": target.tolist(), "deviation": deviation.tolist(),
            "position_deviation_km": position_error, "velocity_deviation_km_s": velocity_error,
            "status": "converged" if code == EXIT_OK else "failed",
        })
        return code
    print(f"free drift of scenario {scenario.name!r} on model {model.name!r} "
          f"({model.description}), t_f = {scenario.tf_s:g} s")
    print(f"{'state':<12} {'X(0)':>15} {'X(t_f)':>15} {'X*(t_f)':>15} {'deviation':>15}")
    for label, a, b, c, d in zip(STATE_LABELS, np.asarray(x0), final, target, deviation,
                                 strict=True):
        print(f"{label:<12} {a:>15.6e} {b:>15.6e} {c:>15.6e} {d:>15.6e}")
    print(f"|position deviation| = {position_error:.6e} km, "
          f"|velocity deviation| = {velocity_error:.6e} km/s")
    return code



def arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax simulate`: its description and arguments."""
    p.description = ("Propagate the deputy's initial state with no control to "
                     "t_f and compare with the final relative orbit X*(t_f).")
    p.epilog = EXIT_STATUSES
    add_scenario_args(p)
    p.add_argument("--model", choices=list(names.MODELS), default="truth",
                   help="dynamics model (default truth: the inertial plant)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


