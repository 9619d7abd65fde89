"""`sff-jax bench`: per-iteration and per-solve times at equal accuracy (docs/performance.md)."""

import argparse
import sys

from sff_jax._cli.common import (
    EXIT_OK,
    UsageError,
    check_objective,
    int_at_least,
    method_list,
    print_json,
)
from sff_jax._cli.names import BENCH_METHODS, MODELS
from sff_jax._runtime.resources import check_solve_fits

DEFAULT_LIMIT_FRACTION = 0.8
"""`--limit-fraction`'s default: u_max at 80 % of the unbounded MPSP-RK4 peak."""


def _int_list(flag: str, text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{flag} {text!r}: expected comma-separated integers") from None
    if not values or min(values) < 1:
        raise UsageError(f"{flag} {text!r}: expected positive integers")
    return values


def run(args) -> int:
    from sff_jax._batch.bench import format_bench, run_bench

    methods = args.methods
    batches = _int_list("--batch", args.batch)
    ns = _int_list("--N", args.N)
    for m in methods:
        for n in ns:
            for batch in {1, max(batches)}:
                check_solve_fits(m.removesuffix("-euler"), n, None if batch == 1 else batch,
                                 what=f"bench {m} at --N {n} and --batch {batch}")
    if args.limit_fraction is not None and args.limits is None:
        raise UsageError("--limit-fraction sets the bounded problems' u_max: give it with "
                         "--limits box or --limits ball")
    limit_fraction = DEFAULT_LIMIT_FRACTION if args.limit_fraction is None else \
        args.limit_fraction
    if not 0 < limit_fraction:
        raise UsageError(f"--limit-fraction {limit_fraction}: must be > 0")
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
                       limits=args.limits, limit_fraction=limit_fraction,
                       objective=objective)
    if args.json:
        print_json(report)
    else:
        print(format_bench(report))
    return EXIT_OK



def arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax bench`: its description and arguments."""
    p.description = ("Per-iteration and per-solve times (medians, compile apart) "
                     "with iterations, effort and truth-plant error, on thesis-mpsp-ecc with "
                     "t_f = N s; batches vary the chief's eccentricity.")
    p.add_argument("--methods", type=method_list(BENCH_METHODS), default="mpsp,gmpsp",
                   help="comma-separated: mpsp (RK4 map), mpsp-euler, gmpsp, ipopt, fatrop, lqr, "
                   "sdre, fsdre (default mpsp,gmpsp); the peers ipopt and fatrop get ratio lines "
                   "against every other method at the same N and model (the peers run hcw, "
                   "kepler or j2)")
    p.add_argument("--batch", default="1", help="comma-separated batch sizes (default 1)")
    p.add_argument("--N", default="2000", help="comma-separated step counts (default 2000)")
    p.add_argument("--repeats", type=int_at_least(1), default=3,
                   help="timed repeats (default 3)")
    p.add_argument("--model", choices=list(MODELS), default="kepler",
                   help="model every method runs on (default kepler)")
    p.add_argument("--limits", choices=["box", "ball"], default=None,
                   help="bounded problems: each scenario's u_max at --limit-fraction of its "
                   "unbounded MPSP-RK4 peak, in this norm (default: unbounded)")
    p.add_argument("--limit-fraction", type=float, default=None,
                   help="with --limits: u_max as a fraction of the unbounded peak (default "
                        f"{DEFAULT_LIMIT_FRACTION:g})")
    p.add_argument("--objective", choices=("energy", "fuel"), default=None,
                   help="fuel: every method solves the minimum-fuel problem, and MPSP and "
                   "G-MPSP the energy one too, for the ratio (docs/fuel.md)")
    p.add_argument("--norm", choices=("ball", "box"), default=None,
                   help="the fuel cost's norm (default: the --limits norm, else ball)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


