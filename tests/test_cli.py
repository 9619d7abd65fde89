"""The command-line interface: output formats, exit statuses, one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest
import reference

import sff_jax as sj
from sff_jax._cli.main import main


def _run(capsys, *argv):
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def test_version_is_the_package_version(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"sff-jax {sj.__version__}"
    assert version("sff_jax") == sj.__version__  # one source: the metadata reads it


def test_scenarios_json_lists_every_preset(capsys):
    status, out, _ = _run(capsys, "scenarios", "--json")
    assert status == 0
    doc = json.loads(out)
    names = [s["name"] for s in doc["scenarios"]]
    assert names == list(sj.PRESETS)
    first = doc["scenarios"][0]
    for key in ("chief", "deputy", "tf_s", "notes"):
        assert key in first


def test_a_bare_command_prints_the_usage(capsys):
    status, out, err = _run(capsys)
    assert status == 0 and err == ""
    assert out.startswith("usage: sff-jax") and "scenarios" in out and "sweep" in out


def test_scenarios_show_prints_a_preset_as_a_scenario_file(tmp_path, capsys):
    for name in sj.PRESETS:
        status, out, _ = _run(capsys, "scenarios", "show", name, "--toml")
        assert status == 0
        path = tmp_path / f"{name}.toml"
        path.write_text(out)
        assert sj.load_scenario(path) == sj.get_scenario(name)
    status, out, _ = _run(capsys, "scenarios", "show", "thesis-mpsp-j2", "--json")
    assert status == 0 and json.loads(out) == sj.get_scenario("thesis-mpsp-j2").summary()


def test_scenarios_table(capsys):
    status, out, _ = _run(capsys, "scenarios")
    assert status == 0
    for name in sj.PRESETS:
        assert name in out


def test_simulate_json_truth_matches_closed_form_two_body(capsys):
    status, out, _ = _run(capsys, "simulate", "--scenario", "thesis-mpsp-circ", "--model",
                          "truth", "--json")
    assert status == 0
    doc = json.loads(out)
    for key in ("model", "scenario", "tf_s", "final_state", "target_state", "deviation"):
        assert key in doc
    assert doc["model"] == "truth" and doc["scenario"] == "thesis-mpsp-circ"
    scenario = sj.get_scenario("thesis-mpsp-circ")
    x0 = np.asarray(sj.initial_state(scenario.params()))
    expected = reference.two_body_hill_trajectory(
        x0, (10000.0, 0.0, 0.0, 0.0, 0.0, np.radians(10.0)), [2000.0], 398601.0)[0]
    np.testing.assert_allclose(doc["final_state"], expected, atol=1e-9)
    np.testing.assert_allclose(doc["deviation"],
                               np.array(doc["final_state"]) - np.array(doc["target_state"]),
                               atol=1e-15)
    assert all(len(doc[k]) == 6 for k in ("final_state", "target_state", "deviation"))


def test_simulate_hcw_stays_on_its_relative_orbit(tmp_path, capsys):
    """Free drift on HCW from a point of a relative orbit stays on it: the deviation at t_f
    from the same orbit (as the final orbit) is round-off."""
    scenario = sj.get_scenario("thesis-mpsp-circ")
    same = scenario.replace(final=scenario.initial)
    path = tmp_path / "same.toml"
    path.write_text(sj.scenario_to_toml(same))
    status, out, _ = _run(capsys, "simulate", "--scenario-file", str(path), "--model", "hcw",
                          "--json")
    assert status == 0
    assert np.max(np.abs(json.loads(out)["deviation"][0::2])) < 1e-9


@pytest.mark.parametrize("argv, fragment", [
    (["simulate", "--scenario", "nope"], "unknown scenario 'nope'"),
    (["simulate", "--model", "cw"], "invalid choice: 'cw'"),
    (["simulate", "--scenario", "thesis-mpsp-ecc", "--scenario-file", "x.toml"],
     "not allowed with"),
    (["simulate", "--scenario-file", "/nonexistent/s.toml"], "cannot read scenario file"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    (["scenarios", "show"], "give a preset name"),
    (["scenarios", "show", "nope", "--toml"], "unknown scenario 'nope'"),
    (["scenarios", "thesis-lqrnn"], "invalid choice: 'thesis-lqrnn'"),
    (["scenarios", "--toml"], "give `show NAME`"),
])
def test_bad_input_is_one_line_with_status_2(capsys, argv, fragment):
    status, out, err = _run(capsys, *argv)
    assert status == 2
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("sff-jax: error: ")
    assert fragment in err


def test_bad_scenario_file_names_the_key(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    text = sj.scenario_to_toml(sj.get_scenario("thesis-mpsp-ecc")).replace("e = 0.15", "e = 2.0")
    path.write_text(text)
    status, _, err = _run(capsys, "simulate", "--scenario-file", str(path))
    assert status == 2 and "chief.e = 2.0" in err and "0 <= e < 1" in err


def test_module_entry_point_runs_without_traceback(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "sff_jax", "simulate", "--scenario", "x"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    good = subprocess.run([sys.executable, "-m", "sff_jax", "scenarios", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert good.returncode == 0 and json.loads(good.stdout)["scenarios"]
    help_ = subprocess.run([sys.executable, "-m", "sff_jax", "simulate", "--help"],
                           capture_output=True, text=True, timeout=120)
    assert help_.returncode == 0 and "--scenario-file" in help_.stdout


def test_solve_json_and_controls_csv_resimulate_to_the_reported_error(tmp_path, capsys):
    csv = tmp_path / "u.csv"
    status, out, _ = _run(capsys, "solve", "--method", "fsdre", "--scenario", "thesis-fsdre-e005",
                          "--controls-out", str(csv), "--json")
    assert status == 0
    doc = json.loads(out)
    for key in ("method", "scenario", "status", "converged", "iterations", "terminal_error",
                "predicted_terminal_error", "rho_error_pct", "effort", "delta_v", "wall_s"):
        assert key in doc
    assert doc["method"] == "fsdre" and doc["status"] == "converged" and doc["converged"]
    lines = csv.read_text().splitlines()
    assert lines[0] == "t_s,ux,uy,uz" and len(lines) == 2001
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], np.arange(2000.0))
    # Anyone can re-simulate the file: it reproduces the reported truth-plant error.
    scenario = sj.get_scenario("thesis-fsdre-e005")
    p = scenario.params()
    traj = sj.simulate(sj.MODELS["truth"], p.plant, sj.initial_state(p), data[:, 1:], 1.0)
    np.testing.assert_allclose(np.asarray(traj.states[-1] - sj.target_state(p)),
                               doc["terminal_error"], atol=1e-12)
    effort = float(np.sum(data[:, 1:] ** 2))
    assert doc["effort"] == pytest.approx(effort, rel=1e-12)


def test_solve_table_and_option_errors(capsys):
    status, out, _ = _run(capsys, "solve", "--method", "lqr", "--scenario", "thesis-lqr-circ")
    assert status == 0 and "terminal position error" in out and "converged" in out
    status, _, err = _run(capsys, "solve", "--method", "lqr", "--sdc", "2")
    assert status == 2 and "--sdc applies to" in err
    status, _, err = _run(capsys, "solve", "--method", "fsdre", "--integral")
    assert status == 2 and "--integral applies to sdre" in err
    status, _, err = _run(capsys, "solve", "--method", "sdre", "--sdc", "3")
    assert status == 2 and "invalid choice" in err and "1-j2" in err
    status, _, err = _run(capsys, "solve", "--method", "nope")
    assert status == 2 and "invalid choice" in err


def test_solve_mpsp_json_has_history_and_compare_table(capsys):
    status, out, _ = _run(capsys, "solve", "--method", "mpsp", "--scenario", "thesis-mpsp-circ",
                          "--model", "kepler", "--scheme", "euler", "--json")
    assert status == 0
    doc = json.loads(out)
    assert doc["scheme"] == "euler" and doc["converged"]
    hist = doc["history"]
    assert len(hist) == doc["iterations"] + 1 and hist[0]["iteration"] == 0
    assert hist[-1]["dY_pos_km"] <= 1e-9 < hist[0]["dY_pos_km"]
    status, out, _ = _run(capsys, "compare", "--scenario", "thesis-mpsp-circ", "--methods",
                          "mpsp,ipopt", "--json")
    assert status == 0
    rows = json.loads(out)["results"]
    assert [r["method"] for r in rows] == ["mpsp", "ipopt"]
    assert abs(rows[1]["effort_rel_to_first"]) <= 1e-6
    status, _, err = _run(capsys, "compare", "--methods", "mpsp,bogus")
    assert status == 2 and "unknown method 'bogus'" in err
    status, _, err = _run(capsys, "solve", "--method", "lqr", "--scheme", "rk4")
    assert status == 2 and "--scheme applies to mpsp" in err
