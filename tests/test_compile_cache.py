"""The persistent compilation cache: solver programs hold no host callback (JAX will not store a
program that has one), the CLI's directory rules, and a second CLI process that reuses the
first one's compiled program and prints the same solution."""

import json
import os
import re
import subprocess
import sys

import jax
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
    # jax.jit compiles through the persistent cache once it is enabled: the solve is written,
    # and an identical solve in a fresh process would read it (key: program + versions + flags).
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["SFF_JAX_CACHE_DIR"] = str(tmp_path / "xla")
    # JAX writes only programs that took >= 1 s to compile (its default threshold), and
    # verify_solution's compile is about that long: store everything, so what the first process
    # writes does not depend on how fast this machine compiled it.
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    command = [sys.executable, "-m", "sff_jax", "solve", "--method", "mpsp", "--scheme",
               "euler", "--max-iter", "3", "--scenario", "thesis-mpsp-ecc", "--json"]
    first = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    # exit status 0 if it converged in 3 iterations, 3 (EXIT_NOT_CONVERGED) if not
    assert first.returncode == (0 if json.loads(first.stdout)["converged"] else 3), first.stderr
    stored = sorted(p.name for p in (tmp_path / "xla").iterdir())
    assert any(name.startswith("jit_solve_mpsp-") for name in stored), stored
    second = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert second.returncode == first.returncode, second.stderr
    assert sorted(p.name for p in (tmp_path / "xla").iterdir()) == stored  # nothing new
    a, b = json.loads(first.stdout), json.loads(second.stdout)
    assert a["effort"] == b["effort"] and a["terminal_error"] == b["terminal_error"]


def test_cache_directory_rules(tmp_path):
    assert compilation_cache_dir({"JAX_COMPILATION_CACHE_DIR": "/x", "SFF_JAX_CACHE_DIR": "/y"}) \
        == "/x"
    assert compilation_cache_dir({"SFF_JAX_CACHE_DIR": "/y"}) == "/y"
    for off in ("off", "OFF", "0", "", "none"):
        assert compilation_cache_dir({"SFF_JAX_CACHE_DIR": off}) is None
    assert compilation_cache_dir({}).endswith(os.path.join(".cache", "sff_jax", "xla"))
