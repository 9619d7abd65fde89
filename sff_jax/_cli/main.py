"""Command-line interface: `sff-jax` / `python -m sff_jax` (docs/cli.md).

Exit statuses (`EXIT_*`): 0 when every solve of the command converged; 3 when any ended
`max_iterations`, `diverged`, `failed` or `infeasible` (the output is still printed); 2 for bad
input, which is refused before any compute with one line, `sff-jax: error: ...`, naming the key
or flag and the rule. `--json` prints exactly one JSON document (RFC 8259) on stdout: NaN and
±infinity, which JSON cannot hold, are written as `null`.

Only the commands that compute import JAX: `main` builds in full just the parser of the command
it was given (`build_parser(only=...)`), so `sff-jax`, `sff-jax --help`, `--version` and
`sff-jax scenarios` answer without it.
"""

import argparse
import json
import math
import os
import sys

from sff_jax._runtime.resources import ResourceError, check_solve_fits
from sff_jax._scenario.presets import DEFAULT_SCENARIO, PRESETS, get_scenario
from sff_jax._scenario.scenario import Scenario, ScenarioError
from sff_jax._scenario.toml_file import load_scenario, scenario_to_toml
from sff_jax._version import __version__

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


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block, exit 2
        raise UsageError(message)


def _finite(value):
    """`value` with every non-finite float replaced by None (JSON `null`)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _print_json(record) -> None:
    """One RFC 8259 JSON document on stdout (NaN and ±inf as null)."""
    print(json.dumps(_finite(record), indent=2, allow_nan=False))


def _status_exit(statuses) -> int:
    """`EXIT_OK` when every status label is "converged", else `EXIT_NOT_CONVERGED`."""
    return EXIT_OK if all(s == "converged" for s in statuses) else EXIT_NOT_CONVERGED


def _int_at_least(minimum: int, maximum: int | None = None):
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


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text}: must be a finite number > 0")
    return value


def _add_scenario_args(parser: argparse.ArgumentParser) -> None:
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


def _add_solver_args(parser: argparse.ArgumentParser,
                     model_default: str = "the most accurate one, truth; j2 or kepler for "
                     "the CasADi peers") -> None:
    """The per-method options shared by `solve`, `sweep` and `grad`."""
    from sff_jax._dynamics.model import MODELS

    parser.add_argument("--model", choices=list(MODELS), default=None,
                        help="model the method optimises on / the closed loop runs on "
                        f"(default: {model_default})")
    parser.add_argument("--scheme", choices=("euler", "rk4"), default=None,
                        help="MPSP discrete map (default rk4; euler is the thesis')")
    parser.add_argument("--max-iter", type=_int_at_least(1, MAX_ITERATIONS), default=None,
                        help=f"MPSP/G-MPSP iteration limit (1 to {MAX_ITERATIONS})")
    parser.add_argument("--guess", choices=("lqr", "zero"), default=None,
                        help="MPSP/G-MPSP initial control history (default lqr)")


def _add_controller_args(parser: argparse.ArgumentParser) -> None:
    """The chapter-8 comparison's options, shared by `solve` and `sweep`."""
    from sff_jax._control.lqr_nn.costate import POSINGS
    from sff_jax._control.sdre import DESIGNS

    parser.add_argument("--design", choices=DESIGNS, default=None,
                        help="sdre: SDC model on the scenario's design chief (nominal, "
                        "default) or on the real plant's chief (plant: full model knowledge)")
    parser.add_argument("--posing", choices=POSINGS, default=None,
                        help="lqr-nn: NN1's costate target counts control from the "
                        "disturbance-cancelling control (cancel, default) or is the thesis' "
                        "printed Hamiltonian (thesis)")


def _scenario_from_args(args) -> Scenario:
    scenario = _read_scenario(args)
    cost, norm = getattr(args, "objective", None), getattr(args, "norm", None)
    if cost is None and norm is None:
        return scenario
    from sff_jax._scenario.scenario import Objective

    if norm is not None and (cost or scenario.objective.cost) != "fuel":
        raise UsageError("--norm is the fuel cost's norm: give it with --objective fuel")
    objective = Objective(cost or scenario.objective.cost,
                          norm if norm is not None else scenario.objective.norm)
    return scenario.replace(objective=objective)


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


def _read_scenario(args) -> Scenario:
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


def _check_output_file(flag: str, path: str) -> None:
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


