"""`sff-jax compare`: several methods on one scenario, side by side."""

import argparse
import dataclasses
import math

from sff_jax._cli.common import (
    EXIT_STATUSES,
    UsageError,
    add_scenario_args,
    check_objective,
    method_list,
    print_json,
    scenario_from_args,
    status_exit,
)
from sff_jax._cli.names import JITTED_METHODS, METHODS, PEERS
from sff_jax._runtime.resources import check_solve_fits


def run(args) -> int:

    from sff_jax._common.status import Status
    from sff_jax._solve.timed import default_model, precompile, solve_timed

    scenario = scenario_from_args(args)
    methods = args.methods
    for m in methods:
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
    jitted = list(dict.fromkeys(m for m in methods if m in JITTED_METHODS))
    shared_compile_s = None
    if len(jitted) > 1:  # compiled side by side, the truth re-simulation once for all
        with SolvePhases(f"{', '.join(jitted)} on {scenario.name}",
                         enabled=not args.quiet) as phases:
            phases.phase("compiling")
            shared_compile_s = precompile(scenario, jitted)
    for m in methods:
        with SolvePhases(f"{m} on {scenario.name}", enabled=not args.quiet) as phases:
            timed = solve_timed(scenario, m, on_phase=phases.phase)
        if shared_compile_s is not None and m in jitted:  # its share: the compile together
            timed = dataclasses.replace(timed, compile_s=shared_compile_s)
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
    code = status_exit(r["status"] for r in rows)
    if args.json:
        print_json({"scenario": scenario.name, "results": rows})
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



def arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax compare`: its description and arguments."""
    p.description = ("Solve a scenario with several methods (each on its most "
                     "accurate model) and print effort, delta-v, truth-plant terminal error "
                     "and time side by side.")
    p.epilog = EXIT_STATUSES
    p.add_argument("--methods", type=method_list(METHODS), default="mpsp,gmpsp",
                   help="comma-separated methods (default mpsp,gmpsp)")
    add_scenario_args(p)
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (each method's phase and time so far)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


