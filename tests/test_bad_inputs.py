"""Every bad input is refused before any compute: exit status 2, one line on stderr naming the
key or flag and the rule, never a traceback. Exit statuses a script can trust (0 converged, 3
not converged), and JSON that any RFC 8259 parser reads (NaN and infinity as null)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import reference
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_scenario import VALID_TOML

import sff_jax as sj
from sff_jax._batch.memory import compiled_bytes
from sff_jax._cli.main import EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_OK, main
from sff_jax._runtime.resources import BYTES_PER_STEP

BASE = VALID_TOML.replace("tf_s = 2000.0", "tf_s = 200.0").replace("dt_s = 1.0", "dt_s = 2.0")
"""The README's scenario file with t_f = 200 s, Δt = 2 s (N = 100)."""

SOLVE = ("solve", "--method", "mpsp", "--model", "kepler")


def _set(text: str, section: str, key: str, value: str) -> str:
    """`text` with `key` of `[section]` set to the literal `value`."""
    lines, current = text.splitlines(), None
    for k, line in enumerate(lines):
        if line.startswith("["):
            current = line.strip("[]")
        elif current == section and line.split("=")[0].strip() == key:
            lines[k] = f"{key} = {value}"
            return "\n".join(lines) + "\n"
    raise KeyError(f"{section}.{key}")


def _file(tmp_path, content: str | bytes, name: str = "s.toml") -> str:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return str(path)


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _refused(capsys, argv, *fragments):
    """Run `argv`; assert it is refused as bad input with every fragment in the one line."""
    code, out, err = _run(capsys, *argv)
    assert code == EXIT_BAD_INPUT, (argv, code, err)
    assert "Traceback" not in err and err.count("\n") == 1 and err.startswith("sff-jax: error: ")
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    return err


