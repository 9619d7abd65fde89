"""Plant simulation: exact linear-system solutions, jit/vmap/grad, and no recompilation."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from scipy.linalg import expm

import sff_jax as sj

SCENARIO = sj.get_scenario("thesis-mpsp-ecc")


def _hcw_matrices(w):
    A = np.zeros((6, 6))
    A[0, 1] = A[2, 3] = A[4, 5] = 1.0
    A[1, 0], A[1, 3], A[3, 1], A[5, 4] = 3 * w**2, 2 * w, -2 * w, -(w**2)
    B = np.zeros((6, 3))
    B[1, 0] = B[3, 1] = B[5, 2] = 1.0
    return A, B


def test_zoh_simulation_equals_exact_discretisation_of_hcw():
    params = SCENARIO.replace(chief=sj.ChiefElements(10000.0, 0.0)).params()
    w = float(params.dynamics.mean_motion)
    A, B = _hcw_matrices(w)
    dt, n = 7.0, 40
    rng = np.random.default_rng(0)
    controls = 1e-6 * rng.standard_normal((n, 3))
    x0 = np.array([1.0, 1e-4, -2.0, 3e-4, 0.5, -2e-4])
    # Exact ZOH: expm of [[A, B], [0, 0]]·dt gives Φ and Γ.
    M = np.zeros((9, 9))
    M[:6, :6], M[:6, 6:] = A * dt, B * dt
    E = expm(M)
    phi, gamma = E[:6, :6], E[:6, 6:]
    exact = [x0]
    for u in controls:
        exact.append(phi @ exact[-1] + gamma @ u)
    traj = sj.simulate(sj.MODELS["hcw"], params.dynamics, x0, controls, dt)
    np.testing.assert_allclose(traj.states, np.array(exact), rtol=0, atol=1e-11)
    np.testing.assert_allclose(traj.ts, dt * np.arange(n + 1))
    np.testing.assert_array_equal(traj.controls, controls)
    assert bool(traj.success)


def _linear_law(gain):
    return jax.tree_util.Partial(lambda g, t, x: -g @ x, jnp.asarray(gain))


def test_continuous_feedback_equals_closed_loop_matrix_exponential():
    params = SCENARIO.replace(chief=sj.ChiefElements(10000.0, 0.0)).params()
    A, B = _hcw_matrices(float(params.dynamics.mean_motion))
    K = 1e-3 * np.hstack([np.eye(3), np.zeros((3, 3))])[:, [0, 3, 1, 4, 2, 5]] + \
        1e-2 * np.hstack([np.zeros((3, 3)), np.eye(3)])[:, [0, 3, 1, 4, 2, 5]]
    x0 = np.array([1.0, 0.0, 2.0, 0.0, -1.0, 0.0])
    traj = sj.simulate_feedback(sj.MODELS["hcw"], params.dynamics, x0, _linear_law(K), 10.0, 50,
                                sampled=False)
    exact = np.stack([expm((A - B @ K) * t) @ x0 for t in np.asarray(traj.ts)])
    np.testing.assert_allclose(traj.states, exact, atol=1e-11)
    np.testing.assert_allclose(traj.controls, -(K @ exact[:-1].T).T, atol=1e-15)


def test_sampled_feedback_holds_the_law_over_each_step():
    params = SCENARIO.params()
    K = 1e-3 * np.ones((3, 6))
    x0 = sj.initial_state(params)
    law = _linear_law(K)
    closed = sj.simulate_feedback(sj.MODELS["kepler"], params.dynamics, x0, law, 1.0, 30)
    # Replaying the recorded controls open loop must give the same trajectory.
    replay = sj.simulate(sj.MODELS["kepler"], params.dynamics, x0, closed.controls, 1.0)
    np.testing.assert_allclose(replay.states, closed.states, atol=1e-14)
    np.testing.assert_allclose(closed.controls, -(K @ np.asarray(closed.states[:-1]).T).T,
                               atol=1e-18)


@pytest.mark.parametrize("name", list(sj.MODELS))
def test_vector_fields_jit_vmap_and_grad(name):
    model = sj.MODELS[name]
    scenario = sj.get_scenario("thesis-mpsp-j2")
    p = scenario.params().dynamics
    x = model.initial_state(jnp.array([0.3, 2e-4, 0.7, -4e-4, 0.35, 2e-4]), p)
    u = jnp.array([1e-6, -2e-6, 3e-7])
    f = model.vector_field
    np.testing.assert_allclose(jax.jit(f)(12.0, x, u, p), f(12.0, x, u, p), rtol=1e-13)
    es = jnp.array([0.0, 0.1, 0.3])
    batch = eqx.tree_at(lambda q: q.e, jax.tree.map(lambda v: jnp.stack([v] * 3), p), es)
    batched = jax.vmap(f, in_axes=(None, None, None, 0))(12.0, x, u, batch)
    for k, e in enumerate(es):
        np.testing.assert_allclose(batched[k], f(12.0, x, u, eqx.tree_at(lambda q: q.e, p, e)),
                                   rtol=1e-14, atol=1e-20)
    # Derivatives in both modes against finite differences (jax.test_util), w.r.t. the state,
    # the control and the chief elements.
    def of(x, u, a, e, i):
        return f(12.0, x, u, eqx.tree_at(lambda q: (q.a, q.e, q.i), p, (a, e, i)))

    check_grads(of, (x, u, p.a, jnp.asarray(0.15), p.i), order=1, modes=("fwd", "rev"),
                eps=1e-6, atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("name", list(sj.MODELS))
def test_simulation_gradient_matches_finite_differences(name):
    """d(final Hill state)/d(chief e) through a ZOH simulation, reverse mode vs central FD."""
    model = sj.MODELS[name]
    scenario = sj.get_scenario("thesis-mpsp-j2")
    p = scenario.params().dynamics
    x0 = jnp.array([0.3, 2e-4, 0.7, -4e-4, 0.35, 2e-4])
    controls = 1e-6 * jnp.ones((20, 3))

    def final_y(e):
        traj = sj.simulate(model, eqx.tree_at(lambda q: q.e, p, e), x0, controls, 2.0)
        return traj.states[-1, 2]

    grad = jax.grad(final_y)(jnp.asarray(0.15))
    # Fourth-order central difference: truncation O(h⁴) and round-off ~eps·|y|/h both < 1e-8.
    h = 1e-4
    fd = (final_y(0.15 - 2 * h) - 8 * final_y(0.15 - h) + 8 * final_y(0.15 + h)
          - final_y(0.15 + 2 * h)) / (12 * h)
    assert float(grad) == pytest.approx(float(fd), rel=1e-6)


def test_vmap_over_scenarios_equals_single_simulations():
    base = sj.get_scenario("thesis-mpsp-ecc")
    scenarios = [base.replace(chief=sj.ChiefElements(10000.0, e, nu0_deg=nu),
                              initial=sj.RelativeOrbit(rho, 45.0, 0, 0, 1.0, 0))
                 for e, rho, nu in [(0.0, 0.5, 10.0), (0.2, 3.0, 50.0), (0.3, 20.0, 200.0)]]
    params = [s.params() for s in scenarios]
    batch = jax.tree.map(lambda *v: jnp.stack(v), *params)
    controls = 1e-6 * jnp.ones((20, 3))
    for model in sj.MODELS.values():
        def run(p, m=model):
            return sj.simulate(m, p.dynamics, sj.initial_state(p), controls, p.dt).states

        batched = jax.vmap(run)(batch)
        for k, p in enumerate(params):
            np.testing.assert_allclose(batched[k], run(p), rtol=1e-13, atol=1e-14)


class _CountingKepler(sj.Kepler):
    """Model 2 that counts how often its vector field is traced (a trace means a compile)."""

    traces = [0]

    def vector_field(self, t, x, U, params):
        _CountingKepler.traces[0] += 1
        return super().vector_field(t, x, U, params)


def test_no_recompilation_when_only_numbers_change():
    model = _CountingKepler()
    controls = jnp.zeros((10, 3))
    first = sj.get_scenario("thesis-mpsp-ecc").params()
    sj.simulate(model, first.dynamics, sj.initial_state(first), controls, first.dt)
    after_first = model.traces[0]
    assert after_first > 0
    for name in ("thesis-mpsp-circ", "thesis-mpsp-j2", "thesis-gmpsp-j2", "thesis-lqr-ecc"):
        p = sj.get_scenario(name).params()  # other e, i, ρ, J2 on/off, μ: same shapes
        sj.simulate(model, p.dynamics, sj.initial_state(p), controls + 1e-7, p.dt * 2)
        sj.propagate(model, p.dynamics, sj.initial_state(p), jnp.array([100.0, 200.0]))
    after_propagate_compile = model.traces[0]
    sj.propagate(model, first.dynamics, sj.initial_state(first), jnp.array([5.0, 7.0]))
    sj.simulate(model, first.dynamics, sj.initial_state(first), controls * 3, 0.5)
    assert model.traces[0] == after_propagate_compile
    # Exactly one extra compile happened (propagate), none per scenario.
    sj.propagate(model, first.dynamics, sj.initial_state(first), jnp.array([1.0, 2.0, 3.0]))
    assert model.traces[0] > after_propagate_compile  # a new shape does compile


def test_failure_is_reported_not_hidden():
    p = SCENARIO.params()
    traj = sj.simulate(sj.MODELS["kepler"], p.dynamics, sj.initial_state(p), jnp.zeros((3, 3)),
                       2000.0, max_steps=2, throw=False)
    assert not bool(traj.success)
    with pytest.raises(Exception, match="max_steps"):
        sj.simulate(sj.MODELS["kepler"], p.dynamics, sj.initial_state(p), jnp.zeros((3, 3)),
                    2000.0, max_steps=2)


def test_forward_mode_through_the_simulator_equals_reverse_mode():
    import diffrax

    p = sj.get_scenario("thesis-mpsp-ecc").params()
    x0 = sj.initial_state(p)

    def final_state(controls, adjoint=None):
        return sj.simulate(sj.MODELS["truth"], p.dynamics, x0, controls, p.dt,
                           adjoint=adjoint).states[-1]

    controls = 1e-6 * jnp.ones((8, 3))
    fwd = jax.jacfwd(lambda c: final_state(c, diffrax.ForwardMode()))(controls)
    rev = jax.jacrev(final_state)(controls)
    np.testing.assert_allclose(fwd, rev, rtol=1e-10, atol=1e-16)
    # Position sensitivity to the first control ≈ (t_f − t_0 − Δt/2)·Δt in the same axis.
    assert float(fwd[0, 0, 0]) == pytest.approx(7.5, rel=1e-3)
