"""What the `sff-jax` commands share: exit statuses, the one-line `UsageError`, JSON output,
argument types, the scenario and solver options, and reading the scenario they name.

Nothing here imports JAX at import time (a parser is built without it: `main.build_parser`);
what needs JAX imports it inside the function that uses it.
"""

import argparse
import json
import math
import os

from sff_jax._cli.names import DESIGNS, MODELS, POSINGS
from sff_jax._scenario.presets import DEFAULT_SCENARIO, get_scenario
from sff_jax._scenario.scenario import Scenario
from sff_jax._scenario.toml_file import load_scenario

EXIT_OK = 0
"""Every solve converged (or the command solves nothing)."""
EXIT_BAD_INPUT = 2
"""Bad input, refused before any compute."""
EXIT_NOT_CONVERGED = 3
"""At least one solve ended `max_iterations`, `diverged`, `failed` or `infeasible`."""

EXIT_STATUSES = (f"exit status: {EXIT_OK} every solve converged; {EXIT_NOT_CONVERGED} a solve "
                 f"did not converge (max_iterations, diverged, failed, infeasible); "
                 f"{EXIT_BAD_INPUT} bad "
                 "input. --json writes NaN and infinity as null.")

STATE_LABELS = ("x [km]", "xdot [km/s]", "y [km]", "ydot [km/s]", "z [km]", "zdot [km/s]")


class UsageError(Exception):
    """Bad command-line input: reported as one line with exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse with its errors as `UsageError` (one line, exit 2, no usage block)."""

    def error(self, message):  # one line, no usage block, exit 2
        raise UsageError(message)


def finite(value):
    """`value` with every non-finite float replaced by None (JSON `null`)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def print_json(record) -> None:
    """One RFC 8259 JSON document on stdout (NaN and ±inf as null)."""
    print(json.dumps(finite(record), indent=2, allow_nan=False))


def status_exit(statuses) -> int:
    """`EXIT_OK` when every status label is "converged", else `EXIT_NOT_CONVERGED`."""
    return EXIT_OK if all(s == "converged" for s in statuses) else EXIT_NOT_CONVERGED


def int_at_least(minimum: int, maximum: int | None = None):
    """An argparse type: an integer ≥ `minimum` (and ≤ `maximum`); the flag is named in the
    error."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value}: must be >= {minimum}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"{value}: must be <= {maximum}")
        return value
    parse.__name__ = f"integer >= {minimum}"
    return parse


MAX_ITERATIONS = 10_000
"""The largest --max-iter / --iterations (MPSP converges in ~3–10; the per-iteration history
and an unrolled gradient's residuals grow with it)."""


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text}: must be a finite number > 0")
    return value


def add_scenario_args(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--scenario", metavar="NAME",
                       help=f"preset name (default {DEFAULT_SCENARIO}; see `sff-jax scenarios`)")
    group.add_argument("--scenario-file", metavar="FILE.toml",
                       help="scenario file (docs/scenario-file.md)")
    parser.add_argument("--objective", choices=("energy", "fuel"), default=None,
                        help="what MPSP, G-MPSP and IPOPT minimise (the scenario's "
                        "[objective] cost; default energy): fuel is the delta-v "
                        "(docs/fuel.md)")
    parser.add_argument("--norm", choices=("ball", "box"), default=None,
                        help="the fuel cost's norm: ball, one steerable thruster; box, a "
                        "thruster pair per Hill axis (default: the [limits] norm, else ball)")


def add_solver_args(parser: argparse.ArgumentParser,
                     model_default: str = "the most accurate one, truth; j2 or kepler for "
                     "the CasADi peers") -> None:
    """The per-method options shared by `solve`, `sweep` and `grad`."""
    parser.add_argument("--model", choices=list(MODELS), default=None,
                        help="model the method optimises on / the closed loop runs on "
                        f"(default: {model_default})")
    parser.add_argument("--scheme", choices=("euler", "rk4"), default=None,
                        help="MPSP discrete map (default rk4; euler is the thesis')")
    parser.add_argument("--max-iter", type=int_at_least(1, MAX_ITERATIONS), default=None,
                        help=f"MPSP/G-MPSP iteration limit (1 to {MAX_ITERATIONS})")
    parser.add_argument("--guess", choices=("lqr", "zero"), default=None,
                        help="MPSP/G-MPSP initial control history (default lqr)")