def _strict_json(text: str):
    """Parse as RFC 8259 JSON: bare NaN / Infinity are refused."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


# -- scenario files ----------------------------------------------------------------------------

def test_scenario_file_that_is_not_utf8_is_refused(tmp_path, capsys):
    latin1 = (BASE + "# café\n").encode("latin-1")
    _refused(capsys, [*SOLVE, "--scenario-file", _file(tmp_path, latin1)], "not UTF-8",
             "line 28")
    noise = bytes(np.random.default_rng(0).integers(0, 256, 400, dtype=np.uint8))
    _refused(capsys, [*SOLVE, "--scenario-file", _file(tmp_path, noise, "noise.toml")],
             "noise.toml")


def test_integer_too_large_for_a_float_is_refused(tmp_path, capsys):
    text = _set(BASE, "chief", "a_km", "1" + "0" * 400)
    _refused(capsys, [*SOLVE, "--scenario-file", _file(tmp_path, text)], "chief.a_km",
             "too large")


@pytest.mark.parametrize("command", [SOLVE, ("solve", "--method", "lqr"), ("simulate",)])
def test_time_step_longer_than_the_transfer_is_refused(tmp_path, capsys, command):
    """t_f/Δt = 1e-10 passes a whole-number check but rounds to zero steps."""
    text = _set(BASE, "transfer", "dt_s", "2e12")
    _refused(capsys, [*command, "--scenario-file", _file(tmp_path, text)], "transfer.dt_s",
             "0 steps")


@pytest.mark.parametrize("flag", ["--scenario", "--scenario-file"])
def test_empty_scenario_name_does_not_run_the_default_preset(capsys, flag):
    _refused(capsys, ["solve", "--method", "lqr", flag, ""], flag, "empty")


# -- command-line flags ------------------------------------------------------------------------

@pytest.mark.parametrize("methods", ["", ",", " , "])
def test_compare_without_methods_is_refused(capsys, methods):
    _refused(capsys, ["compare", "--methods", methods], "--methods", "at least one method")


@pytest.mark.parametrize("argv", [
    ["solve", "--method", "mpsp", "--max-iter", "0"],
    ["solve", "--method", "mpsp", "--max-iter", "-3"],
    ["grad", "--method", "mpsp", "--of", "effort", "--wrt", "chief.e", "--max-iter", "0"],
    ["grad", "--method", "mpsp", "--of", "effort", "--wrt", "chief.e", "--max-iter", "-1"],
    ["sweep", "--method", "mpsp", "--out", "OUT", "--max-iter", "0"],
    ["sweep", "--method", "mpsp", "--out", "OUT", "--max-iter", "-1"],
])
def test_max_iter_below_one_is_refused_by_every_command(tmp_path, capsys, argv):
    argv = [str(tmp_path / "o") if a == "OUT" else a for a in argv]
    _refused(capsys, argv, "--max-iter", "must be >= 1")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("flag, value, rule", [
    ("--seed", "-1", ">= 0"), ("--samples", "0", ">= 1"), ("--chunk", "-5", ">= 1"),
    ("--success-km", "nan", "> 0"), ("--seed", "x", "not an integer"),
])
def test_bad_sweep_numbers_are_refused(tmp_path, capsys, flag, value, rule):
    _refused(capsys, ["sweep", "--method", "lqr", "--out", str(tmp_path / "o"), flag, value],
             flag, rule)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("axis, spec, rule", [
    ("--e", "uniform(0,1e400)", "finite"), ("--rho-f", "0:1e400:3", "finite"),
    ("--theta0", "normal(nan,1)", "expected START:STOP:COUNT"),
])
def test_non_finite_axis_parameters_are_refused(tmp_path, capsys, axis, spec, rule):
    _refused(capsys, ["sweep", "--method", "lqr", "--out", str(tmp_path / "o"), "--samples",
                      "3", axis, spec] if "(" in spec else
             ["sweep", "--method", "lqr", "--out", str(tmp_path / "o"), axis, spec], axis, rule)


def test_bench_without_methods_is_refused(capsys):
    _refused(capsys, ["bench", "--methods", ","], "--methods", "at least one method")


def test_unusable_out_directories_are_refused(tmp_path, capsys):
    scenario = _file(tmp_path, BASE)
    a_file = tmp_path / "a_file"
    a_file.write_text("not a directory")
    sweep = ["sweep", "--method", "lqr", "--model", "hcw", "--scenario-file", scenario, "--out"]
    _refused(capsys, [*sweep, str(a_file)], "--out", "not a directory")
    _refused(capsys, [*sweep, str(a_file / "sub")], "--out", "cannot create")
    _refused(capsys, [*sweep, ""], "--out", "empty")
    # /proc does not take new directories, even for root
    _refused(capsys, [*sweep, "/proc/sff_jax_test/out"], "--out", "cannot create")


def test_plot_without_matplotlib_is_refused_before_the_sweep(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` now fails
    out = tmp_path / "o"
    _refused(capsys, ["sweep", "--method", "lqr", "--scenario-file", _file(tmp_path, BASE),
                      "--out", str(out), "--plot"], "--plot", "matplotlib")
    assert not out.exists()


def test_bad_controls_out_is_refused_before_the_solve(tmp_path, capsys, monkeypatch):
    import sff_jax._solve.timed

    def no_solve(*args, **kwargs):
        raise AssertionError("solved before checking --controls-out")

    monkeypatch.setattr(sff_jax._solve.timed, "solve", no_solve)
    scenario = _file(tmp_path, BASE)
    for path in (tmp_path / "missing" / "u.csv", tmp_path, ""):
        _refused(capsys, ["solve", "--method", "lqr", "--scenario-file", scenario,
                          "--controls-out", str(path)], "--controls-out")


# -- sizes -------------------------------------------------------------------------------------

def test_runs_that_cannot_fit_in_memory_are_refused_with_the_estimate(tmp_path, capsys):
    huge = _set(_set(BASE, "transfer", "tf_s", "1e9"), "transfer", "dt_s", "1.0")
    err = _refused(capsys, [*SOLVE, "--scenario-file", _file(tmp_path, huge)],
                   "transfer.tf_s", "GB of memory", "available")
    assert "N = 1000000000" in err
    _refused(capsys, ["grad", "--method", "mpsp", "--of", "effort", "--wrt", "chief.e",
                      "--scenario-file", _file(tmp_path, huge)], "transfer.tf_s", "GB")
    _refused(capsys, ["compare", "--methods", "lqr", "--scenario-file",
                      _file(tmp_path, huge)], "transfer.tf_s", "GB")
    sweep = ["sweep", "--method", "mpsp", "--scenario-file", _file(tmp_path, BASE, "b.toml"),
             "--out", str(tmp_path / "o")]
    _refused(capsys, [*sweep, "--samples", "1000000000", "--e", "uniform(0,0.1)"],
             "--samples 1000000000", "GB of memory")
    _refused(capsys, [*sweep, "--e", "0:0.3:10000000000"], "--e 0:0.3:10000000000", "GB")
    _refused(capsys, [*sweep, "--e", "0:0.1:3", "--rho-f", "1:5:100000", "--theta0",
                      "0:360:100000"], "grid axes", "GB")
    assert not (tmp_path / "o").exists()


def test_memory_limit_can_be_set(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SFF_JAX_MEMORY_LIMIT_GB", "0.25")  # below the fixed allowance
    _refused(capsys, [*SOLVE, "--scenario-file", _file(tmp_path, BASE)], "0.25 GB available")
    monkeypatch.setenv("SFF_JAX_MEMORY_LIMIT_GB", "-1")
    _refused(capsys, [*SOLVE, "--scenario-file", _file(tmp_path, BASE)],
             "SFF_JAX_MEMORY_LIMIT_GB")


@pytest.mark.parametrize("method, options, batch", [
    ("mpsp", {"model": "truth", "scheme": "rk4"}, None), ("gmpsp", {"model": "kepler"}, 8),
])
def test_memory_estimate_bounds_what_xla_allocates(method, options, batch):
    """The per-step coefficients the refusals use are upper bounds of XLA's own figure for the
    compiled program, and not wildly above it: here the two largest (the one-scenario MPSP-RK4
    program on the truth plant, and a vmapped G-MPSP batch); every method, model, scheme and
    batch is checked by `benchmarks/check_memory_estimates.py`."""
    n = 100
    scenario = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=float(n), dt_s=1.0)
    xla = compiled_bytes(method, scenario, batch, **options)
    one, per_scenario = BYTES_PER_STEP[method]
    estimate = n * (one if batch is None else per_scenario * batch)
    assert xla <= estimate <= 10 * xla, (xla, estimate)


def test_long_free_drift_works_and_matches_two_body_truth(tmp_path, capsys):
    """t_f = 1e7 s (about 1000 chief orbits): the step budget scales with the span."""
    text = _set(BASE, "transfer", "tf_s", "1e7")
    code, out, err = _run(capsys, "simulate", "--scenario-file", _file(tmp_path, text),
                          "--json")
    assert code == EXIT_OK, err
    doc = _strict_json(out)
    x0 = np.asarray(doc["initial_state"])
    expected = reference.two_body_hill_trajectory(
        x0, (10000.0, 0.15, 0.0, 0.0, 0.0, np.radians(10.0)), [1e7], 398601.0)[0]
    # Against Kepler's closed form: Dopri8's local tolerance of 1e-13 over ~1000 orbits (about
    # 10^5 steps) leaves a global error of order 1e-8 of the orbit radius (1.2e-4 km seen
    # here); the bound is 1e-7 of a = 10^4 km.
    np.testing.assert_allclose(doc["final_state"][0::2], expected[0::2], atol=1e-7 * 10000.0)


def test_free_drift_beyond_the_integrator_span_is_refused(tmp_path, capsys):
    text = _set(BASE, "transfer", "tf_s", "1e12")
    _refused(capsys, ["simulate", "--scenario-file", _file(tmp_path, text)], "transfer.tf_s",
             "chief orbits")
    # A chief period that underflows to 0 s (a = 1e-300 km, allowed below the surface)
    tiny = _set(BASE, "chief", "a_km", "1e-300").replace(
        "[chief]\n", "[chief]\nallow_subsurface_perigee = true\n")
    _refused(capsys, ["simulate", "--scenario-file", _file(tmp_path, tiny, "tiny.toml")],
             "transfer.tf_s", "inf chief orbits")


@pytest.mark.parametrize("argv", [
    ["solve", "--method", "mpsp", "--max-iter", "100000000000"],
    ["grad", "--method", "mpsp", "--of", "effort", "--wrt", "chief.e", "--mode", "unrolled",
     "--iterations", "99999999999"],
])
def test_iteration_counts_beyond_the_limit_are_refused(capsys, argv):
    _refused(capsys, argv, argv[-2], "must be <= 10000")


# -- exit statuses and JSON --------------------------------------------------------------------

def test_rendezvous_target_converges_and_json_is_strict(tmp_path, capsys):
    """ρ_f = 0: %ρ_e is undefined (null), the position tolerance decides convergence."""
    rendezvous = _file(tmp_path, _set(BASE, "deputy.final", "rho_km", "0.0"))
    code, out, err = _run(capsys, *SOLVE, "--scenario-file", rendezvous, "--json")
    doc = _strict_json(out)
    assert code == EXIT_OK and doc["status"] == "converged", err
    assert doc["rho_error_pct"] is None
    assert doc["terminal_position_error"] <= 1e-9 and doc["iterations"] <= 4
    assert all(row["rho_error_pct"] is None for row in doc["history"])
    # Stopped early: a documented non-zero status, and still valid JSON.
    code, out, _ = _run(capsys, *SOLVE, "--scenario-file", rendezvous, "--json",
                        "--max-iter", "1")
    assert code == EXIT_NOT_CONVERGED and _strict_json(out)["status"] == "max_iterations"
    code, out, _ = _run(capsys, *SOLVE, "--scenario-file", rendezvous, "--max-iter", "1")
    assert code == EXIT_NOT_CONVERGED and "max_iterations" in out


def test_compare_with_zero_effort_first_method(tmp_path, capsys):
    """Both ρ = 0: the first method's effort is 0 and the relative effort is undefined."""
    text = _set(_set(BASE, "deputy.final", "rho_km", "0.0"), "deputy.initial", "rho_km", "0.0")
    code, out, err = _run(capsys, "compare", "--methods", "lqr,lqr", "--scenario-file",
                          _file(tmp_path, text), "--json")
    assert code == EXIT_OK, err
    rows = _strict_json(out)["results"]
    assert [r["effort"] for r in rows] == [0.0, 0.0]
    assert all(r["effort_rel_to_first"] is None and r["rho_error_pct"] is None for r in rows)


