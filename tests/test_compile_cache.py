"""The persistent compilation cache: solver programs hold no host callback (JAX will not store a
program that has one), the CLI's directory rules, and a second CLI process that reuses the
first one's compiled program and prints the same solution."""

import json
import os
import re
import subprocess
import sys

import jax
import numpy as np
import pytest

import sff_jax as sj
from sff_jax._runtime.compile_cache import compilation_cache_dir
from sff_jax._solve.timed import METHODS, default_model, method_solver

SCENARIO = sj.get_scenario("thesis-mpsp-ecc").replace(dt_s=20.0)  # N = 100: tracing only


def _callbacks(fn, *args) -> list[str]:
    return sorted(set(re.findall(r"\b(\w*callback\w*)\[", str(jax.make_jaxpr(fn)(*args)))))


JITTED = [name for name, spec in METHODS.items() if spec.jitted]


@pytest.mark.parametrize("method", JITTED)
def test_solver_programs_have_no_host_callback(method):
    model = default_model(method, SCENARIO)
    variants = [{"scheme": "euler", "model": "kepler"}, {"scheme": "rk4", "model": model}] \
        if method == "mpsp" else [{"model": model}]
    for options in variants:
        solver, model, _ = method_solver(method, **options)
        found = _callbacks(lambda p, s=solver, m=model: sj.solve(p, s, model=m),
                           SCENARIO.params())
        assert found == [], f"{method} {options}: {found}"


def test_solver_programs_are_stored_and_found(tmp_path):
    # The CLI's solve is kept whole in the cache directory's program store (its programs are
    # compiled with JAX's own cache bypassed), and an identical solve in a fresh process loads
    # it: nothing new is written and the solution is the same.
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["SFF_JAX_CACHE_DIR"] = str(tmp_path / "xla")
    command = [sys.executable, "-m", "sff_jax", "solve", "--method", "mpsp", "--scheme",
               "euler", "--max-iter", "3", "--scenario", "thesis-mpsp-ecc", "--json"]
    first = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    # exit status 0 if it converged in 3 iterations, 3 (EXIT_NOT_CONVERGED) if not
    assert first.returncode == (0 if json.loads(first.stdout)["converged"] else 3), first.stderr

    def stored():
        return sorted(p.name for p in (tmp_path / "xla" / "programs").iterdir())

    written = stored()
    assert any(name.startswith("solve_mpsp_euler-") for name in written), written
    assert any(name.startswith("lqr_guess-") for name in written), written
    assert any(name.startswith("verify-") for name in written), written
    second = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert second.returncode == first.returncode, second.stderr
    assert stored() == written  # nothing new
    a, b = json.loads(first.stdout), json.loads(second.stdout)
    assert a["effort"] == b["effort"] and a["terminal_error"] == b["terminal_error"]


def test_cache_directory_rules(tmp_path):
    assert compilation_cache_dir({"JAX_COMPILATION_CACHE_DIR": "/x", "SFF_JAX_CACHE_DIR": "/y"}) \
        == "/x"
    assert compilation_cache_dir({"SFF_JAX_CACHE_DIR": "/y"}) == "/y"
    for off in ("off", "OFF", "0", "", "none"):
        assert compilation_cache_dir({"SFF_JAX_CACHE_DIR": off}) is None
    assert compilation_cache_dir({}).endswith(os.path.join(".cache", "sff_jax", "xla"))


_IMPORT_PROBE = """
import os, sys, sff_jax
before = "jax" in sys.modules
import jax
print(before, jax.config.jax_compilation_cache_dir)
"""


