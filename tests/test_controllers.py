"""LQR, SDC factorisations, infinite- and finite-time SDRE: exact solutions, identities, the
thesis' qualitative claims on our own numbers, and batches equal single solves. The claims
notebooks/02_lqr_sdre.ipynb shows (SDC Method I ≥ 10× closer than Method II on the eccentric
chief, integral action against a constant disturbance) are asserted in its cells, which
tests/test_notebooks.py runs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla
from conftest import shipped_jit

import sff_jax as sj
from sff_jax._control.finite_sdre import finite_sdre
from sff_jax._control.sdc import (
    j2_sdc_block,
    psi,
    sdc_form,
    sdc_matrix,
    sdc_method1,
    sdc_method1_j2,
    sdc_method2,
    sdc_method2_thesis,
)
from sff_jax._control.sdre import integral_augmented, settling_time
from sff_jax._dynamics.hill_models import differential_j2_acceleration, kepler, keplerian_chief

MU = sj.MU_EARTH_KM3_S2


def _pos(v):
    return float(np.linalg.norm(np.asarray(v)[0::2]))


# --- LQR -----------------------------------------------------------------------------------

def test_lqr_gain_equals_scipy():
    p = sj.get_scenario("thesis-lqr-circ").params()
    tracker, care = sj.lqr_tracker(p)
    A = np.asarray(sj.hcw_matrix(p.dynamics.mean_motion))
    B = np.asarray(sj.HILL_B)
    R = 1e9 * np.eye(3)
    P = sla.solve_continuous_are(A, B, np.eye(6), R)
    K_scipy = np.linalg.solve(R, B.T @ P)
    # SciPy's P carries a relative error ~cond·residual ≈ 1e-8 here: K agrees to that...
    K = np.asarray(tracker.K)
    assert np.linalg.norm(K - K_scipy) <= 1e-7 * np.linalg.norm(K_scipy)
    # ...and to round-off with SciPy's P after Newton–Kleinman steps (SciPy Lyapunov solves).
    for _ in range(3):
        Ac = A - B @ np.linalg.solve(R, B.T @ P)
        Kp = np.linalg.solve(R, B.T @ P)
        P = sla.solve_continuous_lyapunov(Ac.T, -(np.eye(6) + Kp.T @ R @ Kp))
    assert np.linalg.norm(K - np.linalg.solve(R, B.T @ P)) <= 1e-11 * np.linalg.norm(K)
    assert int(care.status) == sj.Status.CONVERGED


def test_lqr_closed_loop_on_hcw_equals_exact_sampled_linear_system():
    """On the HCW plant with X_d an HCW solution, the tracking error obeys the exact ZOH
    recursion e_{k+1} = (Φ − ΓK)e_k, Φ = e^{AΔt}, Γ = ∫₀^Δt e^{As}ds B."""
    scenario = sj.get_scenario("thesis-lqr-circ").replace(tf_s=600.0)
    p = scenario.params()
    sol = sj.solve(p, sj.LQR(), model="hcw")
    tracker, _ = sj.lqr_tracker(p)
    A = np.asarray(sj.hcw_matrix(p.dynamics.mean_motion))
    M = np.zeros((9, 9))
    M[:6, :6], M[:6, 6:] = A, np.asarray(sj.HILL_B)
    E = sla.expm(M * 1.0)
    phi, gamma = E[:6, :6], E[:6, 6:]
    K = np.asarray(tracker.K)
    x_d = np.asarray(jax.vmap(tracker.target.state)(sol.ts))
    e = [np.asarray(sol.states[0]) - x_d[0]]
    for _ in range(scenario.n_steps):
        e.append((phi - gamma @ K) @ e[-1])
    np.testing.assert_allclose(np.asarray(sol.states) - x_d, np.array(e), atol=1e-10)


def test_lqr_eccentric_chief_is_worse_than_circular():
    """Thesis label STATE_ERROR_LQR: the HCW design degrades on an eccentric chief."""
    circ = sj.solve(sj.get_scenario("thesis-lqr-circ").params(), sj.LQR())
    ecc = sj.solve(sj.get_scenario("thesis-lqr-ecc").params(), sj.LQR())
    assert _pos(ecc.terminal_error) > 10 * _pos(circ.terminal_error)
    assert int(circ.status) == int(ecc.status) == sj.Status.CONVERGED


# --- SDC -----------------------------------------------------------------------------------

def _random_states(seed, scale_km, count=20):
    rng = np.random.default_rng(seed)
    scale = np.array([scale_km, scale_km * 1e-3] * 3)
    return rng.standard_normal((count, 6)) * scale


@pytest.mark.parametrize("scale_km", [0.01, 1.0, 100.0, 1000.0])
def test_sdc_method1_reproduces_the_nonlinear_model(scale_km):
    params = sj.get_scenario("thesis-sdre-inf").params().dynamics
    _check_factorisation(sdc_method1, params, _random_states(1, scale_km), 37.0)


def _check_factorisation(sdc, params, states, t_step):
    ts = t_step * jnp.arange(len(states))
    f = jax.vmap(lambda t, X: kepler(t, X, jnp.zeros(3), params))(ts, states)
    AX = jax.vmap(lambda t, X: sdc(t, X, params) @ X)(ts, states)
    for a, b in zip(np.asarray(AX), np.asarray(f), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15 * np.abs(b).max())


@pytest.mark.parametrize("scale_km", [0.01, 1.0, 100.0, 1000.0])
def test_sdc_method2_reproduces_the_nonlinear_model_on_circular_chiefs(scale_km):
    params = sj.get_scenario("thesis-fsdre-e0").params().dynamics
    _check_factorisation(sdc_method2, params, _random_states(2, scale_km), 41.0)


def test_sdc_method2_is_guarded_at_x_zero():
    params = sj.get_scenario("thesis-fsdre-e0").params().dynamics
    A = sdc_method2(0.0, jnp.array([0.0, 1e-3, 5.0, 0.0, 1.0, 0.0]), params)
    assert np.all(np.isfinite(A))


@pytest.mark.parametrize("name", ["thesis-mpsp-j2", "thesis-gmpsp-j2"])
@pytest.mark.parametrize("scale_km", [0.01, 1.0, 100.0, 1000.0])
def test_sdc_j2_form_reproduces_the_j2_model(name, scale_km):
    """A(X)X of the form "1-j2" equals the J2 model's field (kepler + differential J2) to
    round-off, on the J2 presets (e = 0.15 and 0.1, i = 60°) from 10 m to 1000 km."""
    params = sj.get_scenario(name).params().dynamics
    states = _random_states(5, scale_km)
    ts = 53.0 * jnp.arange(len(states))
    f = jax.vmap(lambda t, X: sj.MODELS["j2"].vector_field(t, X, jnp.zeros(3), params))(ts,
                                                                                     states)
    AX = jax.vmap(lambda t, X: sdc_method1_j2(t, X, params) @ X)(ts, states)
    for a, b in zip(np.asarray(AX), np.asarray(f), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15 * np.abs(b).max())
    # the J2 block alone against the differential J2 acceleration it factorises, which keeps
    # full precision at any separation (formed without cancellation): to 2e-14 of each
    # state's largest component (measured 1.4e-15 up to 100 km, 8.6e-15 at 1000 km, where
    # the block's quadrature dominates)
    Grho = np.asarray(jax.vmap(lambda t, X: j2_sdc_block(t, X, params) @ X[0::2])(ts, states))
    ref = np.asarray(jax.vmap(lambda t, X: differential_j2_acceleration(t, X, params))(ts,
                                                                                      states))
    scale = np.max(np.abs(ref), axis=1, keepdims=True)
    assert np.max(np.abs(Grho - ref) / scale) <= 2e-14


def test_sdc_j2_form_without_j2_is_method1():
    params = sj.get_scenario("thesis-sdre-inf").params().dynamics
    assert float(params.j2) == 0.0
    X = jnp.asarray(_random_states(6, 10.0, count=1)[0])
    np.testing.assert_array_equal(sdc_matrix("1-j2", 11.0, X, params),
                                  sdc_matrix("1", 11.0, X, params))


def test_sdc_method2_printed_uses_the_chief_rates():
    """The printed Method II (ν̇(t), r_c(t)) equals the circular one on a circular chief and
    differs on an eccentric one, where neither is exact."""
    X = jnp.asarray(_random_states(7, 10.0, count=1)[0])
    circ = sj.get_scenario("thesis-fsdre-e0").params().dynamics
    np.testing.assert_allclose(sdc_method2_thesis(300.0, X, circ), sdc_method2(300.0, X, circ),
                               rtol=1e-13, atol=1e-20)
    ecc = sj.get_scenario("thesis-fsdre-e015").params().dynamics
    r_c, nu_dot, *_ = keplerian_chief(300.0, ecc)
    A = sdc_method2_thesis(300.0, X, ecc)
    np.testing.assert_allclose(A[1, 3], 2 * nu_dot, rtol=1e-15)
    assert abs(float(A[1, 3]) - 2 * float(ecc.mean_motion)) > 1e-3 * float(A[1, 3])
    f = kepler(300.0, X, jnp.zeros(3), ecc)
    assert float(jnp.abs(A @ X - f).max()) > 1e-6 * float(jnp.abs(f).max())
    del r_c


def test_sdc_form_names():
    assert [sdc_form(v) for v in (1, 2, "1", "2", "1-j2", "2-thesis")] == \
        ["1", "2", "1", "2", "1-j2", "2-thesis"]
    for bad in (3, "3", True, None, "1j2"):
        with pytest.raises(ValueError, match="choose one of 1, 1-j2, 2, 2-thesis"):
            sdc_form(bad)
    with pytest.raises(ValueError, match="choose one of"):
        sj.SDRE(sdc=3)
    assert sj.SDRE(sdc=2) == sj.SDRE(sdc="2")


def test_psi_is_smooth_through_zero_and_matches_its_series():
    xi = np.linspace(-1e-3, 1e-3, 2001)
    # ψ = Σ_{k≥1} c_k ξ^{k−1}/1.5 with (1 − ξ)^{-3/2} = Σ c_k ξ^k, c_k = c_{k−1}(k + ½)/k.
    series = (1 + 1.25 * xi + 35 / 24 * xi**2 + 105 / 64 * xi**3 + 693 / 384 * xi**4
              + 3003 / 1536 * xi**5)
    np.testing.assert_allclose(jax.vmap(psi)(xi), series, rtol=2e-15, atol=0)
    # Closed form far from zero.
    big = np.array([-3.0, -0.5, 0.3, 0.9])
    np.testing.assert_allclose(jax.vmap(psi)(big), ((1 - big) ** -1.5 - 1) / (1.5 * big),
                               rtol=1e-14)
    # First and second derivatives continuous through ξ = 0.
    d1 = jax.vmap(jax.grad(psi))(jnp.array([-1e-12, 0.0, 1e-12]))
    d2 = jax.vmap(jax.grad(jax.grad(psi)))(jnp.array([-1e-12, 0.0, 1e-12]))
    np.testing.assert_allclose(d1, 1.25, rtol=1e-10)
    np.testing.assert_allclose(d2, 35 / 12, rtol=1e-10)


# --- SDRE ----------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["thesis-mpsp-j2", "thesis-gmpsp-j2"])
def test_sdre_with_the_j2_sdc_model_converges_on_the_j2_presets(name):
    """The SDRE whose SDC model includes J2 (form "1-j2"): every CARE solved (residual
    ≤ 1e-10) on the truth plant with J2, tracking within 5 m of the final orbit at t_f."""
    p = sj.get_scenario(name).params()
    assert float(p.dynamics.j2) > 0
    sol = sj.solve(p, sj.SDRE(sdc="1-j2"))
    assert int(sol.status) == sj.Status.CONVERGED
    assert float(sol.info["care_max_residual"]) <= 1e-10
    assert _pos(sol.terminal_error) < 5e-3


def test_sdre_settling_time_grows_with_r_in_one_vmapped_call():
    """Thesis label COMP_R: R = 1e8 … 1e11, one batched solve."""
    base = sj.get_scenario("thesis-sdre-inf")
    rs = [1e8, 1e9, 1e10, 1e11]
    batch = jax.tree.map(lambda *v: jnp.stack(v), *[base.replace(r_weight=r).params()
                                                    for r in rs])
    solve = shipped_jit(lambda q: sj.solve(q, sj.SDRE(), model="kepler"))  # run-bound
    sols = jax.vmap(solve)(batch)
    settle = np.asarray(sols.info["settling_time_s"])
    assert np.all(np.isfinite(settle))
    assert np.all(np.diff(settle) > 0)
    assert np.all(np.diff(np.asarray(sols.delta_v)) < 0)  # and the effort falls
    single = solve(base.replace(r_weight=1e10).params())
    assert float(single.info["settling_time_s"]) == settle[2]


def test_integral_of_the_whole_state_is_not_stabilisable():
    """Why the integral acts on the position error only: with ∫(X − X_d)dt over all six states
    (eq. 27 as printed) the CARE has no stabilising solution, with the three positions it has."""
    p = sj.get_scenario("thesis-sdre-inf").params()
    X = sj.initial_state(p)
    A = sdc_matrix("1", 0.0, X, p.dynamics)
    Q, R = jnp.eye(6), p.r_weight * jnp.eye(3)
    A6 = jnp.block([[A, jnp.zeros((6, 6))], [jnp.eye(6), jnp.zeros((6, 6))]])
    B6 = jnp.concatenate([sj.HILL_B, jnp.zeros((6, 3))])
    full = sj.solve_care(A6, B6, jnp.eye(12), R)
    assert int(full.status) == sj.Status.FAILED
    A3, B3, Q3 = integral_augmented(A, Q, 1e-5 * jnp.eye(3))
    positions = sj.solve_care(A3, B3, Q3, R)
    assert int(positions.status) == sj.Status.CONVERGED
    assert float(positions.residual) < 1e-10


def test_settling_time_definition():
    target = sj.tracking_target(sj.get_scenario("thesis-sdre-inf").params())
    ts = jnp.arange(5.0)
    states = jax.vmap(target.state)(ts) + jnp.array([[3.0], [0.5], [2.0], [0.1], [0.0]]) * \
        jnp.array([1.0, 0, 0, 0, 0, 0])
    assert float(settling_time(ts, states, target, 1.0)) == 3.0
    assert float(settling_time(ts, states, target, 0.01)) == 4.0
    assert float(settling_time(ts, states + 5.0, target, 0.01)) == np.inf


# --- finite-time SDRE ----------------------------------------------------------------------

@pytest.mark.parametrize("name", ["thesis-fsdre-e0", "thesis-fsdre-e005", "thesis-fsdre-e015"])
def test_finite_sdre_method1_meets_the_terminal_constraint(name):
    sol = sj.solve(sj.get_scenario(name).params(), sj.FiniteSDRE(sdc=1))
    assert abs(float(sol.rho_error_pct)) < 1.0  # the thesis' criterion
    assert _pos(sol.terminal_error) < 1e-5      # and far better than it
    assert int(sol.status) == sj.Status.CONVERGED
    u = np.linalg.norm(np.asarray(sol.controls), axis=1)
    assert u[-10:].max() <= 1.5 * u[:-10].max()  # the last steps do not blow up


def test_finite_sdre_freezing_the_last_plans_is_less_accurate():
    """The figure of `sff_jax._control.finite_sdre`'s docstring: re-planning to the last step
    ends 6.8e-8 km from the target on thesis-fsdre-e015, following the last plan open loop over
    5 steps 3.9e-7 km (so `freeze_steps` defaults to 0)."""
    from sff_jax._control.closed_loop import solve_fsdre

    p = sj.get_scenario("thesis-fsdre-e015").params()
    every = _pos(solve_fsdre(p, sdc=1).terminal_error)
    frozen = _pos(solve_fsdre(p, sdc=1, freeze_steps=5).terminal_error)
    assert round(every, 9) == 6.8e-8 and round(frozen, 8) == 3.9e-7


def test_finite_sdre_method1_beats_method2_widely_on_e015():
    p = sj.get_scenario("thesis-fsdre-e015").params()
    one, two = sj.solve(p, sj.FiniteSDRE(sdc=1)), sj.solve(p, sj.FiniteSDRE(sdc=2))
    assert 100 * _pos(one.terminal_error) < _pos(two.terminal_error)


def test_finite_sdre_last_steps_bounded_under_model_mismatch():
    """Designed on a circular chief, flown on the e = 0.5 plant with J2 (thesis-lqrnn): the
    plans must keep correcting to the end without the control blowing up."""
    sol = sj.solve(sj.get_scenario("thesis-lqrnn").params(), sj.FiniteSDRE())
    u = np.linalg.norm(np.asarray(sol.controls), axis=1)
    assert u[-10:].max() <= 1.5 * u[:-10].max()
    assert _pos(sol.terminal_error) < 1e-4


def test_finite_sdre_kept_from_the_target_by_a_limit_is_infeasible():
    """The thruster limit clips the plans' commands: at 5 % of the unbounded peak the hard
    terminal constraint is missed by kilometres (6.8 km here) and the status says
    `infeasible`, not `converged`; a limit above the peak clips nothing and changes nothing.
    (thesis-mpsp-ecc with t_f = 200 s, Δt = 2 s, on the Kepler model.)"""
    base = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=200.0, dt_s=2.0)
    free = sj.solve(base, sj.FiniteSDRE(), model="kepler")
    assert int(free.status) == sj.Status.CONVERGED
    peak = float(np.abs(np.asarray(free.controls)).max())
    tight = sj.solve(base.replace(limits=sj.Limits(0.05 * peak, "box")), sj.FiniteSDRE(),
                     model="kepler")
    assert int(tight.status) == sj.Status.INFEASIBLE
    assert _pos(tight.predicted_terminal_error) > 1.0
    assert np.abs(np.asarray(tight.controls)).max() <= 0.05 * peak * (1 + 1e-12)
    loose = sj.solve(base.replace(limits=sj.Limits(1.5 * peak, "box")), sj.FiniteSDRE(),
                     model="kepler")
    assert int(loose.status) == sj.Status.CONVERGED
    np.testing.assert_array_equal(loose.controls, free.controls)


def test_equilibrated_phi12_is_well_conditioned_at_every_horizon():
    from sff_jax._control.finite_sdre import equilibration

    p = sj.get_scenario("thesis-fsdre-e015").params()
    controller = finite_sdre(p)
    H = controller.hamiltonian(0.0, sj.initial_state(p))
    for horizon in (2000.0, 100.0, 10.0, 1.0):
        M = jax.scipy.linalg.expm(H * horizon)[:6, 6:]
        row, col = equilibration(M)
        assert np.linalg.cond(np.asarray(M * row[:, None] * col[None, :])) < 100
    assert np.linalg.cond(np.asarray(jax.scipy.linalg.expm(H * 2000.0))[:6, 6:]) > 1e5


# --- batches -------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["lqr", "sdre", "fsdre"])
def test_batch_of_scenarios_equals_single_solves(method):
    base = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=300.0)
    cases = [(0.0, 5.0, 60.0), (0.1, 20.0, 120.0), (0.2, 50.0, 300.0)]  # e, ρ_f, θ_f
    scenarios = [base.replace(chief=sj.ChiefElements(10000.0, e, 0.0, 0.0, 0.0, 10.0),
                              final=sj.RelativeOrbit(rho, theta, 0.0, 0.0, 1.5, 0.0))
                 for e, rho, theta in cases]
    solver = {"lqr": sj.LQR(), "sdre": sj.SDRE(), "fsdre": sj.FiniteSDRE()}[method]

    def fn(q, model):
        return sj.solve(q, solver, model=model)
    if method == "sdre":  # run-bound: a CARE every step (tests/conftest.py)
        fn = shipped_jit(fn, static_argnames="model")
    params = [s.params() for s in scenarios]
    batch = jax.tree.map(lambda *v: jnp.stack(v), *params)
    sols = jax.vmap(lambda q: fn(q, model="kepler"))(batch)
    for k, q in enumerate(params):
        single = fn(q, model="kepler")
        np.testing.assert_allclose(sols.controls[k], single.controls, rtol=1e-10, atol=1e-16)
        np.testing.assert_allclose(sols.terminal_error[k], single.terminal_error, rtol=1e-8,
                                   atol=1e-12)
        assert int(sols.status[k]) == int(single.status)