def test_help_documents_the_exit_statuses():
    help_ = subprocess.run([sys.executable, "-m", "sff_jax", "solve", "--help"],
                           capture_output=True, text=True, timeout=120)
    assert help_.returncode == 0
    text = " ".join(help_.stdout.split())
    assert "3 a solve did not converge" in text and "null" in text


def test_bad_inputs_through_the_installed_entry_point(tmp_path):
    """The same refusals from a fresh process (`python -m sff_jax`): exit 2, no traceback."""
    text = _set(BASE, "transfer", "dt_s", "2e12")
    for argv in (["solve", "--method", "lqr", "--scenario-file", _file(tmp_path, text)],
                 ["sweep", "--method", "lqr", "--out", "", "--seed", "-1"],
                 ["compare", "--methods", ","]):
        run = subprocess.run([sys.executable, "-m", "sff_jax", *argv], capture_output=True,
                             text=True, timeout=120, env=dict(os.environ))
        assert run.returncode == EXIT_BAD_INPUT and "Traceback" not in run.stderr, run.stderr


# -- property: the valid and invalid scenario space --------------------------------------------

_NUMBER_KEYS = {
    "chief": ("a_km", "e", "i_deg", "raan_deg", "argp_deg", "nu0_deg"),
    "deputy.initial": ("rho_km", "theta_deg", "a_km", "b_km", "m", "n"),
    "deputy.final": ("rho_km", "theta_deg", "a_km", "b_km", "m", "n"),
    "transfer": ("tf_s", "dt_s"),
}
_BAD_LITERALS = ("nan", "inf", "-inf", '"5"', "true", "[1.0]", "{ x = 1 }", "1" + "0" * 400,
                 "1979-05-27")