def add_controller_args(parser: argparse.ArgumentParser) -> None:
    """The chapter-8 comparison's options, shared by `solve` and `sweep`."""
    parser.add_argument("--design", choices=DESIGNS, default=None,
                        help="sdre: SDC model on the scenario's design chief (nominal, "
                        "default) or on the real plant's chief (plant: full model knowledge)")
    parser.add_argument("--posing", choices=POSINGS, default=None,
                        help="lqr-nn: NN1's costate target counts control from the "
                        "disturbance-cancelling control (cancel, default) or is the thesis' "
                        "printed Hamiltonian (thesis)")


def scenario_from_args(args) -> Scenario:
    scenario = read_scenario(args)
    cost, norm = getattr(args, "objective", None), getattr(args, "norm", None)
    if cost is None and norm is None:
        return scenario
    from sff_jax._scenario.scenario import Objective

    if norm is not None and (cost or scenario.objective.cost) != "fuel":
        raise UsageError("--norm is the fuel cost's norm: give it with --objective fuel")
    objective = Objective(cost or scenario.objective.cost,
                          norm if norm is not None else scenario.objective.norm)
    return scenario.replace(objective=objective)


def method_list(choices):
    """argparse `type` of `--methods`: the comma-separated names (`mpsp,gmpsp`), each one of
    `choices` (plain names: the parser imports no JAX, so a wrong name is refused at once); an
    empty entry (`,mpsp`, `mpsp,,gmpsp`) or none at all is refused."""
    def parse(text: str) -> list[str]:
        names = [m.strip() for m in text.split(",")]
        if not any(names):
            raise argparse.ArgumentTypeError(
                f"{text!r}: give at least one method (choose from {', '.join(choices)})")
        if not all(names):
            raise argparse.ArgumentTypeError(f"{text!r}: an empty entry (a stray comma?)")
        for m in names:
            if m not in choices:
                raise argparse.ArgumentTypeError(
                    f"unknown method {m!r} (choose from {', '.join(choices)})")
        return names
    return parse


def check_objective(method: str, scenario) -> None:
    """Refuse (exit 2, naming the key) a fuel objective for a method that has none
    (`scenario`: a `Scenario` or its `Objective`)."""
    objective = getattr(scenario, "objective", scenario)
    if objective.cost == "fuel" and method not in FUEL_METHODS:
        raise UsageError(f"objective.cost = 'fuel': {method} is a feedback law with no "
                         f"objective to choose; the fuel is minimised by "
                         f"{', '.join(FUEL_METHODS)}")


FUEL_METHODS = ("mpsp", "gmpsp", "ipopt")
"""The methods that take `[objective] cost = "fuel"`."""


def read_scenario(args) -> Scenario:
    if args.scenario_file is not None:
        if not args.scenario_file.strip():
            raise UsageError("--scenario-file is empty (an unset shell variable?): give a "
                             "TOML file")
        return load_scenario(args.scenario_file)
    if args.scenario is not None and not args.scenario.strip():
        raise UsageError("--scenario is empty (an unset shell variable?): give a preset name "
                         "(see `sff-jax scenarios`)")
    try:
        return get_scenario(args.scenario or DEFAULT_SCENARIO)
    except KeyError as err:
        raise UsageError(err.args[0]) from None


def check_output_file(flag: str, path: str) -> None:
    """Refuse, before any compute, an output file path that cannot be written."""
    if not path.strip():
        raise UsageError(f"{flag} is empty: give a file name")
    if os.path.isdir(path):
        raise UsageError(f"{flag} {path}: is a directory")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise UsageError(f"{flag} {path}: the directory {parent} does not exist")
    if not os.access(parent, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise UsageError(f"{flag} {path}: not writable")



def write_controls_csv(path: str, ts, controls) -> None:
    import numpy as np

    rows = np.column_stack([np.asarray(ts)[:-1], np.asarray(controls)])
    try:
        np.savetxt(path, rows, delimiter=",", header="t_s,ux,uy,uz", comments="", fmt="%.17g")
    except OSError as err:
        raise UsageError(f"--controls-out {path}: cannot write ({err.strerror})") from None


