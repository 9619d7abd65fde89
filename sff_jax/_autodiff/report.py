"""`solve_gradient`: the gradient of one solve output with respect to scenario-file keys (the
`sff-jax grad` record), optionally checked against central finite differences."""

import time

import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._autodiff.check import check_gradient
from sff_jax._autodiff.implicit import ImplicitAdjoint, UnrolledAdjoint
from sff_jax._common.status import Status
from sff_jax._scenario.keys import base_value, params_with
from sff_jax._scenario.scenario import Scenario
from sff_jax._solve.solvers import GMPSP, LQR, MPSP, SDRE, solve

OUTPUTS = ("effort", "delta_v", "terminal_position_error")
"""What `solve_gradient` differentiates: ∫|U|²dt (km²/s³), ∫|U|dt (km/s), |position error at
t_f| on the truth plant (km)."""
OUTPUT_ALIASES = {"terminal_error": "terminal_position_error"}
"""The earlier name of `--of terminal_position_error` (the `Solution` attribute's name)."""
GRAD_SOLVE_METHODS = ("mpsp", "gmpsp", "lqr", "sdre")
MODES = ("implicit", "unrolled")


def output_function(scenario: Scenario, method: str, of: str, keys: tuple[str, ...], *,
                    model: str, scheme: str = "rk4", mode: str = "implicit",
                    iterations: int | None = None, max_iter: int | None = None,
                    guess: str = "lqr"):
    """`f(x) -> (output, status)` with x the values of `keys` (scenario units): `sff_jax.solve`
    of the method's solver object on the parameters `params_with` builds from x.

    MPSP/G-MPSP: differentiated with the implicit adjoint (`mode="implicit"`) or unrolled over
    `iterations` updates. LQR/SDRE: reverse mode through the closed-loop simulation, the CARE
    differentiated implicitly (`solve_care`); their output is NaN unless the solve converged.
    """
    of = OUTPUT_ALIASES.get(of, of)
    if of not in OUTPUTS:
        raise ValueError(f"--of {of}: choose one of {', '.join(OUTPUTS)}")
    if method not in GRAD_SOLVE_METHODS:
        raise ValueError(f"--method {method}: gradients are available for "
                         f"{', '.join(GRAD_SOLVE_METHODS)}")
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}: choose one of {', '.join(MODES)}")
    build = params_with(scenario, keys)
    iterative = method in ("mpsp", "gmpsp")
    fields = {} if max_iter is None or not iterative else {"max_iter": int(max_iter)}
    if method == "mpsp":
        fields["scheme"] = scheme
    solver = {"mpsp": MPSP, "gmpsp": GMPSP, "lqr": LQR, "sdre": SDRE}[method](**fields)
    if mode == "unrolled" and iterative:
        if iterations is None or iterations < 1:
            raise ValueError("mode='unrolled' needs iterations >= 1")
        adjoint = UnrolledAdjoint(iterations=int(iterations))
    else:
        adjoint = ImplicitAdjoint()

    def f(x):
        sol = solve(build(x), solver, model=model, guess=guess, adjoint=adjoint,
                    verify=(of == "terminal_position_error"))
        value = {"effort": sol.effort, "delta_v": sol.delta_v,
                 "terminal_position_error": sol.terminal_position_error}[of]
        if not iterative:  # the implicit adjoint's NaN gradient, for the closed loop
            value = jnp.where(sol.status == Status.CONVERGED, value, jnp.nan)
        return value, sol.status
    return f


def _by_key(keys, values) -> dict[str, float]:
    return {k: float(v) for k, v in zip(keys, np.asarray(values), strict=True)}


def _median_time(fn, x, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(x))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


CHECK_REL_STEP = 1e-4
"""A gradient check's central-difference step relative to each key's value."""

STEP_FLOORS = {"model.j2": 1e-3}
"""The size a key's step is taken relative to where its value is 0 (key units), else 1: J2's
coefficient is ~1e-3 (`model.j2` is 0 with J2 off)."""


def check_scales(values: dict[str, float]) -> dict[str, float]:
    """Each key's size for its central-difference step (`check_gradient`'s `scale`): |value|,
    or its `STEP_FLOORS` entry (else 1) where the value is 0. So the step is `CHECK_REL_STEP`
    of the key's own size: a fixed step would be 29 % of a u_max of 3.4e-4 km/s²."""
    return {k: abs(v) if v != 0 else STEP_FLOORS.get(k, 1.0) for k, v in values.items()}


def solve_gradient(scenario: Scenario, method: str = "mpsp", of: str = "effort",
                   wrt: tuple[str, ...] = ("chief.e",), *, model: str = "kepler",
                   scheme: str = "rk4", mode: str = "implicit", iterations: int | None = None,
                   max_iter: int | None = None, guess: str = "lqr", check: bool = False,
                   timing: bool = True) -> dict:
    """The gradient of `of` with respect to the keys `wrt`, as the `sff-jax grad --json` record:
    `value`, `status`, `gradient {key: value}`; with `check`, `finite_difference`,
    `relative_error` and `finite_difference_steps` (`check_gradient`, each step
    `CHECK_REL_STEP` of the key's own size, `check_scales`); with `timing`, `solve_s` and
    `gradient_s` (median of 3 compiled calls, compile apart in `compile_s`) and their ratio."""
    of = OUTPUT_ALIASES.get(of, of)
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
        scale = check_scales({k: base_value(scenario, k) for k in keys})
        result = check_gradient(lambda x: f(x)[0], x, grad, rel_step=CHECK_REL_STEP,
                                scale=jnp.array([scale[k] for k in keys]))
        record["finite_difference"] = _by_key(keys, result.finite_difference)
        record["relative_error"] = _by_key(keys, result.relative_error)
        record["finite_difference_steps"] = _by_key(keys, result.steps)
    return record