_RANGE_RULES = [  # (section, key, bad values) of the scenario rules
    ("chief", "a_km", ("0.0", "-7000.0")), ("chief", "e", ("1.0", "-0.1", "3.0")),
    ("deputy.initial", "rho_km", ("-1.0",)), ("deputy.final", "rho_km", ("-0.5",)),
    ("transfer", "tf_s", ("0.0", "-200.0")), ("transfer", "dt_s", ("0.0", "-2.0", "3.0",
                                                                    "2e12")),
    ("model", "mu_km3_s2", ("0.0", "-1.0")),
]


@st.composite
def valid_scenarios(draw):
    a = draw(st.floats(7000.0, 42164.0))
    e = draw(st.floats(0.0, min(0.5, 1.0 - 6600.0 / a)))
    text = _set(_set(BASE, "chief", "a_km", repr(a)), "chief", "e", repr(e))
    for key, lo, hi in (("i_deg", 0.0, 180.0), ("raan_deg", 0.0, 360.0),
                        ("nu0_deg", -180.0, 180.0)):
        text = _set(text, "chief", key, repr(draw(st.floats(lo, hi))))
    for section in ("deputy.initial", "deputy.final"):
        text = _set(text, section, "rho_km", repr(draw(st.floats(0.0, 20.0))))
        text = _set(text, section, "theta_deg", repr(draw(st.floats(0.0, 360.0))))
        text = _set(text, section, "m", repr(draw(st.floats(-2.0, 2.0))))
    return _set(text, "model", "j2", draw(st.sampled_from(["true", "false"])))


