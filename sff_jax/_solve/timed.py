"""The method table the CLI, `sweep` and `bench` share: each CLI method name with its solver
object, the options it takes, and a timed solve (compile and run measured apart)."""

import dataclasses
import time
from collections.abc import Callable

import jax
import numpy as np

from sff_jax._scenario.scenario import Scenario
from sff_jax._scoring.solution import Solution
from sff_jax._solve.solvers import (
    FATROP,
    GMPSP,
    IPOPT,
    LQR,
    LQRNN,
    MPSP,
    SDRE,
    AbstractSolver,
    FiniteSDRE,
    default_model_name,
    solve,
)


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """A method the CLI knows: its solver class, the CLI options it takes ("model", "guess",
    "options" for `--max-iter`, and the solver's own fields), and a one-line description."""

    name: str
    solver: type
    options: tuple[str, ...]
    description: str
    jitted: bool = True

    def make(self, *, max_iter: int | None = None, **fields) -> AbstractSolver:
        """The solver object with the given fields (`max_iter` for the iterative ones)."""
        if max_iter is not None:
            fields["max_iter"] = int(max_iter)
        return self.solver(**fields)


METHODS: dict[str, MethodSpec] = {m.name: m for m in (
    MethodSpec("lqr", LQR, ("model",), "infinite-time LQR tracking on HCW (ch. 4)"),
    MethodSpec("sdre", SDRE, ("model", "sdc", "design", "integral"),
               "infinite-time SDRE tracking, CARE every step (ch. 5.1)"),
    MethodSpec("fsdre", FiniteSDRE, ("model", "sdc"),
               "finite-time SDRE, hard terminal constraint (ch. 5.2)"),
    MethodSpec("mpsp", MPSP, ("model", "scheme", "guess", "options"),
               "MPSP on a discrete map, Euler or RK4 (ch. 6)"),
    MethodSpec("gmpsp", GMPSP, ("model", "guess", "options"),
               "G-MPSP, diffrax plant and vjp adjoint (ch. 7)"),
    MethodSpec("lqr-nn", LQRNN, ("model", "posing"),
               "nominal LQR + online NN identifier and costate networks (ch. 8)"),
    MethodSpec("ipopt", IPOPT, ("model",),
               "CasADi + IPOPT on the RK4-discretised problem (reference peer)", jitted=False),
    MethodSpec("fatrop", FATROP, ("model",),
               "CasADi + fatrop, the same problem stage-wise (structure-exploiting peer)",
               jitted=False),
)}


PEERS = tuple(name for name, spec in METHODS.items() if not spec.jitted)
"""The CasADi peers (host solvers, one scenario at a time): the methods that are not jitted."""


def default_model(method: str, scenario: Scenario) -> str:
    """The model a CLI method runs on by default (`default_model_name`)."""
    return default_model_name(METHODS[method].solver(), scenario)


def method_solver(method: str, *, max_iter: int | None = None, **options):
    """(solver object, model name or None, guess) for CLI `method` and its options; unknown
    methods and options that do not apply are refused (ValueError)."""
    try:
        spec = METHODS[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}: choose one of {', '.join(METHODS)}") \
            from None
    if max_iter is not None and "options" not in spec.options:
        raise ValueError(f"method {method!r} is not iterative: max_iter does not apply")
    unknown = set(options) - set(spec.options)
    if unknown:
        raise ValueError(f"method {method!r} takes no option {sorted(unknown)[0]!r} "
                         f"(options: {', '.join(spec.options)})")
    model = options.pop("model", None)
    guess = options.pop("guess", None) or "lqr"
    return spec.make(max_iter=max_iter, **options), model, guess


@dataclasses.dataclass(frozen=True)
class Timed:
    """A solution with its timings: `compile_s` (trace + XLA compile), `wall_s` (the solve)."""

    solution: Solution
    compile_s: float
    wall_s: float


def _prepared(scenario: Scenario, method: str, max_iter: int | None = None, **options):
    """The eager solve of `scenario` by CLI `method`, traced and lowered (`PreparedSolve`)."""
    from sff_jax._solve.programs import PreparedSolve
    from sff_jax._solve.solvers import DEFAULT_ADJOINT, _solve_body, checked_inputs

    solver, model, guess = method_solver(method, max_iter=max_iter, **options)
    model = checked_inputs(scenario, solver, model or default_model(method, scenario),
                           DEFAULT_ADJOINT, True)
    return PreparedSolve(_solve_body, scenario.params(), solver, model, guess,
                         DEFAULT_ADJOINT, True)


def precompile(scenario: Scenario, methods) -> float:
    """Trace the solves of `scenario` by every jitted method of `methods` (CLI names), then
    compile their programs side by side, the truth re-simulation once for all (`compare`).
    **Returns:** the wall time, s."""
    from sff_jax._solve.programs import precompile as compile_together

    t0 = time.perf_counter()
    compile_together([_prepared(scenario, m) for m in dict.fromkeys(methods)
                      if METHODS[m].jitted])
    return time.perf_counter() - t0


def solve_timed(scenario: Scenario, method: str = "lqr", *, max_iter: int | None = None,
                on_phase: Callable[[str], None] | None = None, **options) -> Timed:
    """`solve` of `scenario` with CLI `method` (a key of `METHODS`) and its options (`model`,
    `sdc`, `scheme`, `guess`, …; `max_iter` bounds MPSP/G-MPSP), compile and run timed apart
    (`compile_s`: tracing, lowering and compiling, or loading the stored program; 0 when this
    process has it already). `on_phase(name)` is told each phase as it starts ("compiling",
    "solving")."""
    phase = on_phase or (lambda name: None)
    if not METHODS[method].jitted:
        solver, model, _ = method_solver(method, max_iter=max_iter, **options)
        phase("solving")
        t0 = time.perf_counter()
        solution = jax.block_until_ready(solve(scenario, solver, model=model))
        return Timed(solution=solution, compile_s=float("nan"),
                     wall_s=time.perf_counter() - t0)
    phase("compiling")
    t0 = time.perf_counter()
    prepared = _prepared(scenario, method, max_iter, **options).compile()
    t1 = time.perf_counter()
    phase("solving")
    solution = jax.block_until_ready(prepared.run())
    t2 = time.perf_counter()
    return Timed(solution=solution, compile_s=t1 - t0, wall_s=t2 - t1)


def history_rows(solution: Solution) -> list[dict]:
    """The per-iteration history as JSON-ready rows (iteration 0 is the guess)."""
    hist = {k: np.asarray(v) for k, v in solution.history.items()}
    if not hist:
        return []
    n = int(solution.iterations) + 1
    return [{"iteration": i, **{k: float(v[i]) for k, v in hist.items()}} for i in range(n)]
