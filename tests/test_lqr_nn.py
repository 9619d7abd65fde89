"""LQR + NN (thesis chapter 8): identifier against closed-form disturbances, the closed-form NN1
update, the Lyapunov condition on a test trajectory, batching. The chapter-8 comparison itself
(LQR + NN >= 100x closer than the LQR on lqrnn-physical, the model-error part cut >= 100x on
thesis-lqrnn, within 10x of the SDRE that knows the chief) is asserted where it is shown, in
notebooks/06_lqr_nn.ipynb, which tests/test_notebooks.py runs."""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sff_jax as sj
from sff_jax._batch.sweep import (
    SweepError,
    batch_solver,
    stack_params,
    sweep_table,
    table_scenarios,
)
from sff_jax._cli.main import main
from sff_jax._control.lqr_nn.controller import default_settings, simulate_lqr_nn, solve_lqr_nn
from sff_jax._control.lqr_nn.costate import closed_form_update
from sff_jax._control.lqr_nn.lyapunov import lyapunov_check
from sff_jax._scenario.relative_orbit import target_state
from sff_jax._scenario.scenario import PlantOverride


def test_closed_form_update_is_the_regularised_least_squares_minimiser():
    rng = np.random.default_rng(3)
    W_p, phi, target = rng.normal(size=(9, 6)), rng.normal(size=9), rng.normal(size=6)
    r1 = 0.37
    # Normal equations of ½|t − Wᵀφ|² + ½R₁|W − W_p|²: (φφᵀ + R₁I)W = φtᵀ + R₁W_p.
    direct = np.linalg.solve(np.outer(phi, phi) + r1 * np.eye(9),
                             np.outer(phi, target) + r1 * W_p)
    got = np.asarray(closed_form_update(jnp.asarray(W_p), jnp.asarray(phi),
                                        jnp.asarray(target), r1))
    np.testing.assert_allclose(got, direct, rtol=1e-12, atol=1e-12)


def test_identifier_learns_the_closed_form_hcw_disturbance():
    """Plant HCW on a chief 5 % higher than the controller's: d is exactly linear in the state,
    d_x = 3(ω_p² − ω²)x + 2(ω_p − ω)ẏ, d_y = −2(ω_p − ω)ẋ, d_z = −(ω_p² − ω²)z, and lies in
    NN2's basis, so d̂ must converge onto it. What remains after the 100-s warm-up is the
    estimator's lag behind a d that grows with ρ along the transfer (≈ 5e-4 of |d|, measured;
    it stays at 4–6e-4 to t = 1000 s)."""
    s = sj.get_scenario("thesis-lqrnn").replace(
        tf_s=300.0, plant=PlantOverride(a_km=10500.0, e=0.0, j2=False))
    p = s.params()
    run = simulate_lqr_nn(p, model="hcw")
    w, wp = p.dynamics.mean_motion, p.plant.mean_motion
    X = np.asarray(run.states[:-1])
    closed = np.stack([3 * (wp**2 - w**2) * X[:, 0] + 2 * (wp - w) * X[:, 3],
                       -2 * (wp - w) * X[:, 1], -(wp**2 - w**2) * X[:, 4]], axis=1)
    np.testing.assert_allclose(np.asarray(run.disturbance), closed, rtol=1e-9,
                               atol=1e-9 * np.abs(closed).max())
    late = slice(200, None)
    rel = (np.linalg.norm(np.asarray(run.identified_disturbance)[late] - closed[late])
           / np.linalg.norm(closed[late]))
    assert rel < 1e-3


def test_lyapunov_condition_holds_on_a_test_trajectory():
    """V̇_i ≤ 0 wherever |e_i| > |ε_i|/k_τi (central differences of the recorded run; Θ ≪ 1/γ,
    the thesis' frozen-∂Φ/∂X setting), and V̇ equals the thesis' β e ε − k_τ β e²."""
    s = sj.get_scenario("thesis-lqrnn").replace(dt_s=0.5)
    p = s.params()
    settings = default_settings(p)
    settings = eqx.tree_at(lambda q: (q.gains.gamma, q.gains.theta), settings,
                           (jnp.full(3, 1e-4), jnp.full(3, 1e-6)))
    check = lyapunov_check(p, settings, simulate_lqr_nn(p, settings))
    V_dot, predicted = np.asarray(check.V_dot), np.asarray(check.predicted_V_dot)
    region = np.asarray(check.in_region)
    scale = np.abs(V_dot).max(axis=0)
    # Central differences at Δt = 0.5 s resolve V̇ to ~6e-4 of its range (measured): 2e-3.
    np.testing.assert_array_less(np.abs(V_dot - predicted).max(axis=0), 2e-3 * scale)
    assert (region.mean(axis=0) > 0.99).all() and not region.all()  # a region with a border
    for i in range(3):
        assert V_dot[region[:, i], i].max() <= 2e-3 * scale[i]


