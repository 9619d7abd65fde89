"""The method table the CLI, `sweep` and `bench` share: each CLI method name with its solver
object, the options it takes, and a timed solve (compile and run measured apart)."""

import dataclasses
import time
from collections.abc import Callable

import jax
import numpy as np

from sff_jax._dynamics.model import default_plant, get_model
from sff_jax._scenario.scenario import Scenario
from sff_jax._scoring.solution import Solution, verify_solution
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
    verifies_apart,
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


def solve_timed(scenario: Scenario, method: str = "lqr", *, max_iter: int | None = None,
                on_phase: Callable[[str], None] | None = None, **options) -> Timed:
    """`solve` of `scenario` with CLI `method` (a key of `METHODS`) and its options (`model`,
    `sdc`, `scheme`, `guess`, …; `max_iter` bounds MPSP/G-MPSP), compile and run timed apart.
    `on_phase(name)` is told each phase as it starts ("compiling", "solving")."""
    phase = on_phase or (lambda name: None)
    solver, model, guess = method_solver(method, max_iter=max_iter, **options)
    if not METHODS[method].jitted:
        phase("solving")
        t0 = time.perf_counter()
        solution = jax.block_until_ready(solve(scenario, solver, model=model))
        return Timed(solution=solution, compile_s=float("nan"),
                     wall_s=time.perf_counter() - t0)
    params = scenario.params()
    model = model or default_model(method, scenario)
    apart = verifies_apart(solver)  # shared by every solve of the same N (`compare`)

    def run(p):
        return solve(p, solver, model=model, guess=guess, verify=not apart)

    run.__name__ = f"solve_{method.replace('-', '_')}"  # names the compiled program
    phase("compiling")
    t0 = time.perf_counter()
    compiled = jax.jit(run).lower(params).compile()
    if apart:
        plant = default_plant(get_model(model))
        verify = _VERIFY.lower(compiled.out_info, params, plant).compile()
    t1 = time.perf_counter()
    phase("solving")
    solution = compiled(params)
    if apart:
        solution = verify(solution, params)
    solution = jax.block_until_ready(solution)
    t2 = time.perf_counter()
    return Timed(solution=solution, compile_s=t1 - t0, wall_s=t2 - t1)


_VERIFY = jax.jit(verify_solution, static_argnums=2)
"""The truth re-simulation of a CLI solve (built-in models: the plant is hashable)."""


def history_rows(solution: Solution) -> list[dict]:
    """The per-iteration history as JSON-ready rows (iteration 0 is the guess)."""
    hist = {k: np.asarray(v) for k, v in solution.history.items()}
    if not hist:
        return []
    n = int(solution.iterations) + 1
    return [{"iteration": i, **{k: float(v[i]) for k, v in hist.items()}} for i in range(n)]
