"""Bad inputs to the Python API are refused with a message a user can act on, before any
compute where they can be: `params_with`'s keys, shapes and values, solver options, `solve`'s
arguments; `throw=True` raises the error its docstring names; a `Solution` prints its status by
its label. (The command line's refusals: tests/test_bad_inputs.py.)"""

import re

import equinox as eqx
import jax
import jax.numpy as jnp
import pytest

import sff_jax as sj
from sff_jax._scenario.scenario import ScenarioError

SMALL = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=100.0, dt_s=2.0)
"""thesis-mpsp-ecc with t_f = 100 s, Δt = 2 s (N = 50)."""


# -- params_with -------------------------------------------------------------------------------

@pytest.mark.parametrize("x, shape", [(jnp.array([0.1, 0.2]), "(2,)"), (jnp.asarray(0.1), "()"),
                                      (jnp.ones((1, 1)), "(1, 1)")])
def test_params_with_refuses_an_input_of_the_wrong_shape(x, shape):
    """One key takes a (1,) array: a 2-vector is not silently cut to its first entry."""
    build = sj.params_with(SMALL, ("chief.e",))
    with pytest.raises(ValueError, match=re.escape(f"x has shape {shape}: need (1,), one value "
                                                   "per key of ('chief.e',)")):
        build(x)
    assert float(build(jnp.array([0.2])).dynamics.e) == 0.2


def test_params_with_checks_its_keys_and_speaks_python():
    with pytest.raises(TypeError, match=r"keys = 'chief.e' is one string: pass a tuple of "
                                        r"scenario keys, e.g. \('chief.e',\)"):
        sj.params_with(SMALL, "chief.e")
    with pytest.raises(ValueError, match="keys repeat chief.e: give each scenario key once"):
        sj.params_with(SMALL, ("chief.e", "chief.e"))
    with pytest.raises(ValueError, match="at least one scenario key"):
        sj.params_with(SMALL, ())
    with pytest.raises(TypeError, match="scenario key 3: must be a string"):
        sj.params_with(SMALL, (3,))
    with pytest.raises(ScenarioError, match="'chief.q': not a scenario key") as err:
        sj.params_with(SMALL, ("chief.q",))
    assert "--wrt" not in str(err.value) and "chief.e" in str(err.value)
    assert "--wrt" not in sj.params_with.__doc__


@pytest.mark.parametrize("keys, values, match", [
    (("chief.e",), [-0.2], "chief.e = -0.2: eccentricity must satisfy 0 <= e < 1"),
    (("chief.e", "chief.a_km"), [0.1, -5.0], "chief.a_km = -5.0: semi-major axis must be > 0"),
    (("deputy.final.rho_km",), [-1.0], "deputy.final.rho_km = -1.0: rho must be >= 0"),
    (("transfer.tf_s",), [-100.0], "transfer.tf_s = -100.0: transfer time must be > 0"),
    (("weights.r",), [float("nan")], "weights.r = nan: must be a finite number"),
    (("chief.e",), [0.5], "perigee a\\(1-e\\) = 5000.000 km is below the Earth's surface"),
])
def test_params_with_refuses_concrete_values_that_break_a_scenario_rule(keys, values, match):
    with pytest.raises(ScenarioError, match=match):
        sj.params_with(SMALL, keys)(jnp.asarray(values))


def test_traced_values_out_of_range_end_failed_and_solutions_print_their_status():
    """Under a trace the values cannot be checked: the solve says `failed` instead of
    `converged`, here in one vmapped LQR solve (e = 0.1 fine, e = -0.2 out of range); and
    `repr` shows the statuses by label."""
    build = sj.params_with(SMALL, ("chief.e",))
    batch = jax.vmap(lambda e: sj.solve(build(e[None]), sj.LQR(), model="hcw"))(
        jnp.array([0.1, -0.2]))
    assert [sj.Status(int(c)) for c in batch.status] == [sj.Status.CONVERGED,
                                                          sj.Status.FAILED]
    assert "status=[converged, failed]," in repr(batch)
    one = sj.solve(SMALL, sj.LQR(), model="hcw")
    assert "\n  status=converged,\n" in repr(one) and "i32" not in repr(one).split("\n")[2]


# -- solver options and solve's arguments --------------------------------------------------------

