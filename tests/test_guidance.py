"""Guided flights under errors (docs/guidance.md): the closed loop against the open-loop solve,
each re-plan against IPOPT, the recorded miss against an independent SciPy re-simulation,
reproducible and resumable Monte Carlos, gradients against central differences, bad input."""

import json
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
import reference
from scipy.integrate import solve_ivp

import sff_jax as sj
from sff_jax._cli.main import main
from sff_jax._guidance.draws import draw, estimate
from sff_jax._guidance.monte_carlo import quantile_ci
from sff_jax._guidance.replan import Planner, Start
from sff_jax._solve.ipopt import IpoptTransfer
from sff_jax._static_programming.iteration import IterationOptions

ERRORS = sj.Errors(nav_r_km=1e-3, nav_v_km_s=1e-6, thrust_scale=0.01, thrust_pointing_deg=1.0,
                   initial_r_km=0.01)
"""The errors of issue 41's acceptance case."""
SHORT = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=300.0)


@pytest.fixture(scope="module")
def open_loop_solve():
    return sj.solve(SHORT, sj.MPSP())


@pytest.mark.parametrize("every_s", [100.0, 70.0])
def test_with_no_errors_the_closed_loop_flies_the_open_loop_solve(open_loop_solve, every_s):
    """Every re-plan starts from the true state, so it re-finds the plan it continues: the
    applied controls, Δv and truth-plant terminal error are the open-loop solve's (70 s does
    not divide t_f: the last interval is shorter)."""
    sol = open_loop_solve
    flight = sj.fly(SHORT, sj.MPSP(), key=jax.random.PRNGKey(3),
                    guidance=sj.Guidance(every_s=every_s))
    assert int(flight.replans) == (2 if every_s == 100.0 else 3)
    assert int(flight.plan_status) == sj.Status.CONVERGED
    scale = float(jnp.max(jnp.abs(sol.controls)))
    assert float(jnp.max(jnp.abs(flight.controls - sol.controls))) <= 1e-10 * scale
    assert float(jnp.max(jnp.abs(flight.terminal_error - sol.terminal_error))) <= 1e-10
    assert abs(float(flight.delta_v - sol.delta_v)) <= 1e-10 * float(sol.delta_v)
    assert float(flight.miss_km) <= 1e-10


@pytest.mark.parametrize("solver", [sj.LQR(), sj.SDRE()], ids=["lqr", "sdre"])
def test_with_no_errors_a_feedback_flight_is_its_closed_loop_solve(solver):
    sol = sj.solve(SHORT, solver)
    flight = sj.fly(SHORT, solver, key=jax.random.PRNGKey(0))
    scale = float(jnp.max(jnp.abs(sol.controls)))
    assert float(jnp.max(jnp.abs(flight.controls - sol.controls))) <= 1e-12 * scale
    assert float(jnp.max(jnp.abs(flight.terminal_error - sol.terminal_error))) <= 1e-10


def test_lqr_nn_flies_on_the_estimate_and_records_the_true_states():
    """Its networks see the estimate; the flight's states are the plant's, from the true
    initial state to the terminal error."""
    flight = sj.fly(SHORT.replace(tf_s=100.0, errors=ERRORS), sj.LQRNN(),
                    key=jax.random.PRNGKey(5))
    # to the round trip through the plant's ECI state (the navigation offsets are ~1e-3 km)
    np.testing.assert_allclose(flight.states[0], flight.initial_state, rtol=1e-14, atol=1e-18)
    np.testing.assert_array_equal(flight.states[-1] - flight.target, flight.terminal_error)
    assert float(jnp.max(jnp.abs(flight.initial_state - sj.initial_state(SHORT.params())))) > 0


def test_the_schedule_counts_replans_with_enough_horizon_left():
    assert sj.Guidance(every_s=100.0).schedule(2000, 1.0) == (100, 19)
    assert sj.Guidance(every_s=100.0, min_horizon_s=300.0).schedule(2000, 1.0) == (100, 17)
    assert sj.Guidance(every_s=100.0, open_loop=True).schedule(2000, 1.0) == (100, 0)
    # never fewer than two steps left: six conditions, three controls a step
    assert sj.Guidance(every_s=1.0, min_horizon_s=1.0).schedule(5, 1.0) == (1, 3)
    assert sj.Guidance(every_s=2.0, dt_s=0.5).schedule(40, 1.0) == (4, 9)


