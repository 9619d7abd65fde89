"""The suite compiles at XLA backend optimisation level 0 with the older fused-kernel emitters
(tests/conftest.py); users run the shipped flags. The two agree to rounding: the same solves in
a subprocess with the shipped flags alone give the same statuses and iteration counts, and
efforts equal to 1e-12 relative."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import shipped_xla_flags

import sff_jax as sj


def run_cases() -> dict:
    """MPSP-RK4 verified on the truth plant, G-MPSP and SDRE on the Kepler model, 400 s of
    thesis-mpsp-ecc: status, iterations, effort and terminal error of each."""
    p = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=400.0).params()
    out = {}
    for name, solver, model in (("mpsp-rk4", sj.MPSP(), "truth"), ("gmpsp", sj.GMPSP(), "kepler"),
                                ("sdre", sj.SDRE(), "kepler")):
        s = sj.solve(p, solver, model=model, verify=model == "truth")
        out[name] = {"status": int(s.status), "iterations": int(s.iterations),
                     "effort": float(s.effort),
                     "terminal_error": [float(v) for v in s.terminal_error]}
    return out


@pytest.mark.slow
def test_shipped_flags_give_the_suite_results_to_rounding():
    env = dict(os.environ, XLA_FLAGS=shipped_xla_flags(), SFF_JAX_TEST_SHIPPED_XLA="1",
               PYTHONPATH=os.pathsep.join([str(Path(__file__).parent),
                                           os.environ.get("PYTHONPATH", "")]))
    script = "import json, test_compile_options as t; print(json.dumps(t.run_cases()))"
    done = subprocess.run([sys.executable, "-c", script], env=env, check=True, timeout=600,
                          capture_output=True, text=True)
    shipped = json.loads(done.stdout.strip().splitlines()[-1])
    for name, ours in run_cases().items():
        ref = shipped[name]
        assert ours["status"] == ref["status"] == sj.Status.CONVERGED, name
        assert ours["iterations"] == ref["iterations"], name
        np.testing.assert_allclose(ours["effort"], ref["effort"], rtol=1e-12, err_msg=name)
        # the optimisers' terminal errors are ~1e-13 km: rounding, compared absolutely
        np.testing.assert_allclose(ours["terminal_error"], ref["terminal_error"], rtol=1e-9,
                                   atol=1e-12, err_msg=name)
