"""Minimum-fuel transfers (`[objective] cost = "fuel"`, docs/fuel.md): the Δv optimum of
MPSP-RK4 against IPOPT's on the same RK4 problem (slack reformulation), G-MPSP against
MPSP, batched against one at a time, the envelope derivative against central differences,
and the refusals."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sff_jax as sj
from sff_jax._scenario.scenario import ScenarioError
from sff_jax._scenario.toml_file import scenario_from_mapping, scenario_to_toml

CASES = {
    # (preset, shortened transfer, model): the thesis' eccentric case, and an untuned one
    # with J2 on an inclined eccentric chief
    "ecc": ("thesis-mpsp-ecc", 600.0, 2.0, "kepler"),
    "j2": ("thesis-mpsp-j2", 500.0, 2.5, "j2"),
}


def _fuel(value, dt, norm):
    U = np.asarray(value)
    return dt * (np.abs(U).sum() if norm == "box" else np.linalg.norm(U, axis=1).sum())


@functools.cache
def _energy(case):
    name, tf, dt, model = CASES[case]
    s = sj.get_scenario(name).replace(tf_s=tf, dt_s=dt)
    sol = sj.solve(s.params(), sj.MPSP(), model=model)
    assert int(sol.status) == sj.Status.CONVERGED
    U = np.asarray(sol.controls)
    return s, U, {"box": np.abs(U).max(), "ball": np.linalg.norm(U, axis=1).max()}


def _fuel_scenario(case, norm, fraction):
    s, _, peaks = _energy(case)
    limits = None if fraction is None else sj.Limits(fraction * peaks[norm], norm)
    return s.replace(objective=sj.Objective("fuel", norm), limits=limits)


@pytest.mark.parametrize(("case", "norm", "fraction"), [
    ("ecc", "ball", None), ("ecc", "ball", 0.8), ("ecc", "box", None), ("ecc", "box", 0.8),
    ("j2", "ball", 0.8), ("j2", "box", None)])
def test_fuel_mpsp_equals_ipopt_on_the_same_rk4_problem(case, norm, fraction):
    """The fuel MPSP-RK4 optimum's Δv equals IPOPT's (S ≥ |V| for the ball, V = P − M for
    the box) to 1e-6 relative, with a thrust limit at 80 % of the energy optimum's peak and
    without one; the terminal constraint on the method's model ≤ 1e-9 km; the limit held;
    and the Δv is below the energy optimum's."""
    pytest.importorskip("casadi")
    s = _fuel_scenario(case, norm, fraction)
    model = CASES[case][3]
    sol = sj.solve(s.params(), sj.MPSP(), model=model)
    assert int(sol.status) == sj.Status.CONVERGED
    assert float(sol.predicted_terminal_position_error) <= 1e-9
    if model == "kepler":  # exact relative dynamics: the truth plant meets the target too
        assert float(sol.terminal_position_error) <= 1e-9
    dv = float(sol.info["fuel_km_s"])
    assert dv == pytest.approx(_fuel(sol.controls, s.dt_s, norm), rel=1e-14)
    if fraction is not None:
        U = np.asarray(sol.controls)
        size = np.abs(U) if norm == "box" else np.linalg.norm(U, axis=1)
        assert size.max() <= s.limits.u_max_km_s2 * (1 + 1e-12)
    _, U_energy, _ = _energy(case)
    from sff_jax._solve.ipopt import IpoptTransfer

    # IPOPT from the energy optimum (as a CasADi user would start it)
    ref = IpoptTransfer.for_scenario(s, model).solve(s, controls0=U_energy)
    assert ref.status == "Solve_Succeeded"
    assert dv == pytest.approx(ref.delta_v, rel=1e-6)
    assert dv < _fuel(U_energy, s.dt_s, norm)


@pytest.mark.parametrize(("norm", "fraction"), [("ball", 0.8), ("box", None)])
def test_fuel_gmpsp_agrees_with_mpsp(norm, fraction):
    s = _fuel_scenario("ecc", norm, fraction)
    m = sj.solve(s.params(), sj.MPSP(), model="kepler")
    g = sj.solve(s.params(), sj.GMPSP(), model="kepler")
    assert int(g.status) == int(m.status) == sj.Status.CONVERGED
    assert float(g.info["fuel_km_s"]) == pytest.approx(float(m.info["fuel_km_s"]), rel=1e-6)