def test_each_replan_is_the_ipopt_optimum_of_the_remaining_problem():
    """Re-plans of a flight with errors (MPSP-RK4 on the Kepler model, the model IPOPT's
    peer writes too): from the estimated state at t_k with the past frozen, the re-plan's
    effort over [t_k, t_f] equals IPOPT's on that remaining problem, and the controls the
    flight flew after t_k are that re-plan's."""
    scenario = SHORT.replace(errors=ERRORS)
    guidance = sj.Guidance(every_s=100.0, replan_iterations=8)
    key = jax.random.PRNGKey(11)
    flight = sj.fly(scenario, sj.MPSP(), key=key, guidance=guidance, model="kepler")
    assert int(flight.replan_status) == sj.Status.CONVERGED
    params = scenario.params()
    planner = Planner.build(sj.MPSP(), sj.Kepler(), params)
    draws = draw(key, scenario.n_steps)
    options = IterationOptions(max_iter=8)
    dt = scenario.dt_s
    for k in (100, 200):
        X_hat = estimate(flight.states[k], k, draws, ERRORS.params())
        run = planner.plan(flight.commands, Start(k=jnp.asarray(k), x=X_hat), options)
        assert int(run.status) == sj.Status.CONVERGED
        U = np.asarray(run.controls)
        np.testing.assert_array_equal(U[:k], np.asarray(flight.commands)[:k])  # frozen
        scale = np.max(np.abs(U[k:]))
        np.testing.assert_allclose(np.asarray(flight.commands)[k:k + 100], U[k:k + 100],
                                   rtol=0, atol=1e-7 * scale)
        peer = IpoptTransfer("kepler", scenario.n_steps - k, dt, scenario.mu_km3_s2, 0.0)
        result = peer.solve(scenario, x0=np.asarray(X_hat), t0_s=k * dt)
        assert result.status == "Solve_Succeeded"
        effort = float(np.sum(U[k:] ** 2) * dt)
        assert abs(effort - result.effort) <= 1e-8 * result.effort, (k, effort, result.effort)


def _resimulate_two_body(scenario, X0, t_s, accel):
    """The deputy under the applied accelerations on the inertial two-body plant, by SciPy
    (DOP853, one solve per control interval) and closed-form chief propagation
    (tests/reference.py): its Hill state at t_f."""
    c, mu = scenario.chief, scenario.mu_km3_s2
    r_c0, v_c0 = reference.elements_to_rv(c.a_km, c.e, math.radians(c.i_deg),
                                          math.radians(c.raan_deg), math.radians(c.argp_deg),
                                          math.radians(c.nu0_deg), mu)
    r_d, v_d = reference.hill_to_eci(X0, r_c0, v_c0)
    y = np.concatenate([r_d - r_c0, v_d - v_c0])  # the deputy relative to the chief, in ECI
    dt = scenario.dt_s

    def chief(t):
        return reference.kepler_propagate(r_c0, v_c0, t, mu)

    for t0, u in zip(t_s, accel, strict=True):
        def rhs(t, s, u=u):
            r_c, v_c = chief(t)
            C = np.stack(reference._hill_basis(r_c, v_c)[0])
            r = r_c + s[:3]
            grav = -mu * r / np.linalg.norm(r) ** 3 + mu * r_c / np.linalg.norm(r_c) ** 3
            return np.concatenate([s[3:], grav + C.T @ u])

        y = solve_ivp(rhs, (t0, t0 + dt), y, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
    r_c, v_c = chief(t_s[-1] + dt)
    return reference.eci_to_hill(r_c + y[:3], v_c + y[3:], r_c, v_c)


def test_controls_out_resimulated_independently_gives_the_recorded_miss(tmp_path, capsys):
    scenario = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=200.0, errors=ERRORS)
    path = tmp_path / "case.toml"
    path.write_text(sj.scenario_to_toml(scenario))
    controls = tmp_path / "flight.csv"
    status = main(["guide", "--scenario-file", str(path), "--method", "mpsp", "--runs", "1",
                   "--every-s", "50", "--seed", "4", "--controls-out", str(controls),
                   "--out", str(tmp_path / "mc"), "--json", "--quiet"])
    out = json.loads(capsys.readouterr().out)
    assert status == 0
    row = out["rows"][0]
    table = np.loadtxt(controls, delimiter=",", skiprows=1)
    X0 = np.loadtxt(tmp_path / "flight.initial_state.csv", delimiter=",", skiprows=1)
    assert table.shape == (scenario.n_steps, 4)
    X_f = _resimulate_two_body(scenario, X0, table[:, 0], table[:, 1:])
    target = np.asarray(sj.target_state(scenario.params()))
    miss = np.linalg.norm((X_f - target)[0::2])
    assert abs(miss - row["miss_km"]) <= 1e-9, (miss, row["miss_km"])
    np.testing.assert_allclose(X_f - target, row["terminal_error"], rtol=0, atol=1e-9)
    assert row["miss_km"] > 1e-5  # the errors did act
    assert out["summary"]["mpsp"]["runs"] == 1


def _rows(df):
    return df.drop(columns="compute_s")


