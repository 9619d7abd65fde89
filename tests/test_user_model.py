"""A model written outside the package (examples/differential_drag.py) through the public API:
MPSP and G-MPSP converge on it, an independent SciPy integration of the same physics flies
their controls to the target, and ∂effort/∂(deputy ballistic coefficient) from the implicit
adjoint matches central differences; vmap over the model's parameter equals single solves."""

import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import sff_jax as sj

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "examples"))
from differential_drag import EARTH_RATE_RAD_S, DifferentialDrag, leo_scenario  # noqa: E402

TF_S = 300.0
BETA_CHIEF, BETA_DEPUTY = 0.01, 0.03  # m²/kg


def _model(beta_deputy=BETA_DEPUTY):
    return DifferentialDrag(beta_chief=jnp.asarray(BETA_CHIEF),
                            beta_deputy=jnp.asarray(beta_deputy))


def _scipy_hill_position(scenario: sj.Scenario, controls: np.ndarray) -> np.ndarray:
    """The deputy's Hill-frame position at t_f (km) under the zero-order-hold `controls`,
    integrated with SciPy's DOP853 from the chief's elements: absolute ECI states of both
    satellites, two-body gravity, exponential co-rotating atmosphere, thrust rotated from the
    chief's instantaneous Hill frame. NumPy throughout: no sff_jax code on this path but the
    scenario's initial Hill state. (The scenario has J2 off, so two-body gravity is the
    model's gravity.)"""
    assert not scenario.j2
    p = scenario.params()
    mu, r_e = float(p.dynamics.mu), float(p.dynamics.r_e)
    model = _model()
    rho0, h0, big_h = model.rho0_kg_m3, model.h0_km, model.scale_height_km

    def hill_rows(r, v):
        x = r / np.linalg.norm(r)
        z = np.cross(r, v)
        z /= np.linalg.norm(z)
        return np.stack([x, np.cross(z, x), z])

    def drag(r, v, beta):
        rho = rho0 * np.exp(-(np.linalg.norm(r) - r_e - h0) / big_h)
        v_rel = v - np.cross([0.0, 0.0, EARTH_RATE_RAD_S], r)
        return -0.5 * rho * 1e9 * beta * 1e-6 * np.linalg.norm(v_rel) * v_rel

    def rhs(t, y, u):
        r_c, v_c, r_d, v_d = y[0:3], y[3:6], y[6:9], y[9:12]
        a_c = -mu * r_c / np.linalg.norm(r_c) ** 3 + drag(r_c, v_c, BETA_CHIEF)
        a_d = (-mu * r_d / np.linalg.norm(r_d) ** 3 + drag(r_d, v_d, BETA_DEPUTY)
               + hill_rows(r_c, v_c).T @ u)
        return np.concatenate([v_c, a_c, v_d, a_d])

    # Initial states: the chief from its elements (perifocal frame rotated by Ω, i, ω), the
    # deputy from its Hill state (thesis order, the scenario's definition of the problem).
    c = scenario.chief
    x0_hill = np.asarray(sj.initial_state(p))
    nu, slr = np.radians(c.nu0_deg), c.a_km * (1 - c.e**2)
    r_pf = slr / (1 + c.e * np.cos(nu)) * np.array([np.cos(nu), np.sin(nu), 0.0])
    v_pf = np.sqrt(mu / slr) * np.array([-np.sin(nu), c.e + np.cos(nu), 0.0])

    def rot_z(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    def rot_x(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    q = (rot_z(np.radians(c.raan_deg)) @ rot_x(np.radians(c.i_deg))
         @ rot_z(np.radians(c.argp_deg)))
    r_c, v_c = q @ r_pf, q @ v_pf
    rot = hill_rows(r_c, v_c)
    h = np.cross(r_c, v_c)
    omega = np.array([0.0, 0.0, np.linalg.norm(h) / np.linalg.norm(r_c) ** 2])
    rho, rho_dot = x0_hill[0::2], x0_hill[1::2]
    r_d = r_c + rot.T @ rho
    v_d = v_c + rot.T @ (rho_dot + np.cross(omega, rho))
    y = np.concatenate([r_c, v_c, r_d, v_d])
    dt = scenario.dt_s
    for k, u in enumerate(np.asarray(controls)):
        y = solve_ivp(rhs, (k * dt, (k + 1) * dt), y, method="DOP853", rtol=1e-13,
                      atol=1e-15, args=(u,)).y[:, -1]
    r_c, v_c, r_d = y[0:3], y[3:6], y[6:9]
    return hill_rows(r_c, v_c) @ (r_d - r_c)


@pytest.fixture(scope="module")
def scenario():
    return leo_scenario(tf_s=TF_S)


@pytest.mark.slow
@pytest.mark.parametrize("solver", [sj.MPSP(), sj.GMPSP()], ids=["mpsp-rk4", "gmpsp"])
def test_user_model_solves_reach_the_target_on_an_independent_integration(scenario, solver):
    sol = sj.solve(scenario, solver, model=_model())
    assert int(sol.status) == sj.Status.CONVERGED
    # the solve re-simulates on the user model itself (its own best physics)
    assert float(jnp.max(jnp.abs(sol.terminal_error[0::2]))) <= 1e-9
    # drag moves the optimum: the no-drag solve of the same transfer differs
    no_drag = sj.solve(scenario, solver, model="truth")
    assert abs(float(sol.effort / no_drag.effort) - 1.0) > 1e-6
    final = _scipy_hill_position(scenario, np.asarray(sol.controls))
    target = np.asarray(sol.target)[0::2]
    assert np.max(np.abs(final - target)) <= 1e-9, final - target


@pytest.mark.slow
def test_gradient_with_respect_to_the_ballistic_coefficient(scenario):
    """∂effort/∂β_deputy of the MPSP optimum by the implicit adjoint, against central
    differences of the solve itself (on the Euler map: the same adjoint code as RK4's, at a
    quarter of its compile time)."""
    params = scenario.params()

    def effort(beta):
        return sj.solve(params, sj.MPSP(scheme="euler"), model=_model(beta[0]),
                        verify=False).effort

    grad = jax.jit(jax.grad(effort))(jnp.array([BETA_DEPUTY]))
    check = sj.check_gradient(jax.jit(effort), jnp.array([BETA_DEPUTY]), grad)
    assert float(grad[0]) != 0.0
    assert check.max_relative_error <= 1e-6, check


def test_vmap_over_a_model_parameter_equals_single_solves(scenario):
    short = scenario.replace(tf_s=120.0)
    params = short.params()
    betas = jnp.array([0.02, 0.05])
    batched = jax.vmap(lambda b: sj.solve(params, sj.MPSP(scheme="euler"), model=_model(b),
                                          verify=False))(betas)
    for k, b in enumerate(betas):
        single = sj.solve(params, sj.MPSP(scheme="euler"), model=_model(b), verify=False)
        np.testing.assert_allclose(batched.controls[k], single.controls, rtol=1e-10,
                                   atol=1e-18)
        assert int(batched.status[k]) == int(single.status) == sj.Status.CONVERGED


# --- a model that does not fit the interface is refused, naming what to fix -------------------

class _ThreeRowField(sj.Model):
    """A field returning 3 rows for a 6-component state."""

    def field(self, chief, x, U, params):
        return x[:3] + U


class _NothingImplemented(sj.Model):
    pass


@pytest.mark.parametrize("solver", [sj.MPSP(), sj.LQR()], ids=["mpsp", "lqr"])
def test_a_field_of_the_wrong_shape_is_refused_naming_the_field_and_shapes(solver):
    """Checked by shapes alone before any solve (`jax.eval_shape`), not an XLA broadcasting
    error from inside the integrator."""
    small = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=100.0, dt_s=2.0)
    with pytest.raises(ValueError, match=r"model _ThreeRowField: field\(chief, x, U, params\) "
                                         r"returned shape \(3,\), need \(6,\)"):
        sj.solve(small, solver, model=_ThreeRowField())
    p = small.params()
    with pytest.raises(ValueError, match=r"field\(chief, x, U, params\) returned shape \(3,\)"):
        sj.simulate(_ThreeRowField(), p.dynamics, sj.initial_state(p), jnp.zeros((50, 3)),
                    p.dt)


def test_a_bare_model_subclass_is_told_which_method_to_implement():
    small = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=100.0, dt_s=2.0)
    with pytest.raises(NotImplementedError, match=r"model _NothingImplemented does not "
                                                  r"implement field\(self, chief, x, U, "
                                                  r"params\).*docs/user-models.md"):
        sj.solve(small, sj.MPSP(), model=_NothingImplemented())
    p = small.params()
    with pytest.raises(NotImplementedError, match=r"implements no vector field: define "
                                                  r"field\(self, chief, x, U, params\)"):
        _NothingImplemented().vector_field(0.0, jnp.zeros(6), jnp.zeros(3), p.dynamics)