@pytest.mark.slow
def test_batch_over_scenarios_and_hyperparameters_equals_single_runs():
    base = sj.get_scenario("lqrnn-physical").replace(tf_s=100.0)
    table = sweep_table({"plant_e": "0.02:0.08:2"})
    scenarios = table_scenarios(base, table)
    solver, _ = batch_solver("lqr-nn", base)
    batch = solver(stack_params(scenarios))
    for k, s in enumerate(scenarios):
        single = solve_lqr_nn(s.params())
        np.testing.assert_allclose(np.asarray(batch.controls[k]), np.asarray(single.controls),
                                   rtol=1e-10, atol=1e-18)
        np.testing.assert_allclose(np.asarray(batch.terminal_error[k]),
                                   np.asarray(single.terminal_error), rtol=1e-9, atol=1e-15)
    p = base.params()
    settings = [eqx.tree_at(lambda q: q.gains.gamma, default_settings(p), jnp.full(3, g))
                for g in (0.05, 0.2)]
    stacked = jax.tree.map(lambda *v: jnp.stack(v), *settings)
    runs = jax.vmap(lambda st: simulate_lqr_nn(p, st))(stacked)
    for k, st in enumerate(settings):
        one = simulate_lqr_nn(p, st)
        # The weights start at 0 and cross it as they learn, so they are compared against
        # their scale, not element by element: the batched run sums in another order, and
        # online training carries those ulps to up to 1.8e-10 (jax 0.10.2) and 2.9e-10 (jax
        # 0.7.2) of a small element; against the largest weight they are 0.8e-11 and 1.1e-11.
        want = np.asarray(one.weights)
        assert np.max(np.abs(np.asarray(runs.weights[k]) - want)) <= 1e-10 * np.abs(want).max()


def test_sweep_plant_axes_and_j2_reach_the_plant():
    base = sj.get_scenario("lqrnn-physical")
    table = sweep_table({"plant_a": "11000:11200:2", "plant_e": "0.01"}, j2="both")
    rows = table_scenarios(base, table)
    assert [(s.plant_chief.a_km, s.plant_chief.e, s.plant_j2, s.j2) for s in rows] == [
        (11000.0, 0.01, False, False), (11000.0, 0.01, True, True),
        (11200.0, 0.01, False, False), (11200.0, 0.01, True, True)]


def test_cli_solve_lqr_nn_with_a_plant_section(tmp_path, capsys):
    scenario = sj.get_scenario("lqrnn-physical").replace(tf_s=200.0, name="short")
    path = tmp_path / "s.toml"
    path.write_text(sj.scenario_to_toml(scenario))
    assert "[plant]" in path.read_text()
    status = main(["solve", "--method", "lqr-nn", "--scenario-file", str(path), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert status == 0 and doc["method"] == "lqr-nn"
    assert 0 <= doc["identified_disturbance_error"] < 0.05
    p = scenario.params()
    assert doc["terminal_error"] == pytest.approx(
        np.asarray(solve_lqr_nn(p).truth_states[-1] - target_state(p)).tolist(), abs=1e-12)
    assert main(["solve", "--method", "lqr", "--posing", "thesis", "--scenario",
                 "thesis-lqrnn"]) == 2
    assert "--posing applies to lqr-nn" in capsys.readouterr().err


def test_resume_refuses_other_solver_options(tmp_path):
    base = sj.get_scenario("lqrnn-physical").replace(tf_s=20.0)
    table = sweep_table({"plant_e": "0.03"})
    sj.run_sweep(base, table, str(tmp_path), method="sdre", progress=False)
    with pytest.raises(SweepError, match="different sweep.*design"):
        sj.run_sweep(base, table, str(tmp_path), method="sdre", resume=True, progress=False,
                     design="plant")
