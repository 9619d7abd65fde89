"""The fast paths of the solvers against plain code: the batch-last MPSP update, the unrolled
Runge–Kutta step, the fixed-step G-MPSP, and the XLA:CPU flag set at import."""

import dataclasses

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference

import sff_jax as sj
from sff_jax._dynamics.rk import TABLEAUX, rk_step, rk_step_looped, stage_nodes
from sff_jax._runtime.xla_flags import SMALL_LOOP_OPTION, VECTOR_WIDTH_FLAG, configure_xla_flags
from sff_jax._static_programming import batch_last as _batch_last
from sff_jax._static_programming import hill_kernel as _hill_kernel
from sff_jax._static_programming.gmpsp import solve_gmpsp
from sff_jax._static_programming.iteration import IterationOptions, closed_form_update, iterate
from sff_jax._static_programming.mpsp import solve_mpsp


def _batch(n_scenarios, tf_s=300.0):
    base = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=tf_s)
    params = [base.replace(chief=sj.ChiefElements(10000.0 + 500.0 * k, 0.1 * k, 0.0, 0.0, 0.0,
                                                  30.0 * k)).params()
              for k in range(n_scenarios)]
    return params, jax.tree.map(lambda *v: jnp.stack(v), *params)


@pytest.mark.parametrize("scheme", ["euler", "rk4"])
def test_batch_last_kernel_equals_plain_vmap_with_padding(monkeypatch, scheme):
    # Chunks of 2 over 3 scenarios: two chunks, the second padded with a copy.
    monkeypatch.setattr(_batch_last, "CHUNK", 2)
    params, batch = _batch(3)
    fast = jax.vmap(lambda q: solve_mpsp(q, model="kepler", scheme=scheme))(batch)
    plain = jax.vmap(lambda q: solve_mpsp(q, model="kepler", scheme=scheme,
                                          batch_last=False))(batch)
    assert np.all(np.asarray(fast.status) == sj.Status.CONVERGED)
    np.testing.assert_array_equal(fast.iterations, plain.iterations)
    scale = float(jnp.max(jnp.abs(plain.controls)))
    np.testing.assert_allclose(fast.controls, plain.controls, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(fast.effort, plain.effort, rtol=1e-12)
    # Same iterates, NaN past each scenario's last one. A residual Y − Y* of states ~10² km
    # carries ~1e-14 km of rounding, so the residual entries are compared to 1e-12 km (and
    # 1e-15 km/s, 1e-10 %): far below the stopping tolerances, at the scale of the states.
    atol = {"rho_error_pct": 1e-10, "effort": 0.0}
    for key, values in plain.history.items():
        tol = atol.get(key, 1e-12 if key.endswith("_km") else 1e-15)  # km, km/s
        np.testing.assert_array_equal(np.isnan(fast.history[key]), np.isnan(values))
        np.testing.assert_allclose(fast.history[key], values, rtol=1e-9, atol=tol)


def test_iterate_with_a_trailing_batch_axis_stops_each_scenario_on_its_own():
    # A toy terminal map whose nonlinearity c sets how many updates a scenario needs (c = 0:
    # linear, done after two updates; larger c: more), and one scenario whose update is
    # refused (r_k = NaN: A_λ is not finite, status FAILED at once).
    def terminal(U, c):
        s = jnp.sum(U[:, 0])
        return jnp.stack([s + c * s**3, jnp.sum(U[:, 1]) * (1.0 + c * s)])

    def update(U, dY, c, r_k):
        B = jax.jacfwd(terminal)(U, c).transpose(1, 0, 2)  # (N, p, m)
        return closed_form_update(B, U, dY, r_k)

    options = IterationOptions(max_iter=12)
    target, dt = jnp.array([1.0, 0.5]), jnp.asarray(0.1)
    c = jnp.array([0.0, 0.3, 2.0, 0.3])
    r_k = jnp.array([1.0, 1.0, 1.0, jnp.nan])
    U0 = jnp.zeros((4, 2))

    def one(c, r_k):
        return iterate(U0, lambda U: ((), terminal(U, c)),
                       lambda U, _, dY: update(U, dY, c, r_k), target, dt, options)

    plain = jax.vmap(one)(c, r_k)
    last = iterate(jnp.broadcast_to(U0[..., None], (4, 2, 4)),
                   lambda U: ((), jax.vmap(terminal, in_axes=(-1, 0), out_axes=-1)(U, c)),
                   lambda U, _, dY: jax.vmap(update, in_axes=(-1, -1, 0, 0),
                                             out_axes=(-1, 0, 0))(U, dY, c, r_k),
                   target[:, None], dt, options)
    assert len(set(np.asarray(plain.iterations[:3]).tolist())) == 3  # three different counts
    np.testing.assert_array_equal(plain.status, [sj.Status.CONVERGED] * 3 + [sj.Status.FAILED])
    np.testing.assert_array_equal(last.status, plain.status)
    np.testing.assert_array_equal(last.iterations, plain.iterations)
    np.testing.assert_allclose(jnp.moveaxis(last.controls, -1, 0), plain.controls,
                               rtol=1e-13, atol=1e-15)
    for key, values in plain.history.items():
        np.testing.assert_allclose(last.history[key].T, values, rtol=1e-13, atol=1e-15)


def test_matmul_last_is_a_batched_matrix_product():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 6, 5)), rng.normal(size=(6, 3, 5))
    expected = np.einsum("pnb,nmb->pmb", a, b)
    np.testing.assert_allclose(_batch_last.matmul_last(jnp.asarray(a), jnp.asarray(b)),
                               expected, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("model", ["hcw", "kepler", "j2", "truth"])
def test_step_jacobians_match_central_differences_of_the_step(model):
    """`DiscreteMap.jacobians` (the MPSP reference's ∂F_k/∂X_k, ∂F_k/∂U_k of all steps at
    once) at the first, a middle and the last step, against central differences of `step`
    itself (no automatic differentiation in the reference)."""
    params = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=40.0).params()
    fmap = sj.DiscreteMap(sj.get_model(model), "rk4")
    dyn, dt = params.dynamics, params.dt
    x0 = fmap.model.initial_state(sj.initial_state(params), dyn)
    U = 1e-6 * jnp.cos(jnp.arange(3 * params.n_steps, dtype=jnp.float64)).reshape(-1, 3)
    chiefs = fmap.chiefs(params.n_steps, dyn, dt)
    states = fmap.rollout(x0, U, dyn, dt, chiefs)
    A, Bu = fmap.jacobians(chiefs, states, U, dyn, dt)
    step = jax.jit(fmap.step)
    for k in (0, params.n_steps // 2, params.n_steps - 1):
        chief = jax.tree.map(lambda leaf, k=k: leaf[k], chiefs)
        x, u = np.asarray(states[k]), np.asarray(U[k])
        # steps: 1e-6 of the state's size; 1e-5 km/s² for the controls (F is near-affine in
        # U, and a smaller step loses the O(Δt²h) change of X to rounding)
        fd_x = reference.central_jacobian(lambda x_, c=chief, u=u: step(c, x_, u, dyn, dt), x,
                                          1e-6 * np.abs(x).max())
        fd_u = reference.central_jacobian(lambda u_, c=chief, x=x: step(c, x, u_, dyn, dt), u,
                                          1e-5)
        for ours, fd in ((A[k], fd_x), (Bu[k], fd_u)):
            np.testing.assert_allclose(ours, fd, rtol=0, atol=1e-9 * np.abs(fd).max())


def test_truth_stage_loop_jacobians_equal_the_unrolled_steps():
    """The inertial truth's step Jacobians go through the RK4 stages as a loop (one copy of the
    field's derivative in the program, `STAGE_LOOP_MODELS`): the same as `jax.jacfwd` of the
    unrolled `step`, and the looped step itself is the step."""
    from sff_jax._dynamics.discrete import STAGE_LOOP_MODELS

    params = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=400.0).params()
    fmap = sj.DiscreteMap(sj.get_model("truth"), "rk4")
    assert type(fmap.model) in STAGE_LOOP_MODELS
    dyn, dt = params.dynamics, params.dt
    x0 = fmap.model.initial_state(sj.initial_state(params), dyn)
    U = 1e-6 * jnp.sin(jnp.arange(3 * params.n_steps, dtype=jnp.float64)).reshape(-1, 3)
    chiefs = fmap.chiefs(params.n_steps, dyn, dt)
    states = fmap.rollout(x0, U, dyn, dt, chiefs)
    unrolled = jax.vmap(jax.jacfwd(fmap.step, argnums=(1, 2)), in_axes=(0, 0, 0, None, None))
    for ours, ref in zip(fmap.jacobians(chiefs, states, U, dyn, dt),
                         unrolled(chiefs, states[:-1], U, dyn, dt), strict=True):
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-15 * np.abs(ref).max())
    looped = jax.vmap(fmap._looped_step, in_axes=(0, 0, 0, None, None))
    np.testing.assert_array_equal(looped(chiefs, states[:-1], U, dyn, dt), states[1:])


