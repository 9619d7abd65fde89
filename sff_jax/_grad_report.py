"""`solve_gradient`: the gradient of one solve output with respect to scenario-file keys (the
`sff-jax grad` record), optionally checked against central finite differences."""

import time

import jax
import jax.numpy as jnp
import numpy as np

from ._baseline import solve_lqr, solve_sdre
from ._grad_check import check_gradient
from ._grad_keys import base_value, params_with
from ._gradients import SolveConfig, differentiable_solve
from ._scenario import Scenario
from ._status import Status

OUTPUTS = ("effort", "delta_v", "terminal_error")
"""What `solve_gradient` differentiates: ∫|U|²dt (km²/s³), ∫|U|dt (km/s), |position error at
t_f| on the truth plant (km)."""
GRAD_SOLVE_METHODS = ("mpsp", "gmpsp", "lqr", "sdre")


def output_function(scenario: Scenario, method: str, of: str, keys: tuple[str, ...], *,
                    model: str, scheme: str = "rk4", mode: str = "implicit",
                    iterations: int | None = None, max_iter: int | None = None,
                    guess: str = "lqr"):
    """`f(x) -> (output, status)` with x the values of `keys` (scenario units).

    MPSP/G-MPSP: `differentiable_solve` (implicit or unrolled). LQR/SDRE: reverse mode through
    the closed-loop simulation, the CARE differentiated implicitly (`solve_care`).
    """
    if of not in OUTPUTS:
        raise ValueError(f"--of {of}: choose one of {', '.join(OUTPUTS)}")
    if method not in GRAD_SOLVE_METHODS:
        raise ValueError(f"--method {method}: gradients are available for "
                         f"{', '.join(GRAD_SOLVE_METHODS)}")
    build = params_with(scenario, keys)
    if method in ("mpsp", "gmpsp"):
        config = SolveConfig(method=method, model=model, scheme=scheme, guess=guess,
                             max_iter=max_iter)

        def f(x):
            sol = differentiable_solve(build(x), config, mode=mode, iterations=iterations,
                                       truth=(of == "terminal_error"))
            return getattr(sol, of), sol.status
        return f
    solver = solve_lqr if method == "lqr" else solve_sdre

    def f_baseline(x):
        sol = solver(build(x), model=model)
        value = {"effort": sol.effort, "delta_v": sol.delta_v,
                 "terminal_error": jnp.linalg.norm(sol.terminal_error[0::2])}[of]
        return jnp.where(sol.status == Status.CONVERGED, value, jnp.nan), sol.status
    return f_baseline


def _by_key(keys, values) -> dict[str, float]:
    return {k: float(v) for k, v in zip(keys, np.asarray(values), strict=True)}


def _median_time(fn, x, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(x))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def solve_gradient(scenario: Scenario, method: str = "mpsp", of: str = "effort",
                   wrt: tuple[str, ...] = ("chief.e",), *, model: str = "kepler",
                   scheme: str = "rk4", mode: str = "implicit", iterations: int | None = None,
                   max_iter: int | None = None, guess: str = "lqr", check: bool = False,
                   timing: bool = True) -> dict:
    """The gradient of `of` with respect to the keys `wrt`, as the `sff-jax grad --json` record:
    `value`, `status`, `gradient {key: value}`; with `check`, `finite_difference` and
    `relative_error` (see `check_gradient`); with `timing`, `solve_s` and `gradient_s` (median
    of 3 compiled calls, compile apart in `compile_s`) and their ratio."""
    keys = tuple(wrt)
    f = output_function(scenario, method, of, keys, model=model, scheme=scheme, mode=mode,
                        iterations=iterations, max_iter=max_iter, guess=guess)
    x = jnp.array([base_value(scenario, k) for k in keys])
    value_and_grad = jax.jit(jax.value_and_grad(lambda x: f(x)[0]))
    solve_only = jax.jit(f)
    t0 = time.perf_counter()
    value, grad = jax.block_until_ready(value_and_grad(x))
    compile_s = time.perf_counter() - t0
    _, status = jax.block_until_ready(solve_only(x))
    record = {
        "method": method, "scenario": scenario.name, "of": of, "model": model,
        "mode": mode if method in ("mpsp", "gmpsp") else "closed-loop",
        "value": float(value), "status": Status(int(status)).label,
        "converged": int(status) == Status.CONVERGED,
        "gradient": _by_key(keys, grad),
    }
    if timing:
        record["compile_s"] = compile_s
        record["solve_s"] = _median_time(solve_only, x)
        record["gradient_s"] = _median_time(value_and_grad, x)
        record["gradient_over_solve"] = record["gradient_s"] / record["solve_s"]
    if check:
        result = check_gradient(lambda x: f(x)[0], x, grad)
        record["finite_difference"] = _by_key(keys, result.finite_difference)
        record["relative_error"] = _by_key(keys, result.relative_error)
        record["finite_difference_steps"] = _by_key(keys, result.steps)
    return record
