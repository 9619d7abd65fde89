"""`solve`: one entry point over every method, with compile and run time measured apart."""

import dataclasses
import time

import jax
import numpy as np

from ._baseline import solve_fsdre, solve_lqr, solve_sdre
from ._gmpsp import solve_gmpsp
from ._lqr_nn import solve_lqr_nn
from ._mpsp import solve_mpsp
from ._scenario import Scenario
from ._solution import Solution, score
from ._static_programming import IterationOptions
from ._status import Status


def _ipopt_solution(params, *, scenario: Scenario, model: str) -> Solution:
    import jax.numpy as jnp

    from ._ipopt import solve_ipopt

    result = solve_ipopt(scenario, model)
    status = Status.CONVERGED if result.status == "Solve_Succeeded" else Status.FAILED
    return score("ipopt", params, jnp.asarray(result.controls), jnp.asarray(result.states),
                 jnp.asarray(status, dtype=jnp.int32), result.iterations,
                 info={"ipopt_solve_s": result.solve_s})


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """A method the CLI and `solve` know: its solve function, options and default model."""

    name: str
    function: object
    options: tuple[str, ...]
    description: str
    jitted: bool = True


METHODS: dict[str, MethodSpec] = {m.name: m for m in (
    MethodSpec("lqr", solve_lqr, ("model",), "infinite-time LQR tracking on HCW (ch. 4)"),
    MethodSpec("sdre", solve_sdre, ("model", "sdc", "design"),
               "infinite-time SDRE tracking, CARE every step (ch. 5.1)"),
    MethodSpec("fsdre", solve_fsdre, ("model", "sdc"),
               "finite-time SDRE, hard terminal constraint (ch. 5.2)"),
    MethodSpec("mpsp", solve_mpsp, ("model", "scheme", "guess", "options"),
               "MPSP on a discrete map, Euler or RK4 (ch. 6)"),
    MethodSpec("gmpsp", solve_gmpsp, ("model", "guess", "options"),
               "G-MPSP, diffrax plant and vjp adjoint (ch. 7)"),
    MethodSpec("lqr-nn", solve_lqr_nn, ("model", "posing"),
               "nominal LQR + online NN identifier and costate networks (ch. 8)"),
    MethodSpec("ipopt", _ipopt_solution, ("model",),
               "CasADi + IPOPT on the RK4-discretised problem (reference peer)", jitted=False),
)}


def default_model(method: str, scenario: Scenario) -> str:
    """The most accurate model a method can use for the scenario: the truth plant, except for
    the IPOPT peer (its symbolic models are the Hill ones: `j2` with J2 on, else `kepler`)."""
    if method == "ipopt":
        return "j2" if scenario.j2 else "kepler"
    return "truth"


@dataclasses.dataclass(frozen=True)
class Timed:
    """A solution with its timings: `compile_s` (trace + XLA compile), `wall_s` (the solve)."""

    solution: Solution
    compile_s: float
    wall_s: float


def solve(scenario: Scenario, method: str = "lqr", *, max_iter: int | None = None,
          **options) -> Timed:
    """Solve `scenario` with `method` (a key of `METHODS`); `options` are the method's keyword
    options (`model`, `sdc`, `scheme`, `guess`); `max_iter` bounds MPSP/G-MPSP. Returns the
    `Solution` with compile and run time."""
    try:
        spec = METHODS[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}: choose one of {', '.join(METHODS)}") \
            from None
    if max_iter is not None:
        if "options" not in spec.options:
            raise ValueError(f"method {method!r} is not iterative: max_iter does not apply")
        options["options"] = IterationOptions(max_iter=int(max_iter))
    unknown = set(options) - set(spec.options)
    if unknown:
        raise ValueError(f"method {method!r} takes no option {sorted(unknown)[0]!r} "
                         f"(options: {', '.join(spec.options)})")
    options.setdefault("model", default_model(method, scenario))
    params = scenario.params()
    if not spec.jitted:
        t0 = time.perf_counter()
        solution = jax.block_until_ready(spec.function(params, scenario=scenario, **options))
        return Timed(solution=solution, compile_s=float("nan"),
                     wall_s=time.perf_counter() - t0)
    t0 = time.perf_counter()
    compiled = spec.function.lower(params, **options).compile()
    t1 = time.perf_counter()
    solution = jax.block_until_ready(compiled(params, **options))
    t2 = time.perf_counter()
    return Timed(solution=solution, compile_s=t1 - t0, wall_s=t2 - t1)


def history_rows(solution: Solution) -> list[dict]:
    """The per-iteration history as JSON-ready rows (iteration 0 is the guess)."""
    hist = {k: np.asarray(v) for k, v in solution.history.items()}
    if not hist:
        return []
    n = int(solution.iterations) + 1
    return [{"iteration": i, **{k: float(v[i]) for k, v in hist.items()}} for i in range(n)]
