"""`solve`: one entry point over every method, with compile and run time measured apart."""

import dataclasses
import time

import jax

from ._baseline import solve_fsdre, solve_lqr, solve_sdre
from ._scenario import Scenario
from ._solution import Solution


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """A method the CLI and `solve` know: its jitted solve function and its options."""

    name: str
    function: object
    options: tuple[str, ...]
    description: str


METHODS: dict[str, MethodSpec] = {m.name: m for m in (
    MethodSpec("lqr", solve_lqr, ("model",), "infinite-time LQR tracking on HCW (ch. 4)"),
    MethodSpec("sdre", solve_sdre, ("model", "sdc"),
               "infinite-time SDRE tracking, CARE every step (ch. 5.1)"),
    MethodSpec("fsdre", solve_fsdre, ("model", "sdc"),
               "finite-time SDRE, hard terminal constraint (ch. 5.2)"),
)}


@dataclasses.dataclass(frozen=True)
class Timed:
    """A solution with its timings: `compile_s` (trace + XLA compile), `wall_s` (the solve)."""

    solution: Solution
    compile_s: float
    wall_s: float


def solve(scenario: Scenario, method: str = "lqr", **options) -> Timed:
    """Solve `scenario` with `method` (a key of `METHODS`); `options` are the method's keyword
    options (e.g. `model="truth"`, `sdc=1`). Returns the `Solution` with compile and run time."""
    try:
        spec = METHODS[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}: choose one of {', '.join(METHODS)}") \
            from None
    unknown = set(options) - set(spec.options)
    if unknown:
        raise ValueError(f"method {method!r} takes no option {sorted(unknown)[0]!r} "
                         f"(options: {', '.join(spec.options)})")
    params = scenario.params()
    t0 = time.perf_counter()
    compiled = spec.function.lower(params, **options).compile()
    t1 = time.perf_counter()
    solution = jax.block_until_ready(compiled(params, **options))
    t2 = time.perf_counter()
    return Timed(solution=solution, compile_s=t1 - t0, wall_s=t2 - t1)
