"""`sff-jax grad`: the gradient of a solve output with respect to scenario keys
(docs/gradients.md)."""

import argparse

from sff_jax._cli.common import (
    EXIT_STATUSES,
    MAX_ITERATIONS,
    UsageError,
    add_scenario_args,
    add_solver_args,
    int_at_least,
    print_json,
    scenario_from_args,
    status_exit,
)
from sff_jax._cli.names import (
    GRAD_OUTPUT_ALIASES,
    GRAD_OUTPUTS,
    GRAD_SOLVE_METHODS,
    SCENARIO_KEYS,
)
from sff_jax._runtime.resources import check_solve_fits


def run(args) -> int:
    from sff_jax._autodiff.report import solve_gradient
    from sff_jax._scenario.keys import check_keys

    scenario = scenario_from_args(args)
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
    code = status_exit([record["status"]])
    if args.json:
        print_json(record)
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



def arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax grad`: its description and arguments."""
    p.description = ("Gradient of effort, delta-v or the truth-plant terminal "
                     "error of a solve with respect to scenario-file keys (per the key's own "
                     "unit), implicit at the converged optimum (MPSP/G-MPSP) or through the "
                     "closed loop and the CARE (LQR/SDRE). Keys: " + ", ".join(SCENARIO_KEYS))
    p.epilog = EXIT_STATUSES
    p.add_argument("--method", required=True, choices=GRAD_SOLVE_METHODS)
    add_scenario_args(p)
    p.add_argument("--of", required=True, choices=(*GRAD_OUTPUTS, *GRAD_OUTPUT_ALIASES),
                   help="effort [km2/s3], delta_v [km/s] or terminal_position_error [km] "
                        "(truth plant; alias terminal_error)")
    p.add_argument("--wrt", required=True, metavar="KEY[,KEY...]",
                   help="comma-separated scenario keys, e.g. chief.e,deputy.final.rho_km")
    add_solver_args(p, model_default="j2 with J2 on, else kepler")
    p.add_argument("--mode", choices=("implicit", "unrolled"), default="implicit",
                   help="implicit (KKT at the optimum, default) or unrolled (--iterations K)")
    p.add_argument("--iterations", type=int_at_least(1, MAX_ITERATIONS), default=None,
                   help="updates to differentiate through with --mode unrolled")
    p.add_argument("--check", action="store_true",
                   help="also central finite differences and the relative error per key")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


