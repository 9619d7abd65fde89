"""Differentiable solves: implicit (KKT) and unrolled gradients against central finite
differences of the solver itself (an independent evaluation: no derivative code involved)."""

import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import shipped_jit, shipped_xla_flags
from jax.test_util import check_grads

import sff_jax as sj
from sff_jax._cli.main import main
from sff_jax._scenario.keys import base_value

KEYS = tuple(k for k in sj.SCENARIO_KEYS
             if k not in ("transfer.dt_s", "weights.q", "limits.u_max_km_s2"))
"""Every parameter of the issue: chief a, e, i, (Ω, ω,) ν₀; both relative orbits; t_f; μ; J2;
and the control weight r (t_f covers Δt at fixed N; q only shapes the LQR guess; these
scenarios have no control limit)."""


def _own(e: float, a_km: float, rho_f: float, theta_f: float) -> sj.Scenario:
    base = sj.PRESETS["thesis-mpsp-ecc"]
    return base.replace(
        chief=dataclasses.replace(base.chief, a_km=a_km, e=e, i_deg=30.0),
        final=dataclasses.replace(base.final, rho_km=rho_f, theta_deg=theta_f),
        name=f"own-e{e}")


def _effort(solver, model, build):
    return lambda x, base: sj.solve(build(x, base), solver, model=model, verify=False).effort


@pytest.mark.slow
@pytest.mark.parametrize("group", ["kepler", "j2"])
def test_implicit_gradients_match_finite_differences(group):
    """All keys, MPSP-RK4: thesis-mpsp-ecc and two own e >= 0.3 scenarios on the Kepler model
    (one compiled, vmapped gradient for the three), thesis-mpsp-j2 on the J2 model."""
    if group == "kepler":
        scenarios = [sj.PRESETS["thesis-mpsp-ecc"], _own(0.3, 15000.0, 20.0, 30.0),
                     _own(0.5, 20000.0, 60.0, 120.0)]
    else:
        scenarios = [sj.PRESETS["thesis-mpsp-j2"]]
    build = sj.params_with(scenarios[0], KEYS)
    f = _effort(sj.MPSP(), group, build)
    bases = jax.tree.map(lambda *v: jnp.stack(v), *[s.params() for s in scenarios])
    xs = jnp.array([[base_value(s, k) for k in KEYS] for s in scenarios])
    grads = jax.jit(jax.vmap(jax.grad(f)))(xs, bases)
    # one compile for every scenario's 2k + 1 finite-difference solves, at the shipped
    # optimisation level (they run ~4x faster, for a compile ~1.2x longer: conftest)
    values = shipped_jit(jax.vmap(f, in_axes=(0, None)))
    # The J2 model's converged effort carries rounding noise of 0.9-2.7e-13 relative (measured
    # under +-1e-4 deg of RAAN, on which it does not depend): the round-off floor of its
    # terminal constraint, where the last two iterations both leave |dY| ~ 7e-14 km and their
    # efforts differ by 9e-14 (not the differential J2 acceleration: its cancellation-free
    # form left the noise as it was); ~20x the ~1e-14 that check_gradient's default step is
    # balanced for. Its central differences take the step
    # that balances this noise against their O(h^2) error, 20^(1/3) = 2.7x the default; the
    # tolerance is the same. (At the default step RAAN and the argument of perigee, whose
    # derivatives are below the check's floor, passed or failed by the rounding of the day.)
    rel_step = 3e-4 if group == "j2" else 1e-4
    r = KEYS.index("weights.r")
    others = np.array([i for i in range(len(KEYS)) if i != r])
    for j, scenario in enumerate(scenarios):
        base_j = jax.tree.map(lambda leaf, j=j: leaf[j], bases)

        def evaluate(points, j=j, b=base_j):  # r held at its value
            full = jnp.broadcast_to(xs[j], (points.shape[0], len(KEYS)))
            return values(full.at[:, others].set(points), b)
        check = sj.check_gradient(None, xs[j, others], grads[j, others], evaluate=evaluate,
                                  rel_step=rel_step)
        worst = int(others[np.argmax(check.relative_error)])
        assert check.max_relative_error <= 1e-5, (scenario.name, KEYS[worst], check)
        # the in-plane derivatives are not all trivially zero: most keys move the effort
        assert np.sum(np.abs(check.gradient) > 0) >= 15
        # R = r·I: the minimum-norm optimum does not depend on the scale r, so its derivative
        # is zero (a finite difference sees only the guess-dependent rounding of the converged
        # solve, ~1e-13 of the effort, too close to the check's floor to be checked there);
        # the implicit one is zero to rounding.
        assert abs(float(grads[j, r])) * scenario.r_weight <= 1e-12 * check.value


