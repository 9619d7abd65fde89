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

import os
import signal
import sys

from sff_jax._cli import bench, compare, grad, guide, scenarios, simulate, solve, sweep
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


EXIT_INTERRUPTED = 130
"""Ctrl-C (SIGINT): the shell's status for it."""


def _interrupted(process: bool) -> int:
    """Report a Ctrl-C in one line. As the process's entry point (`process`), end the process
    here with `EXIT_INTERRUPTED`, once stdout and stderr are flushed, without the interpreter's
    teardown: a Ctrl-C during compilation leaves XLA's compile threads running, and tearing
    the interpreter down under them ended the process with a segmentation fault (139). What
    must survive an interrupt is on disk before this point: a sweep's chunks and metadata are
    written to a hidden name and renamed, and the unwinding that brought us here has already
    run the sweep's own clean-up (a fresh directory with no chunk is removed)."""
    print("sff-jax: interrupted", file=sys.stderr)
    if not process:
        return EXIT_INTERRUPTED
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(EXIT_INTERRUPTED)


class _Interrupts:
    """SIGINT as the process's entry point: raise `KeyboardInterrupt` as Python does, and
    remember it, so that an interrupt some library code swallowed still ends the command with
    status 130 once it returns (seen once in a sweep interrupted while compiling)."""

    received = False

    @classmethod
    def install(cls) -> None:
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, cls._handler)

    @classmethod
    def _handler(cls, signum, frame):
        cls.received = True
        raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (`EXIT_OK` 0: every solve converged;
    `EXIT_NOT_CONVERGED` 3: a solve did not; `EXIT_BAD_INPUT` 2: bad input). With `argv`
    None it is the process's entry point (the console script, `python -m sff_jax`), and a
    Ctrl-C ends the process with status 130 (`_interrupted`); with `argv` given it returns
    130."""
    argv_given = argv is not None
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv_given:
        _Interrupts.install()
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
            code = args.func(args)
        if _Interrupts.received:
            raise KeyboardInterrupt
        return code
    except KeyboardInterrupt:  # Ctrl-C: one line, the shell's status for SIGINT
        return _interrupted(process=not argv_given)
    except (UsageError, ScenarioError, ResourceError) as err:
        if _Interrupts.received:  # an error the interrupt caused
            return _interrupted(process=not argv_given)
        print(f"sff-jax: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # e.g. `sff-jax scenarios | head`
        sys.stderr.close()
        return 0
    except BaseException:
        if _Interrupts.received:  # e.g. a library's error from the interrupted call
            return _interrupted(process=not argv_given)
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
