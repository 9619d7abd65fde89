"""`sff-jax sweep`: a grid or Monte-Carlo batch of scenarios, written to a Parquet directory
(docs/sweeps.md)."""

import argparse
import os

from sff_jax._cli.common import (
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    EXIT_STATUSES,
    UsageError,
    add_controller_args,
    add_scenario_args,
    add_solver_args,
    int_at_least,
    positive_float,
    print_json,
    scenario_from_args,
)
from sff_jax._cli.interrupt import on_interrupt
from sff_jax._cli.names import JITTED_METHODS


def _wait_for_every_process() -> bool:
    """In a multi-process sweep, wait until every process has written its chunks; True in the
    process that writes the directory-wide outputs (index 0, or the only one)."""
    import jax

    from sff_jax._runtime.distributed import barrier

    barrier("sff_jax sweep: every chunk written")
    return jax.process_index() == 0


def _fresh_start_cleanup(out: str):
    """What Ctrl-C removes of a sweep into `out` (`sff_jax._cli.interrupt.on_interrupt`): this
    process's lock file; and if `out` held no sweep before this run and holds no chunk yet, the
    metadata this run wrote and the directories it created (`--out a/b`: both, if new), as
    `run_sweep` does when it fails before its first chunk."""
    from sff_jax._batch.sweep_dir import (
        chunk_files,
        metadata_path,
        missing_directories,
        remove_directories,
    )

    created = missing_directories(out)
    fresh = bool(created) or not os.path.exists(metadata_path(out))

    def cleanup() -> None:
        if not os.path.isdir(out):
            return
        for name in os.listdir(out):  # this process's lock: no "stale lock" on --resume
            if name.startswith(".lock-") and _held_by_me(os.path.join(out, name)):
                os.remove(os.path.join(out, name))
        if not fresh or chunk_files(out):
            return
        for name in os.listdir(out):
            if name == "_metadata.json" or name.startswith("._metadata.json"):
                os.remove(os.path.join(out, name))
        remove_directories(created)
    return cleanup


def _held_by_me(lock_file: str) -> bool:
    """Whether the sweep lock file `lock_file` records this process as its holder."""
    import json

    try:
        with open(lock_file, encoding="utf-8") as f:
            return json.load(f).get("pid") == os.getpid()
    except (OSError, ValueError, AttributeError):
        return False


def run(args) -> int:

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
    scenario = scenario_from_args(args)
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
        with on_interrupt(_fresh_start_cleanup(args.out)):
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
        print_json({"method": args.method, "out": args.out, "summary": stats,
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



def axis_keys_text() -> str:
    """The sweep axes' keys from their registry (`AXES`), in its order, a section's keys
    grouped: `chief.{a_km,e,...}, ..., limits.u_max_km_s2`."""
    from sff_jax._batch.axes import AXES

    groups: dict[str, list[str]] = {}
    for key in AXES:
        section, _, name = key.rpartition(".")
        groups.setdefault(section, []).append(name)
    return ", ".join(f"{s}.{names[0]}" if len(names) == 1 else f"{s}.{{{','.join(names)}}}"
                     for s, names in groups.items())


def arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax sweep`: its description and arguments."""
    from sff_jax._batch.sweep_dir import CSV_FILE

    p.description = ("Solve many variants of a base scenario, one compiled vmapped "
                     "call per chunk, results written chunk by chunk (Parquet) to --out. An "
                     "axis is START:STOP:COUNT (inclusive grid; grids combine as a full "
                     "product), one value, or with --samples uniform(lo,hi) / "
                     "normal(mean,std).")
    p.epilog = EXIT_STATUSES
    p.add_argument("--method", required=True,
                   choices=JITTED_METHODS)
    add_scenario_args(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_solver_args(p)
    add_controller_args(p)
    p.add_argument("--axis", action="append", metavar="KEY=SPEC",
                   help="sweep the scenario key KEY (repeatable), e.g. "
                        "--axis deputy.final.rho_km=5:95:7; keys: " + axis_keys_text() + ". "
                        "Rows run over the keys in this order, the last one fastest (and "
                        "model.j2 of --j2 both faster still), whatever the order given. The "
                        "short flags below are aliases; the Parquet columns are the keys")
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
    p.add_argument("--samples", type=int_at_least(1), default=None,
                   help="Monte-Carlo sample count (>= 1)")
    p.add_argument("--seed", type=int_at_least(0), default=0,
                   help="Monte-Carlo seed (integer >= 0, default 0)")
    p.add_argument("--chunk", type=int_at_least(1), default=256,
                   help="scenarios per compiled call (default 256; at most the row count)")
    p.add_argument("--resume", action="store_true", help="continue a killed sweep in --out")
    p.add_argument("--success-km", dest="success_km", type=positive_float, default=None,
                   help="success also needs truth terminal position error <= this [km]")
    p.add_argument("--csv", action="store_true", help=f"also write {CSV_FILE} (all rows)")
    p.add_argument("--plot", action="store_true",
                   help="write figures into --out (needs matplotlib: pip install "
                        "'sff_jax[plot]')")
    p.add_argument("--distributed", action="store_true",
                   help="start JAX's multi-controller runtime first (JAX_COORDINATOR_ADDRESS, "
                        "JAX_NUM_PROCESSES, JAX_PROCESS_ID, or SLURM/Open MPI detected): each "
                        "process solves the chunks i with i mod P = its index")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