def test_batched_fuel_solves_equal_one_at_a_time():
    scenarios = [_fuel_scenario("ecc", "ball", f) for f in (0.8, 0.9)]
    stacked = jax.tree.map(lambda *v: jnp.stack(v), *[x.params() for x in scenarios])
    for solver in (sj.MPSP(), sj.GMPSP()):
        batch = jax.vmap(lambda q, solver=solver: sj.solve(q, solver, model="kepler",
                                                           verify=False))(stacked)
        for k, sc in enumerate(scenarios):
            one = sj.solve(sc.params(), solver, model="kepler", verify=False)
            assert int(batch.status[k]) == int(one.status) == sj.Status.CONVERGED
            assert float(batch.info["fuel_km_s"][k]) == pytest.approx(
                float(one.info["fuel_km_s"]), rel=1e-9)


@pytest.mark.parametrize(("key", "get"), [
    ("limits.u_max_km_s2", lambda q: q.limits.u_max),
])
def test_fuel_gradient_matches_central_differences_on_a_bounded_case(key, get):
    """∂Δv*/∂key by the envelope theorem through the converged multipliers against central
    differences of re-solved optima (relative step 1e-4), to 1e-5."""
    import equinox as eqx

    s = _fuel_scenario("ecc", "ball", 0.8)
    p = s.params()
    solver = sj.MPSP()

    def dv(q):
        return sj.solve(q, solver, model="kepler").info["fuel_km_s"]

    grad = float(get(jax.grad(dv)(p)))
    x0 = float(get(p))
    h = 1e-4 * abs(x0)
    fd = (float(dv(eqx.tree_at(get, p, jnp.asarray(x0 + h))))
          - float(dv(eqx.tree_at(get, p, jnp.asarray(x0 - h))))) / (2 * h)
    assert grad == pytest.approx(fd, rel=1e-5), key


def test_feedback_methods_refuse_a_fuel_objective():
    s = _fuel_scenario("ecc", "ball", None)
    for solver in (sj.LQR(), sj.SDRE(), sj.LQRNN()):
        with pytest.raises(ValueError, match="objective.cost = 'fuel'"):
            sj.solve(s, solver)


def test_timed_solves_check_their_inputs_as_solve_does():
    # the CLI's timed solves build their programs without `solve`: they run its checks too
    from sff_jax._solve.timed import solve_timed

    with pytest.raises(ValueError, match="objective.cost = 'fuel'"):
        solve_timed(_fuel_scenario("ecc", "ball", None), "lqr")


def test_an_infeasible_fuel_limit_ends_infeasible():
    s, _, peaks = _energy("ecc")
    s = s.replace(objective=sj.Objective("fuel", "ball"),
                  limits=sj.Limits(0.05 * peaks["ball"], "ball"))
    sol = sj.solve(s.params(), sj.MPSP(), model="kepler", verify=False)
    assert int(sol.status) == sj.Status.INFEASIBLE


@pytest.mark.parametrize(("objective", "limits", "match"), [
    (sj.Objective("time"), None, "objective.cost = 'time': choose one of 'energy', 'fuel'"),
    (sj.Objective("fuel", "sphere"), None, "objective.norm = 'sphere'"),
    (sj.Objective("fuel", "ball"), sj.Limits(1e-6, "box"), "the same norm"),
])
def test_bad_objectives_are_refused_by_key(objective, limits, match):
    with pytest.raises(ScenarioError, match=match):
        sj.get_scenario("thesis-mpsp-ecc").replace(objective=objective, limits=limits)


def test_objective_section_round_trips_through_toml():
    s = _fuel_scenario("ecc", "box", 0.8)
    text = scenario_to_toml(s)
    assert "[objective]" in text and 'cost = "fuel"' in text
    import tomllib

    back = scenario_from_mapping(tomllib.loads(text))
    assert back.objective == s.objective and back.params().objective.norm == "box"
    # the norm defaults to the limit's
    doc = tomllib.loads(scenario_to_toml(s.replace(objective=sj.Objective("fuel"))))
    assert scenario_from_mapping(doc).params().objective.norm == "box"


@pytest.mark.parametrize("method", ["lqr", "sdre", "fsdre", "lqr-nn"])
def test_cli_refuses_a_fuel_objective_for_a_feedback_method(method, capsys):
    from sff_jax._cli.main import EXIT_BAD_INPUT, main

    code = main(["solve", "--method", method, "--objective", "fuel"])
    assert code == EXIT_BAD_INPUT
    assert "objective.cost = 'fuel'" in capsys.readouterr().err