@pytest.mark.parametrize("setting", ["dir", "off"])
def test_import_turns_the_cache_on_without_importing_jax(tmp_path, setting):
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["SFF_JAX_CACHE_DIR"] = str(tmp_path / "xla") if setting == "dir" else "off"
    out = subprocess.run([sys.executable, "-c", _IMPORT_PROBE], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    jax_before, directory = out.stdout.split()
    assert jax_before == "False"
    assert directory == (str(tmp_path / "xla") if setting == "dir" else "None")


# A second process loads the eager solve's programs whole: it traces nothing, and it solves
# exactly as the first. MPSP and G-MPSP share one compiled truth re-simulation.
_STORE_PROBE = """
import json, sys
from jax._src import monitoring
import sff_jax as sj

def name(kw):
    return str(kw.get("fun_name")).removeprefix("jit(").removesuffix(")")

traced = []
monitoring.register_event_duration_secs_listener(
    lambda event, duration, **kw: traced.append(name(kw))
    if event == "/jax/core/compile/jaxpr_trace_duration" else None)
compiled = []
monitoring.register_event_duration_secs_listener(
    lambda event, duration, **kw: compiled.append(name(kw))
    if event == "/jax/core/compile/backend_compile_duration" else None)
scenario = sj.get_scenario("thesis-mpsp-ecc").replace(dt_s=20.0)
rows = []
for solver in (sj.MPSP(scheme="euler", max_iter=3), sj.GMPSP(max_iter=2)):
    s = sj.solve(scenario, solver, model="kepler")
    rows.append([int(s.status), float(s.effort), s.terminal_error.tolist(), s.method])
print(json.dumps({"rows": rows, "traced": traced, "compiled": compiled}))
"""


def test_eager_solve_programs_are_stored_whole(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["SFF_JAX_CACHE_DIR"] = str(tmp_path / "xla")
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"

    def run():
        out = subprocess.run([sys.executable, "-c", _STORE_PROBE], env=env,
                             capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout)

    first = run()
    assert first["compiled"].count("verify") == 1, first["compiled"]  # shared by both
    assert {"solve_mpsp_euler", "solve_gmpsp", "lqr_guess"} <= set(first["compiled"])
    stored = sorted(p.name.split("-")[0] for p in (tmp_path / "xla" / "programs").iterdir())
    # the LQR guess through each method's map (Euler for MPSP-Euler, RK4 for G-MPSP)
    assert stored == ["lqr_guess", "lqr_guess", "solve_gmpsp", "solve_mpsp_euler", "verify"]
    second = run()
    assert second["rows"] == first["rows"]
    assert not {"solve_mpsp_euler", "solve_gmpsp", "verify", "lqr_guess"} & set(
        second["traced"]), second["traced"]
    # A damaged file is dropped and the program compiled afresh and stored again, not taken
    # from JAX's own cache (bypassed for stored programs, and holding none of them: its
    # threshold is 0 here, so it would have): XLA:CPU cannot serialise a deserialised
    # executable, whose copy would fail with "Function ... not found". Later processes
    # load the new file and solve the same.
    assert not any(p.name.startswith(("jit_solve_", "jit_verify"))
                   for p in (tmp_path / "xla").iterdir())
    victim = next((tmp_path / "xla" / "programs").glob("solve_mpsp_euler-*"))
    victim.write_bytes(b"not a program")
    third = run()
    assert third["rows"] == first["rows"] and "solve_mpsp_euler" in third["compiled"]
    fourth = run()
    assert fourth["rows"] == first["rows"] and "solve_mpsp_euler" not in fourth["traced"]


def test_a_user_model_is_not_stored(tmp_path):
    from sff_jax._runtime.program_store import _storable_types

    class Mine(sj.Model):
        def field(self, chief, x, U, params):
            return x

    assert _storable_types((sj.MPSP(), sj.get_model("truth"), "lqr"))
    assert not _storable_types((sj.MPSP(), Mine(), "lqr"))
    assert not _storable_types((sj.MPSP(), lambda x: x))


def test_a_program_with_a_custom_call_is_not_stored():
    # LAPACK's targets are registered when a process lowers a program that uses them: a process
    # that only loaded such a program would call an unregistered target (a crash).
    import jax.numpy as jnp

    from sff_jax._runtime.program_store import _has_custom_calls

    a, b = jnp.eye(3), jnp.ones(3)
    assert _has_custom_calls(jax.jit(jnp.linalg.solve).lower(a, b))
    assert not _has_custom_calls(jax.jit(lambda a, b: a @ b).lower(a, b))


def test_an_eager_solve_is_the_traced_solve():
    # An eager MPSP/G-MPSP solve runs its LQR guess, its iteration and its re-simulation as
    # three programs (sff_jax._solve.programs); under jit they are one. Same answer to rounding.
    scenario = sj.get_scenario("thesis-mpsp-ecc").replace(dt_s=20.0)
    for solver in (sj.MPSP(), sj.GMPSP()):
        eager = sj.solve(scenario, solver, model="kepler")
        traced = jax.jit(lambda p, s=solver: sj.solve(p, s, model="kepler"))(scenario.params())
        assert int(eager.status) == int(traced.status) == 0
        assert int(eager.iterations) == int(traced.iterations)
        np.testing.assert_allclose(eager.controls, traced.controls, rtol=0,
                                   atol=1e-12 * float(np.abs(traced.controls).max()))
        np.testing.assert_allclose(eager.effort, traced.effort, rtol=1e-12)
        np.testing.assert_allclose(eager.terminal_error, traced.terminal_error,
                                   rtol=0, atol=1e-9)


def test_an_unknown_compile_option_falls_back_to_the_defaults():
    # Eager programs ask for XLA:CPU's older emitters; a jaxlib whose XLA lacks an option
    # compiles without it instead of failing.
    from sff_jax._runtime.program_store import _compiled

    lowered = jax.jit(lambda x: 2.0 * x).lower(1.5)
    assert float(_compiled(lowered, {"xla_no_such_option_here": False})(1.5)) == 3.0
    with pytest.raises(jax.errors.JaxRuntimeError):
        lowered.compile(compiler_options={"xla_no_such_option_here": False})


def test_traced_once_kernels_compute_what_their_bodies_compute():
    """A `traced_once` kernel is one call in the program, which XLA inlines before it optimises:
    batched and differentiated, it computes what its body written inline computes, bit for bit
    (the model fields, the truth plant's Hill-frame maps, the small linear solves)."""
    from sff_jax._common import small_linalg
    from sff_jax._dynamics import hill_models, truth

    p = sj.get_scenario("thesis-mpsp-j2").params().dynamics
    rng = np.random.default_rng(7)
    ts = jax.numpy.asarray(rng.uniform(0.0, 5000.0, 16))
    X = jax.numpy.asarray(rng.normal(0.0, [1.0, 1e-3, 1.0, 1e-3, 1.0, 1e-3], (16, 6)))
    U = jax.numpy.asarray(rng.normal(0.0, 1e-6, (16, 3)))
    x12 = jax.vmap(truth.truth_initial_state, in_axes=(0, None))(X, p)
    A = jax.numpy.asarray(rng.normal(size=(16, 6, 6)))
    chiefs = jax.vmap(hill_models.keplerian_chief, in_axes=(0, None))(ts, p)
    cases = {
        "keplerian_chief": (hill_models.keplerian_chief, (ts, p), (0, None)),
        "kepler_field": (hill_models.kepler_field, (chiefs, X, U, p), (0, 0, 0, None)),
        "j2_field": (hill_models.j2_field, (chiefs, X, U, p), (0, 0, 0, None)),
        "hcw": (hill_models.hcw, (ts, X, U, p), (0, 0, 0, None)),
        "truth": (truth.truth, (ts, x12, U, p), (0, 0, 0, None)),
        "truth_to_hill": (truth.truth_to_hill, (x12, p), (0, None)),
        "truth_with_hill": (truth.truth_with_hill, (x12, X, p), (0, 0, None)),
        "eliminate": (small_linalg._eliminate, (A, X[:, :, None]), (0, 0)),
    }
    for name, (kernel, args, axes) in cases.items():
        body = kernel.__wrapped__
        for fn in (lambda f: f, lambda f: (lambda *a: jax.jvp(f, a, a)[1])):
            got = jax.jit(jax.vmap(fn(kernel), in_axes=axes))(*args)
            want = jax.jit(jax.vmap(fn(body), in_axes=axes))(*args)
            for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
                np.testing.assert_array_equal(g, w, err_msg=name)