@pytest.mark.parametrize("make, match", [
    (lambda: sj.MPSP(pos_tol_km=-1.0), r"pos_tol_km = -1.0: must be > 0"),
    (lambda: sj.MPSP(vel_tol_km_s=0.0), r"vel_tol_km_s = 0.0: must be > 0"),
    (lambda: sj.GMPSP(du_tol=float("nan")), r"du_tol = nan: must be > 0"),
    (lambda: sj.GMPSP(rho_tol_pct=-1e-6), r"rho_tol_pct = -1e-06"),
    (lambda: sj.GMPSP(rtol=-1.0), r"rtol = -1.0: must be finite and > 0"),
    (lambda: sj.GMPSP(atol=0.0), r"atol = 0.0: must be finite and > 0"),
    (lambda: sj.GMPSP(atol=float("inf")), r"atol = inf: must be finite and > 0"),
    (lambda: sj.MPSP(max_iter=True), r"max_iter = True: need an integer"),
    (lambda: sj.FiniteSDRE(terminal_tol_km=-1.0), r"terminal_tol_km = -1.0"),
])
def test_solver_options_out_of_range_are_refused_at_construction(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_option_types_are_refused_at_construction():
    with pytest.raises(TypeError, match="batch_last = 'yes': must be True or False"):
        sj.MPSP(batch_last="yes")
    with pytest.raises(TypeError, match="pos_tol_km = '1e-9': must be a number > 0"):
        sj.MPSP(pos_tol_km="1e-9")
    assert sj.MPSP(rho_tol_pct=float("inf")).rho_tol_pct == float("inf")  # drops the rule


@pytest.mark.parametrize("name", ["verify", "throw"])
def test_verify_and_throw_take_bools_only(name):
    """`verify="no"` was taken as true (a non-empty string): refused before any solve."""
    with pytest.raises(TypeError, match=f"{name} = 'no': must be True or False"):
        sj.solve(SMALL, sj.LQR(), model="hcw", **{name: "no"})


def test_solve_refuses_a_name_or_a_dict_saying_what_to_pass():
    with pytest.raises(TypeError, match=r"params = 'thesis-mpsp-ecc' is a name: pass the "
                                        r"scenario, sff_jax.get_scenario\('thesis-mpsp-ecc'\)"):
        sj.solve("thesis-mpsp-ecc", sj.MPSP())
    with pytest.raises(TypeError, match=r"params is a dict: build the scenario from it with "
                                        r"sff_jax.scenario_from_mapping\(doc\)"):
        sj.solve({"chief": {"a_km": 1e4}}, sj.MPSP())
    with pytest.raises(TypeError, match="not int"):
        sj.solve(3, sj.LQR())


# -- throw=True ---------------------------------------------------------------------------------

_NOT_CONVERGED = ("the mpsp solve did not converge: stopped at the iteration limit before "
                  "meeting the tolerance: increase max_iter, or check that the problem is "
                  "feasible (status max_iterations)")


def test_throw_raises_the_error_its_docstring_names_with_the_status():
    """One MPSP update cannot converge: eagerly and under `equinox.filter_jit` the error is an
    `EquinoxRuntimeError` saying which status and what it means; under `jax.jit` JAX reports
    the same message in a `JaxRuntimeError`, as the docstring says."""
    p = SMALL.params()

    def solve(q):
        return sj.solve(q, sj.MPSP(max_iter=1), model="hcw", throw=True, verify=False).effort

    with pytest.raises(eqx.EquinoxRuntimeError) as eager:
        solve(p)
    assert str(eager.value) == _NOT_CONVERGED
    with pytest.raises(eqx.EquinoxRuntimeError, match=r"status max_iterations\)"):
        eqx.filter_jit(solve)(p)
    with pytest.raises(jax.errors.JaxRuntimeError, match=r"status max_iterations\)"):
        jax.jit(solve)(p)
    doc = " ".join(sj.solve.__doc__.split())
    assert "under `equinox.filter_jit` the error is an `equinox.EquinoxRuntimeError`" in doc
    assert "under `jax.jit` JAX reports it as a `jax.errors.JaxRuntimeError`" in doc
    # converged: returned unchanged
    assert float(sj.solve(p, sj.MPSP(), model="hcw", throw=True, verify=False).effort) > 0