@pytest.mark.parametrize("method", list(TABLEAUX))
def test_unrolled_and_looped_rk_steps_equal_diffrax_step(method):
    # A time-dependent, nonlinear test field with a pytree state.
    def field(t, y):
        return {"x": jnp.stack([y["x"][1], -jnp.sin(y["x"][0]) + 0.1 * jnp.cos(t)]),
                "s": y["x"][0] ** 2}

    y0 = {"x": jnp.array([0.3, -0.2]), "s": jnp.array(0.0)}
    t0, h = 0.7, 0.05
    ours = rk_step(field, t0 + stage_nodes(method) * h, y0, h, method)
    looped = rk_step_looped(field, t0 + stage_nodes(method) * h, y0, h, method)
    solver = {"dopri8": diffrax.Dopri8(), "dopri5": diffrax.Dopri5(),
              "tsit5": diffrax.Tsit5(), "bosh3": diffrax.Bosh3()}[method]
    term = diffrax.ODETerm(lambda t, y, args: field(t, y))
    state = solver.init(term, t0, t0 + h, y0, None)
    ref = solver.step(term, t0, t0 + h, y0, None, state, False)[0]
    for key in y0:
        np.testing.assert_allclose(ours[key], ref[key], rtol=1e-14, atol=1e-16)
        np.testing.assert_allclose(looped[key], ours[key], rtol=1e-15, atol=1e-17)