def test_a_monte_carlo_is_reproducible_and_resumes_to_the_same_rows(tmp_path, monkeypatch):
    """The same seed gives bitwise the same rows (all but the timing column `compute_s`);
    a run killed after its first chunk and resumed gives the same dataset."""
    import sff_jax._guidance.monte_carlo as mc

    scenario = SHORT.replace(errors=ERRORS)
    kwargs = dict(methods=("lqr", "sdre"), runs=6, seed=9, chunk=2, progress=False)
    sj.run_guide(scenario, str(tmp_path / "a"), **kwargs)
    sj.run_guide(scenario, str(tmp_path / "b"), **kwargs)
    a, b = sj.read_guide(str(tmp_path / "a")), sj.read_guide(str(tmp_path / "b"))
    pd.testing.assert_frame_equal(_rows(a), _rows(b), check_exact=True)
    assert len(a) == 12 and list(a["method"].unique()) == ["lqr", "sdre"]
    assert set(a["plan_status"]) == {"none"} and set(a["replan_status"]) == {"none"}
    assert len(pd.read_parquet(tmp_path / "a")) == 12  # a plain Parquet dataset

    calls = []
    real = mc.write_parquet

    def killed_after_one(*args, **kw):
        if calls:
            raise KeyboardInterrupt
        calls.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(mc, "write_parquet", killed_after_one)
    with pytest.raises(KeyboardInterrupt):
        sj.run_guide(scenario, str(tmp_path / "c"), **kwargs)
    monkeypatch.setattr(mc, "write_parquet", real)
    with pytest.raises(ValueError, match="chunk-00001.parquet is missing"):
        sj.read_guide(str(tmp_path / "c"))
    with pytest.raises(ValueError, match="different sweep"):
        sj.run_guide(scenario, str(tmp_path / "c"), **{**kwargs, "seed": 10}, resume=True)
    sj.run_guide(scenario, str(tmp_path / "c"), **kwargs, resume=True)
    pd.testing.assert_frame_equal(_rows(sj.read_guide(str(tmp_path / "c"))), _rows(a),
                                  check_exact=True)


@pytest.mark.slow
def test_closed_loop_mpsp_misses_ten_times_less_than_open_loop():
    """Issue 41's case (thesis-mpsp-ecc, N = 2000, re-plans every 100 s), common random
    numbers: the closed loop's median miss is at least 10× the open loop's, and within a
    factor 2 of the navigation floor."""
    scenario = sj.get_scenario("thesis-mpsp-ecc").replace(errors=ERRORS)
    guidance = sj.Guidance(every_s=100.0)
    keys = jnp.stack([sj.run_key(0, r) for r in range(8)])
    params, errors = scenario.params(), ERRORS.params()

    def misses(open_loop):
        g = sj.Guidance(every_s=100.0, open_loop=open_loop)
        return np.asarray(jax.jit(jax.vmap(lambda k: sj.fly(
            params, sj.MPSP(), key=k, errors=errors, guidance=g).miss_km))(keys))

    closed, open_ = np.median(misses(False)), np.median(misses(True))
    assert closed * 10 <= open_, (closed, open_)
    floor = sj.navigation_floor(scenario, guidance)
    assert floor["p50"] / 2 <= closed <= 2 * floor["p50"], (closed, floor)


@pytest.mark.slow
def test_mean_delta_v_gradient_in_the_final_phase_matches_central_differences():
    """∂E[Δv]/∂θ_f through the whole closed loop (re-plans, actuation errors, the plant) at
    fixed seeds, by `jax.jvp`, against central differences with the same draws."""
    params, errors = SHORT.params(), ERRORS.params()
    guidance = sj.Guidance(every_s=100.0)
    keys = jnp.stack([sj.run_key(0, r) for r in range(4)])

    def mean_dv(theta):
        p = eqx.tree_at(lambda p: p.final.theta, params, theta)
        return jnp.mean(jax.vmap(lambda k: sj.fly(p, sj.MPSP(), key=k, errors=errors,
                                                  guidance=guidance).delta_v)(keys))

    # one compiled program: the central difference takes its values, the check its tangent
    value_and_slope = jax.jit(lambda t: jax.jvp(mean_dv, (t,), (jnp.ones(()),)))
    theta = params.final.theta
    _, grad = value_and_slope(theta)
    h = 1e-4
    fd = (value_and_slope(theta + h)[0] - value_and_slope(theta - h)[0]) / (2 * h)
    assert abs(float(grad - fd)) <= 1e-5 * abs(float(fd)), (float(grad), float(fd))


