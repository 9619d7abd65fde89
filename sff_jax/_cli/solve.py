"""`sff-jax solve`: one method on one scenario, its terminal error re-simulated on the truth
plant."""

import argparse
import math

from sff_jax._cli import names
from sff_jax._cli.common import (
    EXIT_STATUSES,
    STATE_LABELS,
    UsageError,
    add_controller_args,
    add_scenario_args,
    add_solver_args,
    check_objective,
    check_output_file,
    print_json,
    scenario_from_args,
    status_exit,
    write_controls_csv,
)
from sff_jax._runtime.resources import check_solve_fits


def run(args) -> int:
    import numpy as np

    from sff_jax._common.status import Status
    from sff_jax._solve.timed import METHODS, PEERS, default_model, history_rows, solve_timed

    scenario = scenario_from_args(args)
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
        check_output_file("--controls-out", args.controls_out)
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
        write_controls_csv(args.controls_out, sol.ts, sol.controls)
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
    code = status_exit([status.label])
    if args.json:
        print_json(record)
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



def arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax solve`: its description and arguments."""
    p.description = ("Solve a reconfiguration with one method; every reported "
                     "terminal error is re-simulated on the truth plant.")
    p.epilog = EXIT_STATUSES
    p.add_argument("--method", required=True, choices=list(names.METHODS),
                   help="; ".join(f"{name}: {text}" for name, text in names.METHODS.items()))
    add_scenario_args(p)
    add_solver_args(p)
    p.add_argument("--sdc", choices=names.SDC_FORMS, default=None,
                   help="SDC factorisation for sdre/fsdre: 1 (thesis Method I, exact on an "
                   "eccentric Keplerian chief; default), 1-j2 (Method I with the J2 SDC model), "
                   "2 (Method II, circular chief) or 2-thesis (Method II as printed, with the "
                   "chief's nu-dot(t) and r_c(t))")
    p.add_argument("--integral", action="store_true", default=None,
                   help="sdre: integral action on the position error (thesis eq. 27)")
    add_controller_args(p)
    p.add_argument("--controls-out", metavar="FILE.csv",
                   help="write the control history (t_s,ux,uy,uz; km/s^2, Hill frame)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (the phase and the time spent so far)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