def _cmd_scenarios(args) -> int:
    if args.action is None and (args.name is not None or args.toml):
        raise UsageError("scenarios: give `show NAME` to print one preset (e.g. "
                         f"sff-jax scenarios show {DEFAULT_SCENARIO} --toml)")
    if args.action == "show":
        if args.name is None:
            raise UsageError("scenarios show: give a preset name (sff-jax scenarios lists them)")
        if args.toml and args.json:
            raise UsageError("scenarios show: --toml or --json, not both")
        try:
            scenario = get_scenario(args.name)
        except KeyError as err:
            raise UsageError(err.args[0]) from None
        if args.json:
            _print_json(scenario.summary())
        else:  # a scenario file to start from (loads back as the same scenario)
            print(scenario_to_toml(scenario), end="")
        return EXIT_OK
    records = [s.summary() for s in PRESETS.values()]
    if args.json:
        _print_json({"scenarios": records})
        return EXIT_OK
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

    from sff_jax._dynamics.model import MODELS
    from sff_jax._dynamics.simulate import (
        MAX_DRIFT_ORBITS,
        drift_orbits,
        drift_step_budget,
        propagate,
    )
    from sff_jax._scenario.relative_orbit import initial_state, target_state

    scenario = _scenario_from_args(args)
    model = MODELS[args.model]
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
        _print_json({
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


def _write_controls_csv(path: str, ts, controls) -> None:
    import numpy as np

    rows = np.column_stack([np.asarray(ts)[:-1], np.asarray(controls)])
    try:
        np.savetxt(path, rows, delimiter=",", header="t_s,ux,uy,uz", comments="", fmt="%.17g")
    except OSError as err:
        raise UsageError(f"--controls-out {path}: cannot write ({err.strerror})") from None


def _cmd_solve(args) -> int:
    import numpy as np

    from sff_jax._common.status import Status
    from sff_jax._solve.timed import METHODS, PEERS, default_model, history_rows, solve_timed

    scenario = _scenario_from_args(args)
    check_objective(args.method, scenario)
    spec = METHODS[args.method]
    model = args.model or default_model(args.method, scenario)
    options = {"model": model}
    for flag, key, applies in (("--sdc", "sdc", "sdre and fsdre"),
                               ("--design", "design", "sdre"),
                               ("--integral", "integral", "sdre"),
                               ("--posing", "posing", "lqr-nn"),
                               ("--scheme", "scheme", "mpsp"),
                               ("--guess", "guess", "mpsp and gmpsp")):
        value = getattr(args, key)
        if value is not None:
            if key not in spec.options:
                raise UsageError(f"{flag} applies to {applies}, not {args.method}")
            options[key] = value
    if args.max_iter is not None and "options" not in spec.options:
        raise UsageError(f"--max-iter applies to mpsp and gmpsp, not {args.method}")
    if args.controls_out is not None:
        _check_output_file("--controls-out", args.controls_out)
    check_solve_fits(args.method, scenario.n_steps)
    if args.method in PEERS:
        try:
            import casadi  # noqa: F401
        except ImportError:
            raise UsageError(f"--method {args.method} needs CasADi: pip install "
                             "'sff_jax[peer]'") from None
        from sff_jax._solve.ipopt import IPOPT_MODELS

        if model not in IPOPT_MODELS:
            raise UsageError(f"--method {args.method} supports --model "
                             f"{', '.join(IPOPT_MODELS)}")
    from sff_jax._runtime.progress import SolvePhases

    with SolvePhases(f"{args.method} on {scenario.name}", enabled=not args.quiet) as phases:
        timed = solve_timed(scenario, args.method, max_iter=args.max_iter,
                            on_phase=phases.phase, **options)
    sol = timed.solution
    if args.controls_out:
        _write_controls_csv(args.controls_out, sol.ts, sol.controls)
    status = Status(int(sol.status))
    record = {
        "method": args.method, "scenario": scenario.name, "model": model,
        "status": status.label, "converged": status == Status.CONVERGED,
        "status_message": Status.message(status),
        "iterations": int(sol.iterations),
        "terminal_error": np.asarray(sol.terminal_error).tolist(),
        "predicted_terminal_error": np.asarray(sol.predicted_terminal_error).tolist(),
        "terminal_position_error": float(sol.terminal_position_error),
        "terminal_velocity_error": float(sol.terminal_velocity_error),
        "rho_error_pct": float(sol.rho_error_pct), "effort": float(sol.effort),
        "delta_v": float(sol.delta_v), "wall_s": timed.wall_s,
        "compile_s": None if timed.compile_s != timed.compile_s else timed.compile_s,
        "n_steps": scenario.n_steps, "dt_s": scenario.dt_s,
        "info": {k: float(v) for k, v in sol.info.items()},
    }
    for key in ("sdc", "design", "integral", "posing", "scheme", "guess"):
        if key in options:
            record[key] = options[key]
    if args.method == "lqr-nn":
        record["identified_disturbance_error"] = record["info"][
            "identified_disturbance_error_after_warmup"]
    if args.method == "mpsp":
        record.setdefault("scheme", "rk4")
    rows = history_rows(sol)
    if rows:
        record["history"] = rows
    code = _status_exit([status.label])
    if args.json:
        _print_json(record)
        return code
    print(f"{args.method} ({spec.description}) on scenario {scenario.name!r}, model "
          f"{model!r}: {status.label} after {record['iterations']} iteration(s)")
    if status != Status.CONVERGED:
        print(f"  {Status.message(status)}")
    print(f"{'state':<12} {'truth error':>15} {'predicted':>15}")
    for label, a, b in zip(STATE_LABELS, record["terminal_error"],
                           record["predicted_terminal_error"], strict=True):
        print(f"{label:<12} {a:>15.6e} {b:>15.6e}")
    rho_text = (f"{record['rho_error_pct']:.3e} %" if math.isfinite(record["rho_error_pct"])
                else "undefined (target separation 0)")
    print(f"|terminal position error| = {record['terminal_position_error']:.3e} km, "
          f"%rho_e = {rho_text}")
    print(f"effort = {record['effort']:.6e} km^2/s^3, delta-v = {record['delta_v']:.6e} km/s")
    for key, value in record["info"].items():
        print(f"{key} = {value:.6g}")
    for row in rows:
        print(f"  iteration {row['iteration']:>2}: |dY| = {row['dY_pos_km']:.3e} km, "
              f"{row['dY_vel_km_s']:.3e} km/s, %rho_e = {row['rho_error_pct']:.3e}, "
              f"effort = {row['effort']:.10e}")
    compile_note = "" if record["compile_s"] is None else f" (compile {timed.compile_s:.2f} s)"
    print(f"solve {timed.wall_s:.3f} s{compile_note}")
    return code


def _cmd_compare(args) -> int:

    from sff_jax._common.status import Status
    from sff_jax._solve.timed import METHODS, PEERS, default_model, solve_timed

    scenario = _scenario_from_args(args)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not methods:
        raise UsageError(f"--methods {args.methods!r}: give at least one method (choose from "
                         f"{', '.join(METHODS)})")
    for m in methods:
        if m not in METHODS:
            raise UsageError(f"--methods: unknown method {m!r} (choose from "
                             f"{', '.join(METHODS)})")
        check_solve_fits(m, scenario.n_steps)
        check_objective(m, scenario)
    if peers := [m for m in methods if m in PEERS]:
        try:
            import casadi  # noqa: F401
        except ImportError:
            raise UsageError(f"method {peers[0]} needs CasADi: pip install 'sff_jax[peer]'") \
                from None
    from sff_jax._runtime.progress import SolvePhases

    rows = []
    for m in methods:
        with SolvePhases(f"{m} on {scenario.name}", enabled=not args.quiet) as phases:
            timed = solve_timed(scenario, m, on_phase=phases.phase)
        sol = timed.solution
        fuel = _fuel_row(scenario, m, sol, args.quiet) if scenario.objective.cost == "fuel" else {}
        rows.append({**fuel,
            "method": m, "model": default_model(m, scenario),
            "status": Status(int(sol.status)).label, "iterations": int(sol.iterations),
            "effort": float(sol.effort), "delta_v": float(sol.delta_v),
            "terminal_position_error": float(sol.terminal_position_error),
            "rho_error_pct": float(sol.rho_error_pct), "wall_s": timed.wall_s,
            "compile_s": None if timed.compile_s != timed.compile_s else timed.compile_s,
        })
    ref = rows[0]["effort"]
    for row in rows:  # undefined (NaN, JSON null) when the first method's effort is 0
        row["effort_rel_to_first"] = ((row["effort"] - ref) / ref if ref != 0 and
                                      math.isfinite(ref) else float("nan"))
    code = _status_exit(r["status"] for r in rows)
    if args.json:
        _print_json({"scenario": scenario.name, "results": rows})
        return code
    print(f"scenario {scenario.name!r}: every terminal error re-simulated on the truth plant")
    if scenario.objective.cost == "fuel":
        norm = scenario.objective.fuel_norm(scenario.limits)
        print(f"fuel objective ({norm} norm): delta-v against the same method's energy optimum")
        print(f"{'method':<7} {'model':<7} {'status':<10} {'it':>3} {'fuel dv [km/s]':>15} "
              f"{'energy dv':>12} {'saving':>7} {'|dr_f| [km]':>11} {'solve [s]':>9}")
        for r in rows:
            print(f"{r['method']:<7} {r['model']:<7} {r['status']:<10} {r['iterations']:>3} "
                  f"{r['fuel_delta_v']:>15.9e} {r['energy_delta_v']:>12.6e} "
                  f"{r['saving_pct']:>6.1f}% {r['terminal_position_error']:>11.3e} "
                  f"{r['wall_s']:>9.3f}")
        return code
    print(f"{'method':<7} {'model':<7} {'status':<10} {'it':>3} {'effort [km2/s3]':>17} "
          f"{'rel. to first':>13} {'dv [km/s]':>10} {'|dr_f| [km]':>11} {'solve [s]':>9}")
    for r in rows:
        print(f"{r['method']:<7} {r['model']:<7} {r['status']:<10} {r['iterations']:>3} "
              f"{r['effort']:>17.10e} {r['effort_rel_to_first']:>13.2e} {r['delta_v']:>10.6f} "
              f"{r['terminal_position_error']:>11.3e} {r['wall_s']:>9.3f}")
    return code


def _fuel_row(scenario, method, sol, quiet) -> dict:
    """A fuel solve's Δv in its norm, the same method's energy optimum's and the saving."""
    import numpy as np

    from sff_jax._runtime.progress import SolvePhases
    from sff_jax._scenario.scenario import Objective
    from sff_jax._solve.timed import solve_timed

    norm = scenario.objective.fuel_norm(scenario.limits)

    def dv(controls):
        U = np.asarray(controls)
        size = np.abs(U).sum(axis=1) if norm == "box" else np.linalg.norm(U, axis=1)
        return float(size.sum() * scenario.dt_s)

    energy_scenario = scenario.replace(objective=Objective())
    with SolvePhases(f"{method} energy optimum", enabled=not quiet) as phases:
        energy = solve_timed(energy_scenario, method, on_phase=phases.phase).solution
    fuel, ref = dv(sol.controls), dv(energy.controls)
    return {"fuel_delta_v": fuel, "energy_delta_v": ref,
            "saving_pct": 100.0 * (1.0 - fuel / ref) if ref > 0 else float("nan")}


def _wait_for_every_process() -> bool:
    """In a multi-process sweep, wait until every process has written its chunks; True in the
    process that writes the directory-wide outputs (index 0, or the only one)."""
    import jax

    from sff_jax._runtime.distributed import barrier

    barrier("sff_jax sweep: every chunk written")
    return jax.process_index() == 0


def _cmd_sweep(args) -> int:
    import os

    from sff_jax._batch.sweep import (
        AXIS_ALIASES,
        SweepError,
        axis_key,
        read_sweep,
        run_sweep,
        summary,
        sweep_table,
    )

    if args.distributed:  # before anything starts JAX's backend
        from sff_jax._runtime.distributed import initialize_from_environment

        try:
            initialize_from_environment()
        except (ValueError, RuntimeError) as err:
            raise UsageError(f"--distributed: {err}") from None
    scenario = _scenario_from_args(args)
    if args.plot:  # before the sweep runs, not after it
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UsageError("--plot needs matplotlib: pip install 'sff_jax[plot]'") from None
    axes = {}
    try:
        for name in AXIS_ALIASES:  # the short flags (the table names them by their keys)
            if getattr(args, name) is not None:
                axes[name] = getattr(args, name)
        for item in args.axis or ():
            key, sep, spec = item.partition("=")
            if not sep or not spec.strip():
                raise SweepError(f"--axis {item!r}: expected KEY=SPEC, e.g. chief.e=0:0.5:11")
            key = axis_key(key.strip())
            if key in axes or any(axis_key(a) == key for a in axes):
                raise SweepError(f"axis {key} given twice")
            axes[key] = spec
        table = sweep_table(axes, j2=args.j2, samples=args.samples, seed=args.seed)
        meta = {"command_line": ["sff-jax", *(args.argv or [])], "seed": args.seed,
                "axes": axes, "j2": args.j2, "samples": args.samples}
        run_sweep(scenario, table, args.out, method=args.method, chunk=args.chunk,
                  resume=args.resume, metadata=meta, progress=not args.quiet,
                  model=args.model, scheme=args.scheme, guess=args.guess,
                  max_iter=args.max_iter, design=args.design, posing=args.posing)
        first = _wait_for_every_process()  # the summary is of the merged directory
        df = read_sweep(args.out)
    except SweepError as err:
        raise UsageError(str(err)) from None
    stats = summary(df, args.success_km)
    if args.csv and first:
        from sff_jax._batch.sweep_dir import CSV_FILE

        df.to_csv(os.path.join(args.out, CSV_FILE), index=False)
    figures = []
    if args.plot and first:
        from sff_jax._batch.plots import plot_sweep

        figures = plot_sweep(df, args.out)
    code = EXIT_OK if stats["converged"] == stats["scenarios"] else EXIT_NOT_CONVERGED
    if args.json:
        _print_json({"method": args.method, "out": args.out, "summary": stats,
                     "figures": figures})
        return code
    print(f"{args.method}: {stats['converged']}/{stats['scenarios']} converged", end="")
    if "tolerance_km" in stats:
        print(f", {stats['within_tolerance']} within {stats['tolerance_km']:g} km", end="")
    print(f" (success {100 * stats['success_rate']:.1f} %), results in {args.out}")
    if stats["left_out"]:
        print(f"quantiles over the {stats['converged']} converged scenarios "
              f"({stats['left_out']} not converged left out)")
    print(f"{'quantity':<26} {'5 %':>12} {'median':>12} {'95 %':>12}")
    for key, label in (("rho_error_pct", "%rho_e"), ("effort", "effort [km2/s3]"),
                       ("delta_v", "delta-v [km/s]"),
                       ("terminal_position_error", "truth terminal error [km]")):
        q = stats[key]
        print(f"{label:<26} {q['q05']:>12.4e} {q['q50']:>12.4e} {q['q95']:>12.4e}")
    for path in figures:
        print(f"figure: {path}")
    return code


def _int_list(flag: str, text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{flag} {text!r}: expected comma-separated integers") from None
    if not values or min(values) < 1:
        raise UsageError(f"{flag} {text!r}: expected positive integers")
    return values


def _cmd_bench(args) -> int:
    from sff_jax._batch.bench import BENCH_METHODS, format_bench, run_bench

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not methods:
        raise UsageError(f"--methods {args.methods!r}: give at least one method (choose from "
                         f"{', '.join(BENCH_METHODS)})")
    for m in methods:
        if m not in BENCH_METHODS:
            raise UsageError(f"--methods: unknown method {m!r} (choose from "
                             f"{', '.join(BENCH_METHODS)})")
    batches = _int_list("--batch", args.batch)
    ns = _int_list("--N", args.N)
    for m in methods:
        for n in ns:
            for batch in {1, max(batches)}:
                check_solve_fits(m.removesuffix("-euler"), n, None if batch == 1 else batch,
                                 what=f"bench {m} at --N {n} and --batch {batch}")
    if not 0 < args.limit_fraction:
        raise UsageError(f"--limit-fraction {args.limit_fraction}: must be > 0")
    objective = None
    if args.objective == "fuel" or args.norm is not None:
        from sff_jax._scenario.scenario import Objective

        if args.objective != "fuel":
            raise UsageError("--norm is the fuel cost's norm: give it with --objective fuel")
        for m in methods:
            check_objective(m.removesuffix("-euler"), Objective("fuel"))
        if args.limits is not None and args.norm not in (None, args.limits):
            raise UsageError(f"--norm {args.norm} with --limits {args.limits}: the fuel cost "
                             "and the thrust limit take the same norm")
        objective = Objective("fuel", args.norm)
    report = run_bench(methods, batches, ns, repeats=args.repeats, model=args.model,
                       progress=lambda msg: print(msg, file=sys.stderr, flush=True),
                       limits=args.limits, limit_fraction=args.limit_fraction,
                       objective=objective)
    if args.json:
        _print_json(report)
    else:
        print(format_bench(report))
    return EXIT_OK


def _cmd_grad(args) -> int:
    from sff_jax._autodiff.report import solve_gradient
    from sff_jax._scenario.keys import check_keys

    scenario = _scenario_from_args(args)
    keys = tuple(k.strip() for k in args.wrt.split(",") if k.strip())
    if not keys:
        raise UsageError("--wrt: give at least one scenario key, e.g. chief.e")
    check_keys(keys)
    if args.mode == "unrolled" and args.method not in ("mpsp", "gmpsp"):
        raise UsageError("--mode unrolled applies to mpsp and gmpsp only")
    if args.mode == "unrolled" and args.iterations is None:
        raise UsageError("--mode unrolled needs --iterations K (K >= 1)")
    if args.iterations is not None and args.mode != "unrolled":
        raise UsageError("--iterations applies to --mode unrolled only")
    if args.scheme and args.method != "mpsp":
        raise UsageError(f"--scheme does not apply to {args.method}")
    if (args.guess or args.max_iter is not None) and args.method not in ("mpsp", "gmpsp"):
        raise UsageError(f"--guess and --max-iter do not apply to {args.method}")
    # the gradient holds the forward solve's residuals, of every update when unrolled
    updates = args.iterations if args.mode == "unrolled" else 1
    check_solve_fits(args.method, 2 * updates * scenario.n_steps,
                     what=f"the gradient of {args.method} with N = {scenario.n_steps} steps"
                     + (f" through {updates} updates" if updates > 1 else ""))
    model = args.model or ("j2" if scenario.j2 else "kepler")
    record = solve_gradient(scenario, args.method, args.of, keys, model=model,
                            scheme=args.scheme or "rk4", mode=args.mode,
                            iterations=args.iterations, max_iter=args.max_iter,
                            guess=args.guess or "lqr", check=args.check)
    code = _status_exit([record["status"]])
    if args.json:
        _print_json(record)
        return code
    print(f"{args.method} on {scenario.name} ({model} model, {record['mode']}): {args.of} = "
          f"{record['value']:.10e}, status {record['status']}")
    header = f"{'key':<26} {'gradient':>17}"
    if args.check:
        header += f" {'finite diff.':>17} {'rel. error':>10}"
    print(header)
    for k in keys:
        line = f"{k:<26} {record['gradient'][k]:>17.9e}"
        if args.check:
            line += (f" {record['finite_difference'][k]:>17.9e}"
                     f" {record['relative_error'][k]:>10.1e}")
        print(line)
    print(f"time: solve {record['solve_s'] * 1e3:.1f} ms, value+gradient "
          f"{record['gradient_s'] * 1e3:.1f} ms ({record['gradient_over_solve']:.2f}x), "
          f"compile {record['compile_s']:.1f} s")
    return code


def _scenarios_arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax scenarios`: its description and arguments."""
    p.description = ("List the canonical scenario presets "
                     "(docs/scenario-file.md, presets); `scenarios show NAME` prints one as a "
                     "scenario file to start from (or as JSON with --json).")
    p.add_argument("action", nargs="?", choices=["show"], help="show: print one preset")
    p.add_argument("name", nargs="?", metavar="NAME", help="the preset to show")
    p.add_argument("--toml", action="store_true",
                   help="with show: print the preset as a scenario file (the default)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_scenarios)


def _simulate_arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax simulate`: its description and arguments."""
    from sff_jax._dynamics.model import MODELS

    p.description = ("Propagate the deputy's initial state with no control to "
                     "t_f and compare with the final relative orbit X*(t_f).")
    p.epilog = EXIT_STATUSES
    _add_scenario_args(p)
    p.add_argument("--model", choices=list(MODELS), default="truth",
                   help="dynamics model (default truth: the inertial plant)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_simulate)


def _solve_arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax solve`: its description and arguments."""
    from sff_jax._control.sdc import SDC_FORMS
    from sff_jax._solve.timed import METHODS

    p.description = ("Solve a reconfiguration with one method; every reported "
                     "terminal error is re-simulated on the truth plant.")
    p.epilog = EXIT_STATUSES
    p.add_argument("--method", required=True, choices=list(METHODS),
                   help="; ".join(f"{m.name}: {m.description}" for m in METHODS.values()))
    _add_scenario_args(p)
    _add_solver_args(p)
    p.add_argument("--sdc", choices=SDC_FORMS, default=None,
                   help="SDC factorisation for sdre/fsdre: 1 (thesis Method I, exact on an "
                   "eccentric Keplerian chief; default), 1-j2 (Method I with the J2 SDC model), "
                   "2 (Method II, circular chief) or 2-thesis (Method II as printed, with the "
                   "chief's nu-dot(t) and r_c(t))")
    p.add_argument("--integral", action="store_true", default=None,
                   help="sdre: integral action on the position error (thesis eq. 27)")
    _add_controller_args(p)
    p.add_argument("--controls-out", metavar="FILE.csv",
                   help="write the control history (t_s,ux,uy,uz; km/s^2, Hill frame)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (the phase and the time spent so far)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_solve)


def _compare_arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax compare`: its description and arguments."""
    p.description = ("Solve a scenario with several methods (each on its most "
                     "accurate model) and print effort, delta-v, truth-plant terminal error "
                     "and time side by side.")
    p.epilog = EXIT_STATUSES
    p.add_argument("--methods", default="mpsp,gmpsp",
                   help="comma-separated methods (default mpsp,gmpsp)")
    _add_scenario_args(p)
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (each method's phase and time so far)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_compare)


def _sweep_arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax sweep`: its description and arguments."""
    from sff_jax._batch.sweep_dir import CSV_FILE
    from sff_jax._solve.timed import METHODS

    p.description = ("Solve many variants of a base scenario, one compiled vmapped "
                     "call per chunk, results written chunk by chunk (Parquet) to --out. An "
                     "axis is START:STOP:COUNT (inclusive grid; grids combine as a full "
                     "product), one value, or with --samples uniform(lo,hi) / "
                     "normal(mean,std).")
    p.epilog = EXIT_STATUSES
    p.add_argument("--method", required=True,
                   choices=[m for m, spec in METHODS.items() if spec.jitted])
    _add_scenario_args(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    _add_solver_args(p)
    _add_controller_args(p)
    p.add_argument("--axis", action="append", metavar="KEY=SPEC",
                   help="sweep the scenario key KEY (repeatable), e.g. "
                        "--axis deputy.final.rho_km=5:95:7; keys: every numeric chief.*, "
                        "deputy.initial.*, deputy.final.*, plant.a_km, plant.e, weights.q, "
                        "weights.r, model.mu_km3_s2. The short flags below are aliases; the "
                        "Parquet columns are the keys")
    p.add_argument("--e", metavar="SPEC", help="chief eccentricity (= --axis chief.e=SPEC)")
    p.add_argument("--rho-f", dest="rho_f", metavar="SPEC", help="final rho [km]")
    p.add_argument("--theta0", metavar="SPEC", help="initial relative-orbit phase [deg]")
    p.add_argument("--a-km", dest="a_km", metavar="SPEC", help="chief semi-major axis [km]")
    p.add_argument("--i-deg", dest="i_deg", metavar="SPEC", help="chief inclination [deg]")
    p.add_argument("--theta-f", dest="theta_f", metavar="SPEC", help="final phase [deg]")
    p.add_argument("--plant-a", dest="plant_a", metavar="SPEC",
                   help="real plant's chief semi-major axis [km] (model uncertainty)")
    p.add_argument("--plant-e", dest="plant_e", metavar="SPEC",
                   help="real plant's chief eccentricity (model uncertainty)")
    p.add_argument("--j2", choices=("on", "off", "both"), default=None,
                   help="J2 on, off or both (doubles the rows); sets the plant's J2 too")
    p.add_argument("--samples", type=_int_at_least(1), default=None,
                   help="Monte-Carlo sample count (>= 1)")
    p.add_argument("--seed", type=_int_at_least(0), default=0,
                   help="Monte-Carlo seed (integer >= 0, default 0)")
    p.add_argument("--chunk", type=_int_at_least(1), default=256,
                   help="scenarios per compiled call (default 256; at most the row count)")
    p.add_argument("--resume", action="store_true", help="continue a killed sweep in --out")
    p.add_argument("--success-km", dest="success_km", type=_positive_float, default=None,
                   help="success also needs truth terminal position error <= this [km]")
    p.add_argument("--csv", action="store_true", help=f"also write {CSV_FILE} (all rows)")
    p.add_argument("--plot", action="store_true", help="write figures into --out")
    p.add_argument("--distributed", action="store_true",
                   help="start JAX's multi-controller runtime first (JAX_COORDINATOR_ADDRESS, "
                        "JAX_NUM_PROCESSES, JAX_PROCESS_ID, or SLURM/Open MPI detected): each "
                        "process solves the chunks i with i mod P = its index")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_sweep)


def _bench_arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax bench`: its description and arguments."""
    from sff_jax._dynamics.model import MODELS

    p.description = ("Per-iteration and per-solve times (medians, compile apart) "
                     "with iterations, effort and truth-plant error, on thesis-mpsp-ecc with "
                     "t_f = N s; batches vary the chief's eccentricity.")
    p.add_argument("--methods", default="mpsp,gmpsp",
                   help="comma-separated: mpsp (RK4 map), mpsp-euler, gmpsp, ipopt, fatrop, lqr, "
                   "sdre, fsdre (default mpsp,gmpsp); the peers ipopt and fatrop get ratio lines "
                   "against every other method at the same N and model (the peers run hcw, "
                   "kepler or j2)")
    p.add_argument("--batch", default="1", help="comma-separated batch sizes (default 1)")
    p.add_argument("--N", default="2000", help="comma-separated step counts (default 2000)")
    p.add_argument("--repeats", type=_int_at_least(1), default=3,
                   help="timed repeats (default 3)")
    p.add_argument("--model", choices=list(MODELS), default="kepler",
                   help="model every method runs on (default kepler)")
    p.add_argument("--limits", choices=["box", "ball"], default=None,
                   help="bounded problems: each scenario's u_max at --limit-fraction of its "
                   "unbounded MPSP-RK4 peak, in this norm (default: unbounded)")
    p.add_argument("--limit-fraction", type=float, default=0.8,
                   help="u_max as a fraction of the unbounded peak (default 0.8)")
    p.add_argument("--objective", choices=("energy", "fuel"), default=None,
                   help="fuel: every method solves the minimum-fuel problem, and MPSP and "
                   "G-MPSP the energy one too, for the ratio (docs/fuel.md)")
    p.add_argument("--norm", choices=("ball", "box"), default=None,
                   help="the fuel cost's norm (default: the --limits norm, else ball)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_bench)


def _grad_arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax grad`: its description and arguments."""
    from sff_jax._autodiff.report import GRAD_SOLVE_METHODS, OUTPUT_ALIASES, OUTPUTS
    from sff_jax._scenario.keys import SCENARIO_KEYS

    p.description = ("Gradient of effort, delta-v or the truth-plant terminal "
                     "error of a solve with respect to scenario-file keys (per the key's own "
                     "unit), implicit at the converged optimum (MPSP/G-MPSP) or through the "
                     "closed loop and the CARE (LQR/SDRE). Keys: " + ", ".join(SCENARIO_KEYS))
    p.epilog = EXIT_STATUSES
    p.add_argument("--method", required=True, choices=GRAD_SOLVE_METHODS)
    _add_scenario_args(p)
    p.add_argument("--of", required=True, choices=(*OUTPUTS, *OUTPUT_ALIASES),
                   help="effort [km2/s3], delta_v [km/s] or terminal_position_error [km] "
                        "(truth plant; alias terminal_error)")
    p.add_argument("--wrt", required=True, metavar="KEY[,KEY...]",
                   help="comma-separated scenario keys, e.g. chief.e,deputy.final.rho_km")
    _add_solver_args(p, model_default="j2 with J2 on, else kepler")
    p.add_argument("--mode", choices=("implicit", "unrolled"), default="implicit",
                   help="implicit (KKT at the optimum, default) or unrolled (--iterations K)")
    p.add_argument("--iterations", type=_int_at_least(1, MAX_ITERATIONS), default=None,
                   help="updates to differentiate through with --mode unrolled")
    p.add_argument("--check", action="store_true",
                   help="also central finite differences and the relative error per key")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_grad)


def _guide_arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax guide` (`sff_jax._cli.guide`)."""
    from sff_jax._cli.guide import guide_arguments

    guide_arguments(p)


COMMANDS = {
    "scenarios": ("list the scenario presets, or print one", _scenarios_arguments),
    "simulate": ("free drift of a scenario's initial state to t_f", _simulate_arguments),
    "solve": ("solve a transfer with one method", _solve_arguments),
    "compare": ("solve one scenario with several methods, side by side", _compare_arguments),
    "sweep": ("solve a grid or Monte-Carlo batch of scenarios", _sweep_arguments),
    "bench": ("time the methods at equal accuracy", _bench_arguments),
    "grad": ("gradient of a solve output w.r.t. scenario keys", _grad_arguments),
    "guide": ("Monte Carlo of closed-loop guidance under errors", _guide_arguments),
}
"""{command: (its one-line help, the function adding its description and arguments)}."""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The `sff-jax` argument parser. `only=None`: every command in full; `only=NAME`: that
    command in full and the others by name and help line alone (what `sff-jax --help` shows),
    so that building it imports only what that command needs."""
    parser = _Parser(prog="sff-jax", description="Differentiable satellite formation-flying "
                     "trajectory optimisation in JAX.", epilog=EXIT_STATUSES)
    parser.add_argument("--version", action="version", version=f"sff-jax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (help_line, add_arguments) in COMMANDS.items():
        p = sub.add_parser(name, help=help_line)
        if only is None or only == name:
            add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (`EXIT_OK` 0: every solve converged;
    `EXIT_NOT_CONVERGED` 3: a solve did not; `EXIT_BAD_INPUT` 2: bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(only=next((a for a in argv if not a.startswith("-")), ""))
    try:
        args = parser.parse_args(argv)
        if args.command is None:  # a bare `sff-jax`: what it can do
            parser.print_help()
            return EXIT_OK
        args.argv = argv
        if args.func not in (_cmd_bench, _cmd_scenarios):  # bench times compiles: cache off
            from sff_jax._runtime.compile_cache import enable_compilation_cache

            enable_compilation_cache()
        import numpy as np

        # Overflow in a reported metric of a diverged run is already reported by its status.
        with np.errstate(over="ignore", invalid="ignore"):
            return args.func(args)
    except (UsageError, ScenarioError, ResourceError) as err:
        print(f"sff-jax: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # Ctrl-C: one line, the shell's status for SIGINT
        print("sff-jax: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `sff-jax scenarios | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