def test_smooth_quantile_tends_to_the_sample_quantile_and_differentiates_implicitly():
    x = jnp.asarray(np.random.default_rng(1).standard_normal(2000))
    for q in (0.5, 0.95, 0.99):
        assert abs(float(sj.smooth_quantile(x, q, 1e-4)) - np.quantile(np.asarray(x), q)) < 5e-3

    def f(scale):
        return sj.smooth_quantile(x * scale + scale**2, 0.95, 0.05)

    slope = jax.jvp(f, (1.0,), (1.0,))[1]
    h = 1e-5
    assert abs(float(slope) - float((f(1 + h) - f(1 - h)) / (2 * h))) <= 1e-7 * abs(float(slope))


@pytest.mark.slow
def test_a_smooth_upper_quantile_of_delta_v_differentiates_in_the_transfer_time():
    """d(smooth 95th-percentile Δv)/dt_f through the closed loop at fixed seeds (N fixed, Δt
    moving, the re-plan schedule in steps: `Guidance(dt_s=...)`), against central
    differences."""
    scenario = SHORT.replace(errors=ERRORS)
    build = sj.params_with(scenario, ("transfer.tf_s",))
    guidance = sj.Guidance(every_s=100.0, dt_s=scenario.dt_s)
    keys = jnp.stack([sj.run_key(1, r) for r in range(4)])
    errors = ERRORS.params()

    def p95(tf):
        p = build(tf[None])
        dv = jax.vmap(lambda k: sj.fly(p, sj.MPSP(), key=k, errors=errors,
                                       guidance=guidance).delta_v)(keys)
        return sj.smooth_quantile(dv, 0.95, 1e-4)

    value_and_slope = jax.jit(lambda t: jax.jvp(p95, (t,), (jnp.ones(()),)))  # one program
    tf = jnp.asarray(scenario.tf_s)
    _, slope = value_and_slope(tf)
    h = 1e-2
    fd = (value_and_slope(tf + h)[0] - value_and_slope(tf - h)[0]) / (2 * h)
    assert float(slope) < 0  # a longer transfer is cheaper
    assert abs(float(slope - fd)) <= 1e-5 * abs(float(fd)), (float(slope), float(fd))


def test_quantile_confidence_intervals_are_the_binomial_order_statistics():
    from scipy.stats import binom

    rng = np.random.default_rng(0)
    for n, q in ((1000, 0.99), (200, 0.5), (50, 0.95)):
        x = rng.standard_normal(n)
        est, lo, hi = quantile_ci(x, q)
        xs = np.sort(x)
        l_idx = int(np.searchsorted(xs, lo)) + 1  # 1-based order statistic
        u_idx = int(np.searchsorted(xs, hi)) + 1 if np.isfinite(hi) else n + 1
        coverage = binom.cdf(u_idx - 1, n, q) - binom.cdf(l_idx - 1, n, q)
        assert coverage >= 0.95
        # and no narrower pair of the same construction would do
        assert binom.cdf(l_idx - 1, n, q) < 0.025 <= binom.cdf(l_idx, n, q)
        assert est == pytest.approx(np.quantile(x, q))
    assert all(math.isnan(v) for v in quantile_ci([], 0.5))


def test_bad_guidance_input_is_refused_with_the_key_named(tmp_path, capsys):
    with pytest.raises(sj.ScenarioError, match="errors.nav_r_km"):
        sj.Errors(nav_r_km=-1.0)
    with pytest.raises(sj.ScenarioError, match="errors.thrust_scale"):
        sj.Errors(thrust_scale=float("nan"))
    doc = __import__("tomllib").loads(sj.scenario_to_toml(SHORT))
    with pytest.raises(sj.ScenarioError, match="errors.nav_x: unknown key"):
        sj.scenario_from_mapping({**doc, "errors": {"nav_x": 1.0}})
    with pytest.raises(ValueError, match="replan_iterations"):
        sj.Guidance(replan_iterations=0)
    with pytest.raises(ValueError, match="whole number of control steps"):
        sj.Guidance(every_s=1.5).schedule(300, 1.0)
    with pytest.raises(ValueError, match="adaptive"):
        sj.fly(SHORT, sj.GMPSP(forward="adaptive"), key=jax.random.PRNGKey(0))
    for argv, needle in (
            (["--method", "mpsp", "--error", "nav_r_km=-1"], "errors.nav_r_km"),
            (["--method", "mpsp", "--error", "nav_q=1"], "--error nav_q"),
            (["--method", "mpsp", "--every-s", "1.5"], "--every-s"),
            (["--method", "mpsp,,lqr"], "--method (empty)"),
            (["--method", "mpsp,mpsp"], "named twice"),
            (["--method", "mpsp", "--runs", "2", "--controls-out", str(tmp_path / "u.csv")],
             "--controls-out needs --runs 1"),
            (["--method", "mpsp", "--resume"], "--resume needs --out")):
        status = main(["guide", "--scenario", "thesis-mpsp-ecc", *argv])
        err = capsys.readouterr().err
        assert status == 2 and needle in err and err.count("\n") == 1, (argv, err)
