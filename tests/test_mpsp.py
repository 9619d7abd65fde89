"""MPSP and G-MPSP against the IPOPT optimum of the same discretised problem and the truth
plant; the fatrop peer against IPOPT; J2 transfers; batches; statuses."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sff_jax as sj
from sff_jax._solve.ipopt import solve_fatrop, solve_ipopt


def _own(name, a, e, rho_f, i=0.0, j2=False):
    base = sj.get_scenario("thesis-mpsp-ecc")
    return base.replace(name=name, chief=sj.ChiefElements(a, e, i, 0.0, 0.0, 10.0),
                        final=sj.RelativeOrbit(rho_f, 60.0, 0.0, 0.0, 1.5, 0.0), j2=j2)


SCENARIOS = {
    "thesis-mpsp-circ": sj.get_scenario("thesis-mpsp-circ"),
    "thesis-mpsp-ecc": sj.get_scenario("thesis-mpsp-ecc"),
    "thesis-mpsp-100km": sj.get_scenario("thesis-mpsp-100km"),
    "own-e030-rho50": _own("own-e030-rho50", 12000.0, 0.3, 50.0),
    "own-e040-rho80": _own("own-e040-rho80", 15000.0, 0.4, 80.0),
}


def _pos(v):
    return float(np.linalg.norm(np.asarray(v)[0::2]))


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_mpsp_rk4_equals_ipopt_optimum_and_reaches_target_on_truth(name):
    scenario = SCENARIOS[name]
    p = scenario.params()
    mpsp = sj.solve(p, sj.MPSP(scheme="rk4"), model="kepler")
    ipopt = solve_ipopt(scenario, "kepler")
    assert ipopt.status == "Solve_Succeeded"
    assert int(mpsp.status) == sj.Status.CONVERGED
    # the bounds the README publishes: effort to IPOPT's 1e-10 relative, truth error 1e-11 km
    assert abs(float(mpsp.effort) - ipopt.effort) <= 1e-10 * ipopt.effort
    # Optimised on the inertial model itself, the controls hit the target on the truth plant.
    on_truth = sj.solve(p, sj.MPSP(scheme="rk4"), model="truth")
    assert int(on_truth.status) == sj.Status.CONVERGED
    assert _pos(on_truth.terminal_error) <= 1e-11
    assert abs(float(on_truth.effort) - ipopt.effort) <= 1e-10 * ipopt.effort


@pytest.mark.parametrize(("name", "model"), [("thesis-mpsp-ecc", "kepler"),
                                           ("thesis-mpsp-j2", "j2")])
def test_fatrop_peer_equals_ipopt_and_mpsp(name, model):
    """The stage-wise problem fatrop solves is the one IPOPT solves: the same optimum (effort
    to 1e-10 relative, controls to 1e-7 of their peak), which MPSP-RK4 on the same model
    reaches too; through the public entry point it is scored on the truth plant, as MPSP's
    controls are. (t_f = 300 s:
    fatrop's first solve of a 2000-stage problem spends ~20 s in CasADi's set-up.)"""
    scenario = (SCENARIOS.get(name) or sj.get_scenario(name)).replace(tf_s=300.0)
    fatrop, ipopt = sj.solve(scenario, sj.FATROP(), model=model), solve_ipopt(scenario, model)
    assert fatrop.method == "fatrop" and ipopt.status == "Solve_Succeeded"
    assert int(fatrop.status) == sj.Status.CONVERGED
    assert abs(float(fatrop.effort) - ipopt.effort) <= 1e-10 * ipopt.effort
    peak = np.max(np.abs(ipopt.controls))
    np.testing.assert_allclose(fatrop.controls, ipopt.controls, rtol=0, atol=1e-7 * peak)
    mpsp = sj.solve(scenario.params(), sj.MPSP(), model=model)
    assert abs(float(mpsp.effort) - float(fatrop.effort)) <= 1e-10 * float(fatrop.effort)
    # controls equal to 1e-7 of the peak move X(t_f) by ~1e-7 km over 300 s
    np.testing.assert_allclose(fatrop.terminal_error, mpsp.terminal_error, rtol=0, atol=1e-6)


def test_fatrop_peer_with_box_limits_reaches_ipopts_optimum():
    """Box limits at 80 % of the unbounded peak (scaled controls, as for IPOPT): fatrop's
    interior-point iterations converge to IPOPT's optimum to the tolerance of both (1e-8
    relative in effort; measured 1.2e-9). With the ball limit |V|² ≤ 1 fatrop stops at its
    iteration limit here, which its status says (docs/methods/mpsp.md)."""
    scenario = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=300.0)
    peak = float(np.max(np.abs(solve_ipopt(scenario, "kepler").controls)))
    bounded = scenario.replace(limits=sj.Limits(0.8 * peak, "box"))
    fatrop, ipopt = solve_fatrop(bounded, "kepler"), solve_ipopt(bounded, "kepler")
    assert fatrop.status == ipopt.status == "Solve_Succeeded"
    assert abs(fatrop.effort - ipopt.effort) <= 1e-8 * ipopt.effort
    assert np.max(np.abs(fatrop.controls)) <= 0.8 * peak * (1 + 1e-8)


@pytest.mark.parametrize("name", ["thesis-mpsp-ecc", "thesis-mpsp-100km", "own-e040-rho80"])
def test_gmpsp_equals_mpsp_rk4_and_converges_fast(name):
    p = SCENARIOS[name].params()
    mpsp = sj.solve(p, sj.MPSP(scheme="rk4"), model="truth")
    gmpsp = sj.solve(p, sj.GMPSP(), model="truth")
    assert int(gmpsp.status) == sj.Status.CONVERGED
    assert int(gmpsp.iterations) <= 10
    # the README's bounds: G-MPSP's effort is MPSP-RK4's to 1e-12, truth error <= 1e-11 km
    assert abs(float(gmpsp.effort) - float(mpsp.effort)) <= 1e-12 * float(mpsp.effort)
    assert _pos(gmpsp.terminal_error) <= 1e-11


def test_mpsp_euler_converges_in_its_own_model_and_reports_the_truth_error():
    p = SCENARIOS["thesis-mpsp-100km"].params()
    euler = sj.solve(p, sj.MPSP(scheme="euler"), model="kepler")
    assert int(euler.status) == sj.Status.CONVERGED
    assert _pos(euler.predicted_terminal_error) <= 1e-9  # its own model: met
    # The discretisation mismatch shows up on the truth plant (metres), and is reported as
    # the controls re-simulated there.
    assert 1e-3 < _pos(euler.terminal_error) < 10.0
    traj = sj.simulate(sj.MODELS["truth"], p.plant, sj.initial_state(p), euler.controls, p.dt)
    np.testing.assert_allclose(euler.terminal_error, traj.states[-1] - sj.target_state(p),
                               atol=1e-12)


J2_SCENARIOS = {
    "thesis-mpsp-j2": sj.get_scenario("thesis-mpsp-j2"),
    "thesis-gmpsp-j2": sj.get_scenario("thesis-gmpsp-j2"),
    "own-j2-e030-i45": _own("own-j2-e030-i45", 12000.0, 0.3, 50.0, i=45.0, j2=True),
}


@pytest.mark.parametrize("name", list(J2_SCENARIOS))
def test_j2_transfers_on_the_inertial_model_reach_the_target(name):
    p = J2_SCENARIOS[name].params()
    on_truth = sj.solve(p, sj.MPSP(), model="truth")
    assert int(on_truth.status) == sj.Status.CONVERGED
    assert _pos(on_truth.terminal_error) <= 1e-6
    g = sj.solve(p, sj.GMPSP(), model="truth")
    assert int(g.status) == sj.Status.CONVERGED and _pos(g.terminal_error) <= 1e-6
    # The thesis' way, on the Hill-frame J2 model: converges there, misses on the truth plant
    # by the model-3 residual (reported, metres).
    hill = sj.solve(p, sj.MPSP(), model="j2")
    assert int(hill.status) == sj.Status.CONVERGED
    assert _pos(hill.predicted_terminal_error) <= 1e-9
    assert _pos(hill.terminal_error) > 1e-5


def test_batch_equals_single_solves_and_an_impossible_case_reports_its_status():
    base = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=400.0)
    cases = [(0.0, 5.0, 10.0), (0.2, 40.0, 80.0), (0.3, 10.0, 200.0)]  # e, ρ_f, θ0 (ν0)
    scenarios = [base.replace(chief=sj.ChiefElements(10000.0, e, 0.0, 0.0, 0.0, nu0),
                              final=sj.RelativeOrbit(rho, 60.0, 0.0, 0.0, 1.5, 0.0))
                 for e, rho, nu0 in cases]
    # A target 10⁷ km away in 400 s: no control history of this problem reaches it.
    scenarios.append(base.replace(final=sj.RelativeOrbit(1e7, 60.0, 0.0, 0.0, 1.5, 0.0)))
    params = [s.params() for s in scenarios]
    batch = jax.tree.map(lambda *v: jnp.stack(v), *params)
    sols = jax.vmap(lambda q: sj.solve(q, sj.MPSP(), model="kepler"))(batch)
    for k, q in enumerate(params[:-1]):
        single = sj.solve(q, sj.MPSP(), model="kepler")
        assert int(sols.status[k]) == sj.Status.CONVERGED
        np.testing.assert_allclose(sols.controls[k], single.controls, rtol=1e-9, atol=1e-15)
        assert float(sols.effort[k]) == pytest.approx(float(single.effort), rel=1e-12)
    assert int(sols.status[-1]) != sj.Status.CONVERGED


def test_zero_guess_and_history():
    p = SCENARIOS["thesis-mpsp-circ"].params()
    sol = sj.solve(p, sj.MPSP(), model="kepler", guess="zero")
    assert int(sol.status) == sj.Status.CONVERGED
    n = int(sol.iterations)
    dy = np.asarray(sol.history["dY_pos_km"])
    assert np.all(np.isfinite(dy[: n + 1])) and np.all(np.isnan(dy[n + 1:]))
    assert dy[n] <= 1e-9 < dy[0]
