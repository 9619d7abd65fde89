"""`sff-jax guide`: Monte Carlo of guided flights on the truth plant under the scenario's
`[errors]` (docs/guidance.md)."""

import argparse
import dataclasses
import os
import tempfile

from sff_jax._cli.common import (
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    MAX_ITERATIONS,
    UsageError,
    add_scenario_args,
    check_output_file,
    int_at_least,
    positive_float,
    print_json,
    scenario_from_args,
    write_controls_csv,
)
from sff_jax._cli.names import MODELS

BUNDLE_RUNS = 20
"""Runs per method drawn in the trajectory bundle (`--plot`)."""


def guide_arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax guide`: its description and arguments."""
    from sff_jax._guidance.names import DEFAULT_REPLAN_ITERATIONS, GUIDE_METHODS
    from sff_jax._scenario.scenario import ERROR_KEYS

    p.description = (
        "Fly a transfer closed loop on the truth plant under navigation, thrust, initial-state "
        "and model errors ([errors] of the scenario file, or --error), --runs times with "
        "seeded draws, and report the terminal miss and delta-v statistics. mpsp and gmpsp "
        "re-plan the remaining horizon from the estimated state every --every-s seconds; "
        "mpsp-open and gmpsp-open fly their first plan out; lqr, sdre, fsdre and lqr-nn "
        "feed the estimate back every step. Methods named together see the same draws. "
        "Rows (one per method and run) go to --out as a Parquet dataset, resumable.")
    p.epilog = ("exit status: 0 if every first plan converged, no re-plan diverged, failed "
                "or was infeasible, and every plant integration succeeded; 3 otherwise; 2 bad "
                "input. A re-plan ending max_iterations has spent its --replan-iterations "
                "budget, as designed; a re-plan that diverged or failed is not flown (the "
                "previous plan goes on). --json writes NaN and infinity as null.")
    p.add_argument("--method", required=True, metavar="M[,M...]",
                   help=f"comma-separated, from {', '.join(GUIDE_METHODS)}")
    add_scenario_args(p)
    p.add_argument("--error", action="append", metavar="KEY=VALUE",
                   help="set an [errors] key (repeatable): " + "; ".join(
                       f"{k}: {v}" for k, v in ERROR_KEYS.items()).replace("%", "%%"))
    p.add_argument("--every-s", dest="every_s", type=positive_float, default=100.0,
                   help="guidance interval [s], a whole number of control steps (default 100)")
    p.add_argument("--min-horizon-s", dest="min_horizon_s", type=positive_float, default=None,
                   help="no re-plan with less than this left [s] (default --every-s)")
    p.add_argument("--replan-iterations", dest="replan_iterations",
                   type=int_at_least(1, 1000), default=DEFAULT_REPLAN_ITERATIONS,
                   help=f"update budget of a re-plan (default {DEFAULT_REPLAN_ITERATIONS})")
    p.add_argument("--open-loop", action="store_true",
                   help="mpsp, gmpsp: fly the first plan with no re-plans (the same as "
                        "naming mpsp-open, gmpsp-open)")
    p.add_argument("--runs", type=int_at_least(1, 10_000_000), default=100,
                   help="runs per method (default 100)")
    p.add_argument("--seed", type=int_at_least(0, 2**32 - 1), default=0,
                   help="the draws' seed (default 0): run r draws from "
                        "fold_in(PRNGKey(seed), r)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="output directory (Parquet dataset); default: none kept")
    p.add_argument("--resume", action="store_true", help="continue a killed run in --out")
    p.add_argument("--chunk", type=int_at_least(1), default=64,
                   help="runs per compiled call (default 64)")
    p.add_argument("--model", choices=list(MODELS), default=None,
                   help="model the method plans on (default truth); guided flights fly on "
                        "the truth plant, feedback controllers on this model")
    p.add_argument("--max-iter", type=int_at_least(1, MAX_ITERATIONS), default=None,
                   help="update budget of the first MPSP/G-MPSP plan (default 30)")
    p.add_argument("--controls-out", metavar="FILE.csv", default=None,
                   help="with --runs 1 and one method: the acceleration applied to the "
                        "deputy (thrust after actuation errors plus the unmodelled one) as "
                        "t_s,ux,uy,uz, and the true initial state in FILE.initial_state.csv")
    p.add_argument("--plot", action="store_true",
                   help="write the miss scatter, delta-v histogram and trajectory bundle "
                        "into --out (needs matplotlib: sff_jax[plot])")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true",
                   help="print one JSON document: every run's row and the summary")
    p.set_defaults(func=cmd_guide)


def _errors(scenario, items):
    """The scenario with its [errors] updated by the --error KEY=VALUE items."""
    from sff_jax._scenario.scenario import ERROR_KEYS, Errors

    if not items:
        return scenario
    values = dataclasses.asdict(scenario.errors or Errors())
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip().removeprefix("errors.")
        if not sep:
            raise UsageError(f"--error {item!r}: expected KEY=VALUE, e.g. nav_r_km=0.001")
        if key not in ERROR_KEYS:
            raise UsageError(f"--error {key}: unknown key (allowed: {', '.join(ERROR_KEYS)})")
        try:
            values[key] = float(text)
        except ValueError:
            raise UsageError(f"--error {key}={text!r}: not a number") from None
    return scenario.replace(errors=Errors(**values))


def _methods(text: str) -> list[str]:
    from sff_jax._guidance.names import GUIDE_METHODS

    methods = [m.strip() for m in text.split(",")]
    for m in methods:
        if m not in GUIDE_METHODS:
            raise UsageError(f"--method {m or '(empty)'}: choose from {', '.join(GUIDE_METHODS)}")
    if len(set(methods)) != len(methods):
        raise UsageError(f"--method {text}: a method is named twice")
    return methods


def cmd_guide(args) -> int:
    from sff_jax._batch.sweep_dir import SweepError
    from sff_jax._guidance.flight import Guidance
    from sff_jax._guidance.names import GUIDED

    scenario = _errors(scenario_from_args(args), args.error)
    methods = _methods(args.method)
    if args.open_loop:
        methods = [f"{m}-open" if m in GUIDED else m for m in methods]
        if len(set(methods)) != len(methods):
            raise UsageError("--open-loop: the method list then names an open-loop method "
                             "twice")
    if args.controls_out is not None:
        if args.runs != 1 or len(methods) != 1:
            raise UsageError("--controls-out needs --runs 1 and one --method")
        check_output_file("--controls-out", args.controls_out)
        check_output_file("--controls-out", initial_state_path(args.controls_out))
    if args.resume and args.out is None:
        raise UsageError("--resume needs --out DIR")
    if args.plot:
        if args.out is None:
            raise UsageError("--plot writes its figures into --out: give --out DIR")
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UsageError("--plot needs matplotlib: pip install 'sff_jax[plot]'") from None
    try:
        guidance = Guidance(every_s=args.every_s, min_horizon_s=args.min_horizon_s,
                            replan_iterations=args.replan_iterations)
        guidance.schedule(scenario.n_steps, scenario.dt_s)
    except ValueError as err:
        raise UsageError(str(err).replace("every_s", "--every-s")) from None
    meta = {"command_line": ["sff-jax", *(args.argv or [])]}
    try:
        if args.out is None:
            with tempfile.TemporaryDirectory(prefix="sff_jax_guide_") as tmp:
                df, stats = _fly(scenario, methods, guidance, args, os.path.join(tmp, "r"),
                                 meta)
        else:
            df, stats = _fly(scenario, methods, guidance, args, args.out, meta)
    except SweepError as err:
        raise UsageError(str(err)) from None
    from sff_jax._guidance.floor import navigation_floor

    floor = navigation_floor(scenario, guidance) if any(
        m in GUIDED for m in methods) else None
    figures = _plots(scenario, methods, guidance, args, df, floor) if args.plot else []
    if args.controls_out is not None:
        _controls_out(scenario, methods[0], guidance, args)
    failed = ("diverged", "failed", "infeasible")
    bad = ((~df["success"].astype(bool)) | df["replan_status"].isin(failed)
           | ~df["plan_status"].isin(["converged", "none"]))
    code = EXIT_NOT_CONVERGED if bool(bad.any()) else EXIT_OK
    if args.json:
        rows = []
        for row in df.to_dict("records"):
            from sff_jax._guidance.monte_carlo import TERMINAL_COLUMNS

            row["terminal_error"] = [row.pop(c) for c in TERMINAL_COLUMNS]
            rows.append({k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()})
        print_json({"scenario": scenario.name, "out": args.out, "every_s": args.every_s,
                     "errors": dataclasses.asdict(scenario.errors) if scenario.errors else {},
                     "rows": rows, "summary": stats, "navigation_floor": floor,
                     "figures": figures})
        return code
    print(format_summary(scenario, stats, floor, args.every_s))
    for path in figures:
        print(f"figure: {path}")
    if args.out is not None:
        print(f"rows in {args.out}")
    return code


def _fly(scenario, methods, guidance, args, out, meta):
    from sff_jax._guidance.monte_carlo import guide_summary, read_guide, run_guide

    run_guide(scenario, out, methods=methods, runs=args.runs, seed=args.seed,
              guidance=guidance, model=args.model, max_iter=args.max_iter, chunk=args.chunk,
              resume=args.resume, progress=not args.quiet, metadata=meta)
    df = read_guide(out)
    return df, guide_summary(df)


def _flights(scenario, method, guidance, args, runs):
    """The full `Flight`s of the first `runs` runs of `method` (for files)."""
    from sff_jax._guidance.monte_carlo import first_flights

    return first_flights(method, scenario, guidance, runs, model=args.model,
                         max_iter=args.max_iter, seed=args.seed)


def _plots(scenario, methods, guidance, args, df, floor):
    import numpy as np

    from sff_jax._guidance.monte_carlo import trajectory_path
    from sff_jax._guidance.plots import plot_guide

    bundles = {}
    for m in methods:
        path = trajectory_path(args.out, m)
        if os.path.exists(path):
            bundles[m] = np.load(path)[:BUNDLE_RUNS]
    return plot_guide(df, args.out, bundles, floor)


def _controls_out(scenario, method, guidance, args) -> None:
    import numpy as np


    flight = _flights(scenario, method, guidance, args, 1)
    applied = np.asarray(flight.controls[0]) + np.asarray(flight.disturbance[0])[None]
    write_controls_csv(args.controls_out, scenario.dt_s * np.arange(scenario.n_steps + 1),
                        applied)
    path = initial_state_path(args.controls_out)
    try:
        np.savetxt(path, np.asarray(flight.initial_state[0])[None], delimiter=",",
                   header="x_km,xdot_km_s,y_km,ydot_km_s,z_km,zdot_km_s", comments="",
                   fmt="%.17g")
    except OSError as err:
        raise UsageError(f"--controls-out {path}: cannot write ({err.strerror})") from None


def initial_state_path(controls_path: str) -> str:
    """Where `--controls-out FILE.csv` puts the true initial state: FILE.initial_state.csv."""
    root, _ = os.path.splitext(controls_path)
    return f"{root}.initial_state.csv"


def format_summary(scenario, stats: dict, floor: dict | None, every_s: float) -> str:
    """The text table of `sff-jax guide`: per method the median and 99th-percentile miss
    (km) and miss velocity (km/s), the mean and 99th-percentile Δv (km/s), and the re-plans'
    worst statuses; then the navigation floor."""
    lines = [f"scenario {scenario.name!r}: guided on the truth plant, re-plans every "
             f"{every_s:g} s; {next(iter(stats.values()))['runs']} runs per method"]
    lines.append(f"{'method':<11} {'miss p50 [km]':>13} {'miss p99 [km]':>13} "
                 f"{'v-miss p50':>11} {'dv mean':>10} {'dv p99':>10}  re-plans")
    for method, s in stats.items():
        replans = ", ".join(f"{k} {v}" for k, v in s["replan_status"].items())
        lines.append(f"{method:<11} {s['miss_km']['p50']:>13.3e} {s['miss_km']['p99']:>13.3e} "
                     f"{s['miss_v_km_s']['p50']:>11.3e} {s['delta_v']['mean']:>10.6f} "
                     f"{s['delta_v']['p99']:>10.6f}  {replans}")
    if floor is not None:
        lines.append(f"navigation floor at the last re-plan (t = {floor['last_replan_s']:g} s): "
                     f"median {floor['p50']:.3e} km, p99 {floor['p99']:.3e} km")
    return "\n".join(lines)
