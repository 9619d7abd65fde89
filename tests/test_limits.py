"""Control limits (`[limits]`): the scenario section, the bounded MPSP/G-MPSP update against its
optimality conditions and against IPOPT on the same bounded problem, and honest `infeasible`
statuses."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import shipped_jit

import sff_jax as sj
from sff_jax._scenario.scenario import ScenarioError
from sff_jax._scenario.toml_file import scenario_from_mapping, scenario_to_toml
from sff_jax._static_programming.bounds import bounded_update, project, warm_start


def _limited(name, u_max, norm, **changes):
    return sj.get_scenario(name).replace(limits=sj.Limits(u_max, norm), **changes)


@pytest.mark.parametrize(("limits", "match"), [
    (sj.Limits(0.0), "limits.u_max_km_s2 = 0.0: the control limit must be > 0"),
    (sj.Limits(float("nan")), "limits.u_max_km_s2 = nan: must be a finite number"),
    (sj.Limits(-1e-6, "ball"), "limits.u_max_km_s2 = -1e-06"),
    (sj.Limits(1e-6, "sphere"), "limits.norm = 'sphere': choose one of 'box', 'ball'"),
    (sj.Limits("1e-6"), "limits.u_max_km_s2 = '1e-6': must be a number"),
])
def test_bad_limits_are_refused_by_key(limits, match):
    with pytest.raises(ScenarioError, match=match):
        sj.get_scenario("thesis-mpsp-ecc").replace(limits=limits)


def test_limits_section_round_trips_through_toml():
    s = _limited("thesis-mpsp-ecc", 2.5e-7, "ball")
    text = scenario_to_toml(s)
    assert "[limits]\nu_max_km_s2 = 2.5e-07\nnorm = \"ball\"" in text
    import tomllib

    back = scenario_from_mapping(tomllib.loads(text))
    assert back.limits == s.limits and back.params().limits.norm == "ball"
    doc = tomllib.loads(text)
    doc["limits"]["thrust"] = 1.0
    with pytest.raises(ScenarioError, match="limits.thrust: unknown key"):
        scenario_from_mapping(doc)
    del doc["limits"]["thrust"], doc["limits"]["u_max_km_s2"]
    with pytest.raises(ScenarioError, match="limits.u_max_km_s2: missing key"):
        scenario_from_mapping(doc)


def _random_subproblem(seed, n=40, p=6, batch=()):
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(n, p, 3) + batch)
    U_free = rng.normal(size=(n, 3) + batch)
    c = np.einsum("kpm...,km...->p...", B, U_free)  # reachable with |u| ~ 1
    return jnp.asarray(B), jnp.asarray(c)


@pytest.mark.parametrize("norm", ["box", "ball"])
def test_bounded_subproblem_meets_its_optimality_conditions(norm):
    """A convex QP: U = P(Bᵀν/r) with ΣB_kU_k = c is necessary and sufficient. Checked
    directly, plus |U| ≤ u_max, an active set, and the effort of an independent SciPy solve."""
    from scipy.optimize import minimize

    B, c = _random_subproblem(1)
    r_k = jnp.asarray(2.0)
    unbounded = jnp.einsum("kpm,kqm->pq", B, B) / r_k
    nu0 = jnp.linalg.solve(unbounded, c)
    U_free = jnp.einsum("kpm,p->km", B, nu0) / r_k
    peak = float(jnp.max(jnp.abs(U_free) if norm == "box" else jnp.linalg.norm(U_free, axis=1)))
    limits = sj.ControlLimits(u_max=jnp.asarray(0.6 * peak), norm=norm)
    out = bounded_update(B, c, r_k, limits, nu0)
    U, nu = np.asarray(out.controls), out.multiplier
    assert bool(out.converged) and not bool(out.infeasible)
    np.testing.assert_allclose(np.einsum("kpm,km->p", B, U), c, rtol=0, atol=1e-12 * peak * 40)
    np.testing.assert_allclose(U, project(jnp.einsum("kpm,p->km", B, nu) / r_k,
                                          limits.u_max, norm), rtol=0, atol=1e-14 * peak)
    size = np.abs(U) if norm == "box" else np.linalg.norm(U, axis=1)
    u_max = float(limits.u_max)
    assert size.max() <= u_max * (1 + 1e-12)
    assert np.mean(size >= u_max * (1 - 1e-12)) > 0.05  # the bound is active somewhere

    from scipy.optimize import Bounds, LinearConstraint, NonlinearConstraint

    Bm = np.asarray(B).transpose(1, 0, 2).reshape(6, -1)  # ΣB_kU_k as one (6, 3N) matrix
    cons = [LinearConstraint(Bm, np.asarray(c), np.asarray(c))]
    kw = {}
    if norm == "box":
        kw["bounds"] = Bounds(-u_max, u_max)
    else:
        cons.append(NonlinearConstraint(lambda x: (x.reshape(-1, 3) ** 2).sum(axis=1), -np.inf,
                                        u_max**2))
    ref = minimize(lambda x: 0.5 * float(r_k) * x @ x, np.zeros(U.size),
                   jac=lambda x: float(r_k) * x, hess=lambda x: float(r_k) * np.eye(x.size),
                   constraints=cons, method="trust-constr",
                   options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000}, **kw)
    assert ref.constr_violation <= 1e-9
    assert 0.5 * float(r_k) * np.sum(U**2) == pytest.approx(ref.fun, rel=1e-7)
    assert 0.5 * float(r_k) * np.sum(U**2) <= ref.fun * (1 + 1e-9)  # and no worse


def test_bounded_subproblem_batch_last_equals_one_at_a_time():
    B, c = _random_subproblem(2, batch=(3,))
    r_k = jnp.array([1.0, 2.0, 0.5])
    nu0 = jnp.zeros((6, 3))
    free = jnp.stack([jnp.einsum("kpm,p->km", B[..., g],
                                 jnp.linalg.solve(jnp.einsum("kpm,kqm->pq", B[..., g],
                                                             B[..., g]) / r_k[g], c[:, g]))
                      / r_k[g] for g in range(3)], axis=-1)
    for norm in ("box", "ball"):
        size = jnp.abs(free) if norm == "box" else jnp.linalg.norm(free, axis=1)[:, None]
        # 0.7 and 0.8 of the peak: active, feasible; 0.2: infeasible (the flags must agree)
        u_max = jnp.array([0.7, 0.8, 0.2]) * size.max(axis=(0, 1))
        batch = bounded_update(B, c, r_k, sj.ControlLimits(u_max, norm), nu0)
        assert [bool(v) for v in batch.infeasible] == [False, False, True]
        for g in range(3):
            one = bounded_update(B[..., g], c[:, g], r_k[g], sj.ControlLimits(u_max[g], norm),
                                 nu0[:, g])
            assert bool(batch.infeasible[g]) == bool(one.infeasible)
            if not bool(one.infeasible):  # (an infeasible one's iterate runs off to infinity)
                np.testing.assert_allclose(batch.controls[..., g], one.controls, rtol=1e-10,
                                           atol=1e-13)


@pytest.mark.parametrize("norm", ["box", "ball"])
def test_warm_start_from_the_optimum_ends_at_once_and_equals_the_cold_solve(norm):
    """The outer iteration's fixed point: the warm start explains the optimum's controls, so
    the Newton iteration takes at most one step (with the box, on the warm start's own matrix),
    from a slightly moved target too, and lands where the cold start lands."""
    B, c = _random_subproblem(3, batch=(2,))
    r_k = jnp.array([1.0, 3.0])
    nu0 = jnp.zeros((6, 2))
    u_max = jnp.array([0.5, 0.6])
    limits = sj.ControlLimits(u_max, norm)
    cold = bounded_update(B, c, r_k, limits, nu0)
    assert bool(jnp.all(cold.converged)) and int(cold.newton_iterations) >= 2
    for target in (c, c * (1 + 1e-9)):
        ref = bounded_update(B, target, r_k, limits, nu0)
        warm = bounded_update(B, target, r_k, limits, nu0,
                              warm=warm_start(B, cold.controls, r_k, limits))
        assert bool(jnp.all(warm.converged)) and int(warm.newton_iterations) <= 1
        np.testing.assert_allclose(warm.controls, ref.controls, rtol=0,
                                   atol=1e-12 * float(u_max.max()))


def test_unreachable_subproblem_is_proven_infeasible():
    B, c = _random_subproblem(3)
    limits = sj.ControlLimits(u_max=jnp.asarray(1e-3), norm="box")
    out = bounded_update(B, c, jnp.asarray(1.0), limits, jnp.zeros(6))
    assert bool(out.infeasible) and not bool(out.converged)
    # the certificate: a direction d with dᵀc above the most any admissible U reaches
    d = np.asarray(out.multiplier) / np.linalg.norm(np.asarray(out.multiplier))
    reach = 1e-3 * np.abs(np.einsum("kpm,p->km", np.asarray(B), d)).sum()
    assert d @ np.asarray(c) > reach


@pytest.fixture(scope="module")
def unbounded_ecc():
    s = sj.get_scenario("thesis-mpsp-ecc")
    sol = sj.solve(s.params(), sj.MPSP(), model="kepler")
    U = np.asarray(sol.controls)
    return s, {"box": np.abs(U).max(), "ball": np.linalg.norm(U, axis=1).max()}


@pytest.mark.parametrize("norm", ["box", "ball"])
def test_bounded_mpsp_equals_ipopt_at_80_percent_of_the_peak(unbounded_ecc, norm):
    """thesis-mpsp-ecc with u_max at 80 % of the unbounded optimum's peak: MPSP-RK4's effort
    equals IPOPT's on the same bounded RK4 problem to 1e-6, every |u| ≤ u_max(1 + 1e-12),
    and the controls reach the target on the truth plant to 1e-9 km."""
    pytest.importorskip("casadi")
    base, peaks = unbounded_ecc
    s = base.replace(limits=sj.Limits(0.8 * peaks[norm], norm))
    sol = sj.solve(s.params(), sj.MPSP(), model="kepler")
    assert int(sol.status) == sj.Status.CONVERGED
    U = np.asarray(sol.controls)
    size = np.abs(U) if norm == "box" else np.linalg.norm(U, axis=1)
    assert size.max() <= s.limits.u_max_km_s2 * (1 + 1e-12)
    assert np.mean(size >= s.limits.u_max_km_s2 * (1 - 1e-9)) > 0.01
    assert float(sol.terminal_position_error) <= 1e-9
    ref = sj.solve(s, sj.IPOPT(), model="kepler")
    assert int(ref.status) == sj.Status.CONVERGED
    assert float(sol.effort) == pytest.approx(float(ref.effort), rel=1e-6)
    assert float(sol.effort) > float(sj.solve(base.params(), sj.MPSP(), model="kepler").effort)


def test_bounded_gmpsp_and_batched_solves_agree_with_the_reference(unbounded_ecc):
    base, peaks = unbounded_ecc
    s = base.replace(limits=sj.Limits(0.8 * peaks["box"], "box"))
    g = sj.solve(s.params(), sj.GMPSP(), model="kepler")
    assert int(g.status) == sj.Status.CONVERGED
    assert np.abs(np.asarray(g.controls)).max() <= s.limits.u_max_km_s2 * (1 + 1e-12)
    m = sj.solve(s.params(), sj.MPSP(), model="kepler")
    # G-MPSP's zero-order-hold continuous problem and MPSP's RK4 map differ by ~Δt⁴ terms
    assert float(g.effort) == pytest.approx(float(m.effort), rel=1e-5)
    scenarios = [s.replace(limits=sj.Limits(f * peaks["box"], "box")) for f in (0.8, 0.9)]
    stacked = jax.tree.map(lambda *v: jnp.stack(v), *[x.params() for x in scenarios])
    # batched (each method's batch-last iteration, the limits chunked with the scenarios)
    # against one solve at a time
    for solver in (sj.MPSP(), sj.GMPSP()):
        batch = jax.vmap(lambda q, solver=solver: sj.solve(q, solver, model="kepler",
                                                           verify=False))(stacked)
        for k, sc in enumerate(scenarios):
            one = sj.solve(sc.params(), solver, model="kepler", verify=False)
            np.testing.assert_allclose(np.asarray(batch.controls[k]), np.asarray(one.controls),
                                       rtol=1e-9, atol=1e-9 * sc.limits.u_max_km_s2,
                                       err_msg=solver.method)
            assert int(batch.status[k]) == int(one.status) == sj.Status.CONVERGED


@pytest.mark.parametrize("method", ["mpsp", "gmpsp"])
def test_a_limit_below_what_the_transfer_needs_is_infeasible(unbounded_ecc, method):
    base, peaks = unbounded_ecc
    s = base.replace(limits=sj.Limits(0.05 * peaks["ball"], "ball"))
    solver = sj.MPSP() if method == "mpsp" else sj.GMPSP()
    sol = sj.solve(s.params(), solver, model="kepler", verify=False)
    assert int(sol.status) == sj.Status.INFEASIBLE
    assert np.linalg.norm(np.asarray(sol.controls), axis=1).max() <= \
        s.limits.u_max_km_s2 * (1 + 1e-12)


@pytest.fixture(scope="module")
def short_ecc():
    """thesis-mpsp-ecc with t_f = 300 s (N = 300) and its unbounded MPSP-RK4 peaks."""
    s = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=300.0)
    U = np.asarray(sj.solve(s.params(), sj.MPSP(), model="kepler", verify=False).controls)
    return s, {"box": np.abs(U).max(), "ball": np.linalg.norm(U, axis=1).max()}


def test_fatrop_with_box_limits_returns_admissible_controls_at_the_bounded_optimum(short_ecc):
    """fatrop relaxes its inequalities by 1e-8: its controls overshot u_max by 1e-8 relative
    and so reported an effort 1e-9 below the exact bounded optimum. Now every |u_i| ≤ u_max,
    the effort is not below MPSP-RK4's bounded optimum on the same problem (the exact one) and
    equals it to 1e-12, and the states are the RK4 map's under the returned controls."""
    pytest.importorskip("casadi")
    from sff_jax._solve.ipopt import FatropTransfer

    base, peaks = short_ecc
    s = base.replace(limits=sj.Limits(0.8 * peaks["box"], "box"))
    exact = float(sj.solve(s.params(), sj.MPSP(), model="kepler", verify=False).effort)
    problem = FatropTransfer.for_scenario(s, "kepler")
    result = problem.solve(s)
    assert result.status == "Solve_Succeeded"
    assert np.abs(result.controls).max() <= s.limits.u_max_km_s2
    assert exact * (1 - 1e-13) <= result.effort <= exact * (1 + 1e-12)
    np.testing.assert_array_equal(result.states,
                                  problem.rollout(result.states[0], result.controls))
    assert np.abs(result.states[-1] - np.asarray(sj.target_state(s.params()))).max() <= 1e-9


def test_fatrop_reports_an_infeasible_limit_as_infeasible(short_ecc):
    """At 5 % of the peak no admissible history reaches the target: fatrop, which has no
    infeasibility test of its own, stops `failed`; IPOPT's restoration phase proves the same
    problem infeasible, so the peer says `infeasible` as the IPOPT peer does."""
    pytest.importorskip("casadi")
    base, peaks = short_ecc
    s = base.replace(limits=sj.Limits(0.05 * peaks["box"], "box"))
    sol = sj.solve(s, sj.FATROP(), model="kepler")
    assert int(sol.status) == sj.Status.INFEASIBLE
    assert np.abs(np.asarray(sol.controls)).max() <= s.limits.u_max_km_s2


def test_cli_exits_with_the_non_convergence_status_when_infeasible(tmp_path, capsys,
                                                                    unbounded_ecc):
    import json

    from sff_jax._cli.main import EXIT_NOT_CONVERGED, main

    base, peaks = unbounded_ecc
    path = tmp_path / "s.toml"
    path.write_text(scenario_to_toml(dataclasses.replace(
        base, limits=sj.Limits(0.05 * peaks["box"], "box"))))
    code = main(["solve", "--method", "mpsp", "--model", "kepler", "--scenario-file",
                 str(path), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == EXIT_NOT_CONVERGED and doc["status"] == "infeasible"


@pytest.mark.parametrize("norm", ["box", "ball"])
def test_implicit_gradient_of_a_bounded_solve_matches_central_differences(unbounded_ecc,
                                                                          norm):
    """Active set held fixed (saturated axes or steps move with u_max only): ∂effort/∂u_max,
    ∂/∂e and ∂/∂ρ_f of the bounded optimum at 80 % of the peak against central differences
    of the solver itself, to 1e-6 relative."""
    from sff_jax._scenario.keys import base_value

    base, peaks = unbounded_ecc
    s = base.replace(limits=sj.Limits(0.8 * peaks[norm], norm))
    keys = ("limits.u_max_km_s2", "chief.e", "deputy.final.rho_km")
    build = sj.params_with(s, keys)
    x = jnp.array([base_value(s, k) for k in keys])

    def effort(x):
        return sj.solve(build(x), sj.MPSP(), model="kepler", verify=False).effort

    check = sj.check_gradient(effort, x, rel_step=1e-5, scale=jnp.abs(x))
    assert check.max_relative_error <= 1e-6, check
    assert float(check.gradient[0]) < 0  # more thrust allowed: less effort


def test_bounded_mpsp_euler_converges_within_the_limit(unbounded_ecc):
    base, peaks = unbounded_ecc
    s = base.replace(limits=sj.Limits(0.8 * peaks["box"], "box"))
    sol = sj.solve(s.params(), sj.MPSP(scheme="euler"), model="kepler", verify=False)
    assert int(sol.status) == sj.Status.CONVERGED
    U = np.abs(np.asarray(sol.controls))
    assert U.max() <= s.limits.u_max_km_s2 * (1 + 1e-12)
    assert np.mean(U >= s.limits.u_max_km_s2 * (1 - 1e-9)) > 0.01


def test_lqr_and_sdre_fly_saturated_commands(unbounded_ecc):
    """The trackers are not told of the limit: their commands are clipped and the terminal
    error shows the cost (LQR's first command is ~4x the bounded optimum's peak here)."""
    base, peaks = unbounded_ecc
    for norm in ("box", "ball"):
        s = base.replace(limits=sj.Limits(0.8 * peaks[norm], norm))
        for solver in (sj.LQR(), sj.SDRE()):
            solve = functools.partial(sj.solve, solver=solver, model="kepler")
            if isinstance(solver, sj.SDRE):  # run-bound: a CARE every step (conftest.py)
                solve = shipped_jit(solve)
            free, clipped = solve(base.params()), solve(s.params())
            U = np.asarray(clipped.controls)
            size = np.abs(U) if norm == "box" else np.linalg.norm(U, axis=1)
            assert size.max() <= s.limits.u_max_km_s2 * (1 + 1e-12)
            U_free = np.asarray(free.controls)
            assert (np.abs(U_free) if norm == "box" else np.linalg.norm(U_free, axis=1)).max() \
                > s.limits.u_max_km_s2  # the limit bites
            assert float(clipped.terminal_position_error) != float(free.terminal_position_error)


def test_control_limit_is_a_sweep_axis():
    from sff_jax._batch.sweep import sweep_table, table_scenarios

    base = sj.get_scenario("thesis-mpsp-ecc")
    rows = table_scenarios(base, sweep_table({"limits.u_max_km_s2": "1e-7:3e-7:3"}))
    assert [r.limits for r in rows] == [sj.Limits(u, "box") for u in (1e-7, 2e-7, 3e-7)]
    ball = base.replace(limits=sj.Limits(1e-6, "ball"))
    rows = table_scenarios(ball, sweep_table({"limits.u_max_km_s2": "2e-7"}))
    assert rows[0].limits == sj.Limits(2e-7, "ball")
    with pytest.raises(Exception, match="limits.u_max_km_s2 = -1e-07"):
        table_scenarios(base, sweep_table({"limits.u_max_km_s2": "-1e-7"}))