def test_fixed_step_gmpsp_equals_adaptive_gmpsp():
    p = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=400.0).params()
    fixed = solve_gmpsp(p, model="kepler")
    adaptive = solve_gmpsp(p, model="kepler", forward="adaptive", adjoint="adaptive")
    assert int(fixed.status) == int(adaptive.status) == sj.Status.CONVERGED
    assert float(fixed.effort) == pytest.approx(float(adaptive.effort), rel=1e-10)
    assert float(jnp.linalg.norm(fixed.terminal_error[0::2])) <= 1e-9
    with pytest.raises(ValueError, match="unknown adjoint integration"):
        solve_gmpsp(p, model="kepler", adjoint="euler")


def test_unverified_solve_says_so_with_nan_truth_errors():
    p = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=300.0).params()
    sol = solve_mpsp(p, model="kepler", verify=False)
    assert int(sol.status) == sj.Status.CONVERGED
    assert np.all(np.isnan(np.asarray(sol.terminal_error)))
    assert float(jnp.linalg.norm(sol.predicted_terminal_error[0::2])) <= 1e-9


def test_xla_flags_are_added_once_and_never_over_a_users_setting():
    env = {}
    assert configure_xla_flags(env)
    assert SMALL_LOOP_OPTION in env["XLA_FLAGS"] and VECTOR_WIDTH_FLAG in env["XLA_FLAGS"]
    assert not configure_xla_flags(env)  # already there
    user = "--xla_backend_extra_options=foo=1 --xla_cpu_prefer_vector_width=256"
    mine = {"XLA_FLAGS": user}
    assert not configure_xla_flags(mine) and mine["XLA_FLAGS"] == user
    width_only = {"XLA_FLAGS": "--xla_cpu_prefer_vector_width=128"}
    assert configure_xla_flags(width_only)
    assert width_only["XLA_FLAGS"].split() == ["--xla_cpu_prefer_vector_width=128",
                                               f"--xla_backend_extra_options={SMALL_LOOP_OPTION}"]
    keep = {"SFF_JAX_KEEP_XLA_FLAGS": "1", "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert not configure_xla_flags(keep)
    assert keep["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2"


@pytest.mark.parametrize("name", ["hcw", "kepler"])
def test_component_acceleration_is_the_fields_acceleration_rows_over_a_trailing_batch(name):
    model = sj.MODELS[name]
    params, batch = _batch(3)
    dyn_last = jax.tree.map(lambda a: jnp.moveaxis(a, 0, -1), batch.dynamics)
    rng = np.random.default_rng(1)
    X = jnp.asarray(rng.normal(size=(3, 6)) * np.array([20.0, 0.02, 30.0, 0.03, 10.0, 0.01]))
    ts = jnp.array([0.0, 250.0, 900.0])
    chiefs = [model.chief(t, p.dynamics) for t, p in zip(ts, params, strict=True)]
    rows = np.stack([model.field(c, X[k], jnp.zeros(3), p.dynamics)[1::2]
                     for k, (c, p) in enumerate(zip(chiefs, params, strict=True))])
    chief_last = None if chiefs[0] is None else jax.tree.map(lambda *v: jnp.stack(v), *chiefs)
    comps = model.acceleration(chief_last, tuple(X.T), dyn_last)  # (G,) each, batch last
    np.testing.assert_allclose(np.stack(comps, axis=-1), rows, rtol=1e-14, atol=1e-20)
    # Its Jacobian (six forward-mode products, batch last) against jacfwd of the field.
    J = _hill_kernel.acceleration_jacobian(model, chief_last, tuple(X.T), dyn_last)
    for k, (c, p) in enumerate(zip(chiefs, params, strict=True)):
        ref = jax.jacfwd(lambda x, c=c, p=p: model.field(c, x, jnp.zeros(3), p.dynamics))(X[k])
        ours = np.array([[np.broadcast_to(J[a][j], (3,))[k] for j in range(6)]
                         for a in range(3)])
        np.testing.assert_allclose(ours, ref[1::2], rtol=1e-13, atol=1e-22)
        np.testing.assert_array_equal(ref[0::2], np.eye(6)[1::2])  # the kinematic rows


def test_hill_kernel_equals_plain_vmap_on_hcw(monkeypatch):
    monkeypatch.setattr(_batch_last, "CHUNK", 2)
    _, batch = _batch(3)
    fast = jax.vmap(lambda q: solve_mpsp(q, model="hcw", scheme="euler"))(batch)
    plain = jax.vmap(lambda q: solve_mpsp(q, model="hcw", scheme="euler",
                                          batch_last=False))(batch)
    assert np.all(np.asarray(fast.status) == sj.Status.CONVERGED)
    np.testing.assert_array_equal(fast.iterations, plain.iterations)
    scale = float(jnp.max(jnp.abs(plain.controls)))
    np.testing.assert_allclose(fast.controls, plain.controls, rtol=0, atol=1e-12 * scale)


def test_batch_last_gmpsp_equals_plain_vmap_with_padding(monkeypatch):
    monkeypatch.setattr(_batch_last, "CHUNK", 2)
    _, batch = _batch(3)
    fast = jax.vmap(lambda q: solve_gmpsp(q, model="kepler"))(batch)
    plain = jax.vmap(lambda q: solve_gmpsp(q, model="kepler", batch_last=False))(batch)
    assert np.all(np.asarray(fast.status) == sj.Status.CONVERGED)
    np.testing.assert_array_equal(fast.iterations, plain.iterations)
    scale = float(jnp.max(jnp.abs(plain.controls)))
    np.testing.assert_allclose(fast.controls, plain.controls, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(fast.effort, plain.effort, rtol=1e-12)


# The batch-last paths nothing above covers, each against the one-scenario reference (plain
# vmap of the one-scenario code, `batch_last=False`) through the public entry point: MPSP's
# batch-last iteration on the 12-state truth model (the default sweep path) and on the J2
# model (the dense kernel: J2 is not a second-order Hill model), and G-MPSP's generic chunk
# update on j2 and truth. The kepler/hcw cases are the tests above.
@pytest.mark.parametrize(("solver", "model"), [
    (sj.MPSP(scheme="rk4"), "truth"), (sj.MPSP(scheme="euler"), "truth"),
    (sj.MPSP(scheme="rk4"), "j2"), (sj.GMPSP(), "j2"), (sj.GMPSP(), "truth")],
    ids=["mpsp-rk4-truth", "mpsp-euler-truth", "mpsp-rk4-j2", "gmpsp-j2", "gmpsp-truth"])
def test_batch_last_paths_equal_the_reference(solver, model):
    _, batch = _batch(2, tf_s=120.0)
    plain_solver = dataclasses.replace(solver, batch_last=False)
    fast = jax.vmap(lambda q: sj.solve(q, solver, model=model, verify=False))(batch)
    plain = jax.vmap(lambda q: sj.solve(q, plain_solver, model=model, verify=False))(batch)
    assert np.all(np.asarray(fast.status) == sj.Status.CONVERGED)
    np.testing.assert_array_equal(fast.iterations, plain.iterations)
    scale = float(jnp.max(jnp.abs(plain.controls)))
    np.testing.assert_allclose(fast.controls, plain.controls, rtol=0, atol=1e-11 * scale)
