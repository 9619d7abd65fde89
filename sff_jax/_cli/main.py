"""Command-line interface: `sff-jax` / `python -m sff_jax` (docs/cli.md).

Exit statuses (`EXIT_*`): 0 when every solve of the command converged; 3 when any ended
`max_iterations`, `diverged`, `failed` or `infeasible` (the output is still printed); 2 for bad
input, which is refused before any compute with one line, `sff-jax: error: ...`, naming the key
or flag and the rule. `--json` prints exactly one JSON document (RFC 8259) on stdout: NaN and
±infinity, which JSON cannot hold, are written as `null`.

Each command is a module of this package (`scenarios`, `simulate`, `solve`, `compare`, `sweep`,
`bench`, `grad`, `guide`) with `arguments(parser)` and `run(args)`; what they share is
`sff_jax._cli.common`. `main` builds in full just the parser of the command it was given
(`build_parser(only=...)`), and no parser imports JAX, so `sff-jax`, `--help`, `--version`,
every `COMMAND --help` and `sff-jax scenarios` answer without it.
"""

import sys

from sff_jax._cli import (
    bench,
    compare,
    grad,
    guide,
    interrupt,
    scenarios,
    simulate,
    solve,
    sweep,
)
from sff_jax._cli.common import (  # noqa: F401  (re-exported: the exit statuses)
    EXIT_BAD_INPUT,
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    EXIT_STATUSES,
    Parser,
    UsageError,
)
from sff_jax._runtime.resources import ResourceError
from sff_jax._scenario.scenario import ScenarioError
from sff_jax._version import __version__

COMMANDS = {
    "scenarios": ("list the scenario presets, or print one", scenarios.arguments),
    "simulate": ("free drift of a scenario's initial state to t_f", simulate.arguments),
    "solve": ("solve a transfer with one method", solve.arguments),
    "compare": ("solve one scenario with several methods, side by side", compare.arguments),
    "sweep": ("solve a grid or Monte-Carlo batch of scenarios", sweep.arguments),
    "bench": ("time the methods at equal accuracy", bench.arguments),
    "grad": ("gradient of a solve output w.r.t. scenario keys", grad.arguments),
    "guide": ("Monte Carlo of closed-loop guidance under errors", guide.guide_arguments),
}
"""{command: (its one-line help, the function adding its description and arguments)}."""

NO_CACHE = ("scenarios", "bench")
"""Commands that do not turn the persistent compilation cache on (bench times compiles)."""


def build_parser(only: str | None = None) -> Parser:
    """The `sff-jax` argument parser. `only=None`: every command in full; `only=NAME`: that
    command in full and the others by name and help line alone (what `sff-jax --help` shows)."""
    parser = Parser(prog="sff-jax", description="Differentiable satellite formation-flying "
                    "trajectory optimisation in JAX.", epilog=EXIT_STATUSES)
    parser.add_argument("--version", action="version", version=f"sff-jax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name, (help_line, add_arguments) in COMMANDS.items():
        p = sub.add_parser(name, help=help_line)
        if only is None or only == name:
            add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (`EXIT_OK` 0: every solve converged;
    `EXIT_NOT_CONVERGED` 3: a solve did not; `EXIT_BAD_INPUT` 2: bad input). With `argv`
    None it is the process's entry point (the console script, `python -m sff_jax`), and a
    Ctrl-C ends the process at once with status 130 (`sff_jax._cli.interrupt`); called with
    `argv`, a `KeyboardInterrupt` returns 130."""
    if argv is None:  # the process's entry point: Ctrl-C ends it at once, status 130
        interrupt.install()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(only=next((a for a in argv if not a.startswith("-")), ""))
    try:
        args = parser.parse_args(argv)
        if args.command is None:  # a bare `sff-jax`: what it can do
            parser.print_help()
            return EXIT_OK
        args.argv = argv
        if args.command not in NO_CACHE:
            from sff_jax._runtime.compile_cache import enable_compilation_cache

            enable_compilation_cache()
        import numpy as np

        # Overflow in a reported metric of a diverged run is already reported by its status.
        with np.errstate(over="ignore", invalid="ignore"):
            return args.func(args)
    except (UsageError, ScenarioError, ResourceError) as err:
        print(f"sff-jax: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # called in-process (`main(argv)`): one line, 130
        print("sff-jax: interrupted", file=sys.stderr)
        return interrupt.EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `sff-jax scenarios | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
