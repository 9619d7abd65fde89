"""`sff-jax grad`: the gradient of a solve output with respect to scenario keys
(docs/gradients.md)."""

import argparse
import sys

from sff_jax._cli.common import (
    EXIT_OK,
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

CHECK_TOLERANCE = 1e-4
"""The largest relative error `--check` passes; above it the command exits `EXIT_CHECK_FAILED`.
Converged float64 solves check to 1e-7 … 1e-10 with the steps of `check_steps`
(docs/gradients.md), so 1e-4 fails only a gradient, or a difference, that is wrong."""

EXIT_CHECK_FAILED = 1
"""`grad --check`: a key's gradient and finite difference differ by more than
`CHECK_TOLERANCE` (relative); the table is still printed in full."""

def check_steps(values: dict[str, float]) -> dict[str, float]:
    """Each key's central-difference step: `CHECK_REL_STEP` of the key's own size
    (`sff_jax._autodiff.report.check_scales`)."""
    from sff_jax._autodiff.report import CHECK_REL_STEP, check_scales

    return {k: CHECK_REL_STEP * v for k, v in check_scales(values).items()}


def _check(scenario, args, keys, model, record) -> None:
    """Add `finite_difference`, `finite_difference_steps` and `relative_error` to `record`:
    `check_gradient` with each key's step from `check_steps`."""
    import numpy as np

    from sff_jax._autodiff.check import check_gradient
    from sff_jax._autodiff.report import CHECK_REL_STEP, output_function
    from sff_jax._scenario.keys import base_value

    f = output_function(scenario, args.method, args.of, keys, model=model,
                        scheme=args.scheme or "rk4", mode=args.mode, iterations=args.iterations,
                        max_iter=args.max_iter, guess=args.guess or "lqr")
    values = {k: base_value(scenario, k) for k in keys}
    steps = check_steps(values)
    # check_gradient's step is rel_step * max(|x|, scale): scale = step / CHECK_REL_STEP
    scale = np.array([steps[k] / CHECK_REL_STEP for k in keys])
    result = check_gradient(lambda x: f(x)[0], np.array(list(values.values())),
                            np.array([record["gradient"][k] for k in keys]),
                            rel_step=CHECK_REL_STEP, scale=scale)
    record["finite_difference"] = dict(zip(keys, map(float, result.finite_difference),
                                           strict=True))
    record["relative_error"] = dict(zip(keys, map(float, result.relative_error), strict=True))
    record["finite_difference_steps"] = dict(zip(keys, map(float, result.steps), strict=True))
    record["check_tolerance"] = CHECK_TOLERANCE
    record["check_passed"] = bool(result.max_relative_error <= CHECK_TOLERANCE)


def _keys(text: str) -> tuple[str, ...]:
    """The `--wrt` keys: comma-separated, none empty, none twice (checked against the key list
    by `check_keys`)."""
    keys = tuple(k.strip() for k in text.split(","))
    if not any(keys):
        raise UsageError("--wrt: give at least one scenario key, e.g. chief.e")
    if not all(keys):
        raise UsageError(f"--wrt {text!r}: an empty key (a stray comma?)")
    if twice := sorted({k for k in keys if keys.count(k) > 1}):
        raise UsageError(f"--wrt {text!r}: {', '.join(twice)} given twice")
    return keys


def run(args) -> int:
    from sff_jax._autodiff.report import solve_gradient
    from sff_jax._runtime.progress import SolvePhases
    from sff_jax._scenario.keys import check_keys

    scenario = scenario_from_args(args)
    keys = _keys(args.wrt)
    check_keys(keys)
    if args.mode == "unrolled" and args.method not in ("mpsp", "gmpsp"):
        raise UsageError("--mode unrolled applies to mpsp and gmpsp only")
    if args.mode == "unrolled" and args.iterations is None:
        raise UsageError("--mode unrolled needs --iterations K (K >= 1)")
    if args.iterations is not None and args.mode != "unrolled":
        raise UsageError("--iterations applies to --mode unrolled only")
    if args.mode == "unrolled" and scenario.limits is not None:
        raise UsageError("--mode unrolled: a scenario with [limits] is not supported (the "
                         "bounded update is a while loop); use --mode implicit")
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
    with SolvePhases(f"grad {args.method} on {scenario.name}",
                     enabled=not args.quiet) as phases:
        phases.phase("compiling and timing the value and gradient")
        record = solve_gradient(scenario, args.method, args.of, keys, model=model,
                                scheme=args.scheme or "rk4", mode=args.mode,
                                iterations=args.iterations, max_iter=args.max_iter,
                                guess=args.guess or "lqr", check=False)
        if args.check:
            phases.phase("finite differences (compiling and solving)")
            _check(scenario, args, keys, model, record)
    code = status_exit([record["status"]])
    if code == EXIT_OK and args.check and not record["check_passed"]:
        code = EXIT_CHECK_FAILED
        bad = [k for k in keys if not record["relative_error"][k] <= CHECK_TOLERANCE]
        print("sff-jax: the gradient check failed: relative error "
              + ", ".join(f"{record['relative_error'][k]:.1e} for {k}" for k in bad)
              + f", above {CHECK_TOLERANCE:g}", file=sys.stderr)
    if args.json:
        print_json(record)
        return code
    print(f"{args.method} on {scenario.name} ({model} model, {record['mode']}): {args.of} = "
          f"{record['value']:.10e}, status {record['status']}")
    header = f"{'key':<26} {'gradient':>17}"
    if args.check:
        header += f" {'finite diff.':>17} {'rel. error':>10} {'step':>9}"
    print(header)
    for k in keys:
        line = f"{k:<26} {record['gradient'][k]:>17.9e}"
        if args.check:
            line += (f" {record['finite_difference'][k]:>17.9e}"
                     f" {record['relative_error'][k]:>10.1e}"
                     f" {record['finite_difference_steps'][k]:>9.2e}")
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
    p.epilog = (EXIT_STATUSES + f" With --check, {EXIT_CHECK_FAILED}: a relative error above "
                f"{CHECK_TOLERANCE:g} (a converged solve whose gradient disagrees with its "
                "finite difference).")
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
                   help="also central finite differences (step 1e-4 of each key's value) and "
                        f"the relative error per key; exit status {EXIT_CHECK_FAILED} if one "
                        f"is above {CHECK_TOLERANCE:g}")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (the phase and the time spent so far)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


