"""Command-line interface: `sff-jax` / `python -m sff_jax` (SPEC §9).

Bad input prints one line, `sff-jax: error: ...`, to stderr and exits with status 2; `--json`
prints exactly one JSON document on stdout.
"""

import argparse
import json
import sys

from ._models import MODELS
from ._presets import DEFAULT_SCENARIO, PRESETS, get_scenario
from ._scenario import Scenario, ScenarioError
from ._scenario_file import load_scenario

STATE_LABELS = ("x [km]", "xdot [km/s]", "y [km]", "ydot [km/s]", "z [km]", "zdot [km/s]")


class UsageError(Exception):
    """Bad command-line input: reported as one line with exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block, exit 2
        raise UsageError(message)


def _add_scenario_args(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--scenario", metavar="NAME",
                       help=f"preset name (default {DEFAULT_SCENARIO}; see `sff-jax scenarios`)")
    group.add_argument("--scenario-file", metavar="FILE.toml", help="scenario file (SPEC §9)")


def _scenario_from_args(args) -> Scenario:
    if args.scenario_file:
        return load_scenario(args.scenario_file)
    try:
        return get_scenario(args.scenario or DEFAULT_SCENARIO)
    except KeyError as err:
        raise UsageError(err.args[0]) from None


def _cmd_scenarios(args) -> int:
    records = [s.summary() for s in PRESETS.values()]
    if args.json:
        print(json.dumps({"scenarios": records}, indent=2))
        return 0
    header = f"{'name':<18} {'chief a [km], e, i [deg]':<26} {'deputy rho [km]':<16} {'t_f [s]':>8}"
    print(header)
    print("-" * len(header))
    for s in PRESETS.values():
        c = s.chief
        chief = f"{c.a_km:g}, {c.e:g}, {c.i_deg:g}" + (" +J2" if s.j2 else "")
        print(f"{s.name:<18} {chief:<26} {f'{s.initial.rho_km:g} -> {s.final.rho_km:g}':<16} "
              f"{s.tf_s:>8g}  {s.notes}")
    return 0


def _cmd_simulate(args) -> int:
    import jax.numpy as jnp
    import numpy as np

    from ._relative_orbit import initial_state, target_state
    from ._simulate import propagate

    scenario = _scenario_from_args(args)
    model = MODELS[args.model]
    params = scenario.params()
    # The truth plant is the real plant (with any [plant] overrides); the other models are the
    # design model the controllers use.
    dynamics = params.plant if model.name == "truth" else params.dynamics
    x0 = initial_state(params)
    final = propagate(model, dynamics, x0, jnp.reshape(params.tf, (1,)))[-1]
    final = np.asarray(final)
    target = np.asarray(target_state(params))
    deviation = final - target
    position_error = float(np.linalg.norm(deviation[0::2]))
    velocity_error = float(np.linalg.norm(deviation[1::2]))
    if args.json:
        print(json.dumps({
            "model": model.name, "scenario": scenario.name, "tf_s": scenario.tf_s,
            "initial_state": np.asarray(x0).tolist(), "final_state": final.tolist(),
            "target_state": target.tolist(), "deviation": deviation.tolist(),
            "position_deviation_km": position_error, "velocity_deviation_km_s": velocity_error,
        }, indent=2))
        return 0
    print(f"free drift of scenario {scenario.name!r} on model {model.name!r} "
          f"({model.description}), t_f = {scenario.tf_s:g} s")
    print(f"{'state':<12} {'X(0)':>15} {'X(t_f)':>15} {'X*(t_f)':>15} {'deviation':>15}")
    for label, a, b, c, d in zip(STATE_LABELS, np.asarray(x0), final, target, deviation,
                                 strict=True):
        print(f"{label:<12} {a:>15.6e} {b:>15.6e} {c:>15.6e} {d:>15.6e}")
    print(f"|position deviation| = {position_error:.6e} km, "
          f"|velocity deviation| = {velocity_error:.6e} km/s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The `sff-jax` argument parser."""
    parser = _Parser(prog="sff-jax", description="Differentiable satellite formation-flying "
                     "trajectory optimisation in JAX.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("scenarios", help="list the scenario presets",
                       description="List the canonical scenario presets (SPEC §8).")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser("simulate", help="free drift of a scenario's initial state to t_f",
                       description="Propagate the deputy's initial state with no control to "
                       "t_f and compare with the final relative orbit X*(t_f).")
    _add_scenario_args(p)
    p.add_argument("--model", choices=list(MODELS), default="truth",
                   help="dynamics model (default truth: the inertial plant)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_simulate)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 success, 2 bad input)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except (UsageError, ScenarioError) as err:
        print(f"sff-jax: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `sff-jax scenarios | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