@pytest.mark.slow
def test_euler_map_and_gmpsp_gradients_match_finite_differences():
    scenario = _own(0.3, 15000.0, 20.0, 30.0)
    keys = ("chief.e", "chief.nu0_deg", "deputy.final.rho_km", "transfer.tf_s",
            "model.mu_km3_s2")
    x = jnp.array([base_value(scenario, k) for k in keys])
    base = scenario.params()
    for solver, n_keys in ((sj.MPSP(scheme="euler"), 5), (sj.GMPSP(), 2)):
        f = _effort(solver, "kepler", sj.params_with(scenario, keys[:n_keys]))
        check = sj.check_gradient(lambda x, f=f: f(x, base), x[:n_keys])
        assert check.max_relative_error <= 1e-5, (solver, check)


def test_gradient_of_the_state_history_matches_finite_differences():
    """A function of the solve's states, not of its controls alone: the implicit derivative
    pulls the states' cotangent back through the forward map as well (an effort-only function
    skips that pass, `implicit.py`)."""
    scenario = sj.PRESETS["thesis-mpsp-ecc"].replace(tf_s=600.0)
    keys = ("chief.e", "deputy.initial.rho_km", "deputy.final.rho_km")
    build = sj.params_with(scenario, keys)
    x = jnp.array([base_value(scenario, k) for k in keys])

    def mid_course_radius(x):
        sol = sj.solve(build(x), sj.MPSP(), model="kepler", verify=False)
        mid = sol.states[scenario.n_steps // 2]
        return jnp.sqrt(mid[0] ** 2 + mid[2] ** 2 + mid[4] ** 2)  # km

    check = sj.check_gradient(mid_course_radius, x)
    assert check.max_relative_error <= 1e-5, check
    assert np.all(np.abs(check.gradient) > 0)


@pytest.mark.slow
def test_unrolled_gradient_equals_implicit_at_convergence():
    scenario = sj.PRESETS["thesis-mpsp-ecc"]
    keys = ("chief.e", "deputy.initial.theta_deg", "deputy.final.rho_km", "transfer.tf_s")
    build = sj.params_with(scenario, keys)
    x = jnp.array([base_value(scenario, k) for k in keys])

    def effort(x):
        return sj.solve(build(x), sj.MPSP(), model="kepler", verify=False).effort

    def unrolled(x):
        sol = sj.solve(build(x), sj.MPSP(), model="kepler", verify=False,
                       adjoint=sj.UnrolledAdjoint(iterations=6))
        return sol.effort, (sol.status, sol.iterations)

    implicit = jax.jit(jax.grad(effort))(x)
    (_, (status, iterations)), grad = jax.jit(jax.value_and_grad(unrolled, has_aux=True))(x)
    # the unrolled driver stops on the solve's own rules: converged after the solve's 4
    # updates, the remaining scan steps frozen
    reference = sj.solve(build(x), sj.MPSP(), model="kepler", verify=False)
    assert int(status) == sj.Status.CONVERGED and int(iterations) == int(reference.iterations)
    np.testing.assert_allclose(grad, implicit, rtol=1e-7)


def test_non_converged_gradient_is_nan_with_status():
    scenario = sj.PRESETS["thesis-mpsp-ecc"]
    build = sj.params_with(scenario, ("chief.e",))
    solver = sj.MPSP(max_iter=1)
    x = jnp.array([scenario.chief.e])

    def out(x):
        sol = sj.solve(build(x), solver, model="kepler", verify=False)
        return sol.effort, sol.status

    (value, status), grad = jax.jit(jax.value_and_grad(out, has_aux=True))(x)
    assert int(status) == sj.Status.MAX_ITERATIONS and np.isfinite(value)
    assert np.all(np.isnan(grad))
    with pytest.raises(Exception, match="did not converge"):
        jax.block_until_ready(jax.jit(lambda x: sj.solve(
            build(x), solver, model="kepler", verify=False, throw=True).effort)(x))


@pytest.mark.parametrize("name", ["hcw", "kepler", "j2", "truth"])
def test_models_pass_check_grads(name):
    scenario = sj.PRESETS["thesis-mpsp-j2"]
    model = sj.MODELS[name]
    params = scenario.params().dynamics
    X = model.initial_state(sj.initial_state(scenario.params()), params)
    U = jnp.array([1e-6, -2e-6, 5e-7])
    chief = model.chief(jnp.asarray(300.0), params)
    check_grads(lambda X, U: model.field(chief, X, U, params), (X, U), order=1,
                modes=("fwd", "rev"), eps=1e-3, atol=1e-9, rtol=1e-6)


def test_check_gradient_helper_flags_a_wrong_gradient():
    def f(x):
        return jnp.sin(x[0]) * jnp.exp(x[1]) + x[2] ** 2

    x = jnp.array([0.3, -1.2, 2.0])
    good = sj.check_gradient(f, x)
    assert good.max_relative_error < 1e-7
    wrong = sj.check_gradient(f, x, jax.grad(f)(x) * jnp.array([1.0, 1.0 + 1e-4, 1.0]))
    assert 5e-5 < wrong.relative_error[1] < 2e-4 and wrong.relative_error[0] < 1e-7


def test_grad_cli_lqr_json_with_check(capsys):
    """The CLI record, here for LQR (reverse mode through the closed loop and the CARE)."""
    assert main(["grad", "--method", "lqr", "--scenario", "thesis-mpsp-ecc", "--of", "effort",
                 "--wrt", "chief.e,weights.r,deputy.final.rho_km", "--check", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["converged"] and record["of"] == "effort"
    for key in ("chief.e", "weights.r", "deputy.final.rho_km"):
        assert np.isfinite(record["gradient"][key])
        assert record["relative_error"][key] <= 1e-5
    assert record["gradient_s"] > 0 and record["solve_s"] > 0


def test_grad_cli_rejects_bad_keys_before_compute(capsys):
    assert main(["grad", "--method", "mpsp", "--of", "effort", "--wrt", "chief.q"]) == 2
    assert "chief.q" in capsys.readouterr().err
    assert main(["grad", "--method", "mpsp", "--of", "effort", "--wrt", "chief.e",
                 "--mode", "unrolled"]) == 2


def test_solve_gradients_check_steps_scale_with_each_key():
    """`solve_gradient(check=True)` took a step of 1e-4 in every key: 3 % of u_max = 3e-3
    km/s², so the check called the right gradient 3 % wrong. Each step is now 1e-4 of the
    key's own size, as `sff-jax grad --check` takes it."""
    scenario = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=100.0,
                                                          limits=sj.Limits(3e-3, "box"))
    record = sj.solve_gradient(scenario, "mpsp", "effort", ("limits.u_max_km_s2", "chief.e"),
                               model="hcw", check=True, timing=False)
    assert record["converged"]
    assert record["finite_difference_steps"]["limits.u_max_km_s2"] == pytest.approx(3e-7)
    assert record["finite_difference_steps"]["chief.e"] == pytest.approx(
        1e-4 * scenario.chief.e)
    assert record["relative_error"]["limits.u_max_km_s2"] < 1e-6


GRADIENTS_PAGE = Path(__file__).resolve().parents[1] / "docs" / "gradients.md"


def test_the_gradients_page_prints_what_grad_prints():
    """The page's `sff-jax grad --check` output is this code's, line for line, as a user runs
    it: in a process with the shipped XLA flags (the suite's level 0 rounds differently). The
    value, the gradients and the steps are compared exactly; each finite difference to 1e-7
    relative and its error to below 1e-6 (a central difference of a solve converged to its
    tolerance moves in its eighth digit from run to run on a busy machine: XLA:CPU's threaded
    reductions round differently); the timing line (machine-dependent) only by its form."""
    text = GRADIENTS_PAGE.read_text(encoding="utf-8")
    block = re.search(r"```text\n\$ sff-jax grad (.*?)\n```", text, re.S).group(1)
    command, *page_lines = block.replace("\\\n", " ").splitlines()
    env = dict(os.environ, XLA_FLAGS=shipped_xla_flags(), SFF_JAX_TEST_SHIPPED_XLA="1")
    done = subprocess.run([sys.executable, "-m", "sff_jax", "grad", *command.split(),
                           "--quiet"], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    run_lines = done.stdout.rstrip("\n").splitlines()
    assert len(run_lines) == len(page_lines)
    for page_line, run_line in zip(page_lines, run_lines, strict=True):
        if page_line.startswith("time: "):
            assert re.fullmatch(r"time: solve [\d.]+ ms, value\+gradient [\d.]+ ms "
                                r"\([\d.]+x\), compile [\d.]+ s", run_line), run_line
        elif page_line.startswith(("key ", "mpsp on ")):
            assert run_line == page_line
        else:
            key, grad, fd, err, step = page_line.split()
            run_key, run_grad, run_fd, run_err, run_step = run_line.split()
            assert (run_key, run_grad, run_step) == (key, grad, step), run_line
            assert float(run_fd) == pytest.approx(float(fd), rel=1e-7), run_line
            assert float(run_err) < 1e-6 and float(err) < 1e-6, run_line