@st.composite
def invalid_scenarios(draw):
    """(file content, the key the refusal must name)."""
    kind = draw(st.sampled_from(["literal", "range", "missing", "unknown", "bytes", "syntax"]))
    if kind == "literal":
        section = draw(st.sampled_from(sorted(_NUMBER_KEYS)))
        key = draw(st.sampled_from(_NUMBER_KEYS[section]))
        return _set(BASE, section, key, draw(st.sampled_from(_BAD_LITERALS))), f"{section}.{key}"
    if kind == "range":
        section, key, values = draw(st.sampled_from(_RANGE_RULES))
        return _set(BASE, section, key, draw(st.sampled_from(values))), f"{section}.{key}"
    if kind == "missing":
        section = draw(st.sampled_from(sorted(_NUMBER_KEYS)))
        key = draw(st.sampled_from(_NUMBER_KEYS[section]))
        text = _set(BASE, section, key, "0")
        text = "\n".join(ln for ln in text.splitlines() if ln != f"{key} = 0") + "\n"
        return text, f"{section}.{key}"
    if kind == "unknown":
        name = draw(st.from_regex(r"[a-z][a-z_]{0,12}", fullmatch=True))
        if name in _NUMBER_KEYS["chief"] + ("allow_subsurface_perigee",):
            name += "_x"
        return BASE.replace("[chief]\n", f"[chief]\n{name} = 1.0\n"), f"chief.{name}"
    if kind == "bytes":
        raw = draw(st.binary(min_size=1, max_size=200))
        return BASE.encode() + b"\n# " + raw + b"\xff\n", "not UTF-8"
    garbage = draw(st.sampled_from(["[chief", "a_km = = 1", "e = 0.1.2", "[[x]]\n[x]",
                                    "= 3", "x = 'unterminated"]))
    return BASE + garbage + "\n", "not valid TOML"


_PROPERTY = settings(max_examples=30, deadline=None, derandomize=True, database=None,
                     suppress_health_check=[HealthCheck.function_scoped_fixture,
                                            HealthCheck.too_slow])


@_PROPERTY
@given(text=valid_scenarios(), method=st.sampled_from(["lqr", "mpsp"]))
def test_valid_scenarios_solve_with_a_documented_status(tmp_path_factory, capsys, text, method):
    path = _file(tmp_path_factory.mktemp("valid"), text)
    argv = ["solve", "--method", method, "--model", "kepler", "--scenario-file", path, "--json"]
    if method == "mpsp":
        argv += ["--scheme", "euler", "--max-iter", "4"]
    code, out, err = _run(capsys, *argv)
    assert "Traceback" not in err
    doc = _strict_json(out)
    assert doc["status"] in ("converged", "max_iterations", "diverged", "failed")
    assert code == (EXIT_OK if doc["status"] == "converged" else EXIT_NOT_CONVERGED)


@_PROPERTY
@given(case=invalid_scenarios())
def test_invalid_scenarios_are_refused_naming_the_key(tmp_path_factory, capsys, case):
    text, key = case
    path = _file(tmp_path_factory.mktemp("invalid"), text)
    _refused(capsys, ["solve", "--method", "lqr", "--scenario-file", path], key)
