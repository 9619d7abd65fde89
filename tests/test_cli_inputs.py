"""The command line against hostile and careless input (issue 43): every refusal exit 2 with
one line on stderr, every `--help` without JAX, Ctrl-C exit 130, and the gradient check's
steps scaled to each key."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sff_jax._cli.main import COMMANDS, EXIT_BAD_INPUT, main

ROOT = Path(__file__).resolve().parents[1]

HELP_WITHOUT_JAX = """
import runpy, sys
sys.argv = ["sff-jax", *sys.argv[1:]]
try:
    runpy.run_module("sff_jax", run_name="__main__")
except SystemExit:
    pass
print("JAX-IMPORTED" if "jax" in sys.modules else "NO-JAX", file=sys.stderr)
"""

STATUS_WITHOUT_JAX = """
import runpy, sys
sys.argv = ["sff-jax", *sys.argv[1:]]
try:
    runpy.run_module("sff_jax", run_name="__main__")
except SystemExit as exit:
    status = exit.code
print("JAX-IMPORTED" if "jax" in sys.modules else "NO-JAX", file=sys.stderr)
sys.exit(status)
"""


def _refused(capsys, argv, fragment):
    """`argv` exits 2 with exactly one line on stderr, containing `fragment`."""
    assert main(argv) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("sff-jax: error: ") and fragment in err[0], err[0]


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_command_help_answers_without_jax(command):
    done = subprocess.run([sys.executable, "-c", HELP_WITHOUT_JAX, command, "--help"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert f"sff-jax {command}" in done.stdout
    assert done.stderr.strip().splitlines()[-1] == "NO-JAX"


@pytest.mark.parametrize("command", ["compare", "bench"])
def test_an_unknown_method_is_refused_before_jax_is_imported(command):
    """`--methods` is checked while parsing, against names that need no JAX: a wrong name is
    refused at once (it took ~2 s of importing JAX first), exit 2 with one line."""
    done = subprocess.run([sys.executable, "-c", STATUS_WITHOUT_JAX, command, "--methods",
                           "mpsp,bogus"], capture_output=True, text=True, timeout=60)
    *err, imported = done.stderr.strip().splitlines()
    assert done.returncode == EXIT_BAD_INPUT, done.stderr
    assert imported == "NO-JAX" and len(err) == 1, done.stderr
    assert err[0].startswith("sff-jax: error: argument --methods: unknown method 'bogus'")


def test_the_parsers_lists_are_the_library_registries():
    from sff_jax._autodiff.report import GRAD_SOLVE_METHODS, OUTPUT_ALIASES, OUTPUTS
    from sff_jax._batch.bench import BENCH_METHODS
    from sff_jax._cli import names
    from sff_jax._control.lqr_nn.costate import POSINGS
    from sff_jax._control.sdc import SDC_FORMS
    from sff_jax._control.sdre import DESIGNS
    from sff_jax._dynamics.model import MODELS
    from sff_jax._scenario.keys import SCENARIO_KEYS
    from sff_jax._solve.timed import METHODS, PEERS

    assert names.MODELS == tuple(MODELS)
    assert names.METHODS == {m: spec.description for m, spec in METHODS.items()}
    assert names.PEERS == tuple(PEERS)
    assert names.JITTED_METHODS == tuple(m for m, spec in METHODS.items() if spec.jitted)
    assert names.SDC_FORMS == tuple(SDC_FORMS)
    assert names.DESIGNS == tuple(DESIGNS)
    assert names.POSINGS == tuple(POSINGS)
    assert names.GRAD_SOLVE_METHODS == tuple(GRAD_SOLVE_METHODS)
    assert names.GRAD_OUTPUTS == tuple(OUTPUTS)
    assert names.GRAD_OUTPUT_ALIASES == dict(OUTPUT_ALIASES)
    assert names.SCENARIO_KEYS == tuple(SCENARIO_KEYS)
    assert names.BENCH_METHODS == tuple(BENCH_METHODS)


def test_sweep_help_lists_every_axis_key(monkeypatch, capsys):
    from sff_jax._batch.sweep import AXES

    monkeypatch.setenv("COLUMNS", "1000")  # no wrapping inside a key
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = capsys.readouterr().out
    listed = text.split("keys: ", 1)[1].split(". Rows", 1)[0]
    keys = []
    for item in re.findall(r"[\w.]+\.\{[\w,]+\}|[\w.]+", listed):
        section, _, names = item.partition(".{")
        keys += [f"{section}.{n}" for n in names.rstrip("}").split(",")] if names else [item]
    assert keys == list(AXES)
    assert "limits.u_max_km_s2" in keys


def _bounded_file(tmp_path, u_max=0.003) -> str:
    """thesis-mpsp-ecc at t_f = 100 s (N = 100) with a box limit at ~80 % of its unbounded
    peak (3.7e-3 km/s²): the limit is active, so the effort depends on u_max. `u_max` None:
    no limit."""
    from sff_jax._scenario.presets import get_scenario
    from sff_jax._scenario.scenario import Limits
    from sff_jax._scenario.toml_file import scenario_to_toml

    scenario = get_scenario("thesis-mpsp-ecc").replace(
        tf_s=100.0, limits=None if u_max is None else Limits(u_max, "box"))
    path = tmp_path / "bounded.toml"
    path.write_text(scenario_to_toml(scenario), encoding="utf-8")
    return str(path)


GRAD_U_MAX = ["grad", "--method", "mpsp", "--model", "hcw", "--of", "effort",
              "--wrt", "limits.u_max_km_s2", "--check", "--json"]


def test_grad_check_steps_scale_with_the_key_and_a_failed_check_exits_1(tmp_path, capsys,
                                                                       monkeypatch):
    """A fixed step of 1e-4 is 3 % of u_max = 3e-3 km/s² (29 % of the issue's 3.4e-4) and
    the check reported the right gradient as 3 % (92 %) wrong with exit 0. The step is now
    1e-4 of the key's value; a check that fails (forced here by the old fixed step) exits 1."""
    argv = [*GRAD_U_MAX, "--scenario-file", _bounded_file(tmp_path)]
    assert main(argv) == 0
    out, err = capsys.readouterr()
    record = json.loads(out)
    assert record["converged"]
    assert record["finite_difference_steps"]["limits.u_max_km_s2"] == pytest.approx(3e-7)
    assert record["relative_error"]["limits.u_max_km_s2"] < 1e-6
    assert record["check_passed"]
    assert "grad mpsp on thesis-mpsp-ecc: compiling" in err  # progress on stderr
    assert "finite differences" in err

    import sff_jax._cli.grad as grad_cli

    monkeypatch.setattr(grad_cli, "check_steps", lambda values: dict.fromkeys(values, 1e-4))
    assert main([*argv, "--quiet"]) == grad_cli.EXIT_CHECK_FAILED == 1
    out, err = capsys.readouterr()
    assert json.loads(out)["relative_error"]["limits.u_max_km_s2"] > 1e-2
    lines = err.strip().splitlines()  # --quiet: no progress, the one line of the failure
    assert len(lines) == 1 and lines[0].startswith("sff-jax: the gradient check failed: ")
    assert "for limits.u_max_km_s2, above 0.0001" in lines[0]


def test_grad_unrolled_with_limits_is_refused(tmp_path, capsys):
    _refused(capsys, ["grad", "--method", "mpsp", "--of", "effort", "--wrt", "chief.e",
                      "--mode", "unrolled", "--iterations", "2",
                      "--scenario-file", _bounded_file(tmp_path)],
             "--mode unrolled: a scenario with [limits] is not supported")


@pytest.mark.parametrize(("wrt", "fragment"), [("chief.e,chief.e", "chief.e given twice"),
                                               ("chief.e,,weights.q", "an empty key")])
def test_grad_wrt_refuses_a_key_twice_or_empty(capsys, wrt, fragment):
    _refused(capsys, ["grad", "--method", "mpsp", "--of", "effort", "--wrt", wrt], fragment)


@pytest.mark.parametrize(("argv", "fragment"), [
    (["compare", "--methods", ",mpsp"], "an empty entry"),
    (["compare", "--methods", "mpsp,,gmpsp"], "an empty entry"),
    (["bench", "--methods", "mpsp,"], "an empty entry"),
    (["bench", "--limit-fraction", "0.5"], "--limit-fraction sets the bounded problems' u_max"),
])
def test_method_lists_and_bench_limit_fraction_refused(capsys, argv, fragment):
    _refused(capsys, argv, fragment)


def _interrupt_once_compiling(argv, started, tmp_path, wait_s=2.0) -> tuple[int, str]:
    """Run `python -m sff_jax ARGV` with no compilation cache in a process group of its own
    (as a shell's job control starts it), send SIGINT `wait_s` after `started` (a text on its
    stderr, or a file) appears (with the default, the compile is then under way), and return
    its status and stderr."""
    # no cache at all: the suite's shared JAX_COMPILATION_CACHE_DIR would win over
    # SFF_JAX_CACHE_DIR=off and hand over the programs an earlier test stored
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["SFF_JAX_CACHE_DIR"] = "off"
    log = tmp_path / "stderr.txt"
    with open(log, "w", encoding="utf-8") as err:
        proc = subprocess.Popen([sys.executable, "-m", "sff_jax", *argv], env=env,
                                stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
        try:
            deadline = time.monotonic() + 120
            while not (started.exists() if isinstance(started, Path)
                       else started in log.read_text(encoding="utf-8")):
                assert proc.poll() is None, log.read_text(encoding="utf-8")
                assert time.monotonic() < deadline, "the command never started compiling"
                time.sleep(0.1)
            time.sleep(wait_s)
            os.killpg(proc.pid, signal.SIGINT)
            code = proc.wait(timeout=300)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    return code, log.read_text(encoding="utf-8")


def test_ctrl_c_while_solve_compiles_exits_130(tmp_path):
    """Interrupted while XLA compiles, the process ended with a segmentation fault (139) once
    the interpreter tore down under the compile threads; it exits 130 with one line."""
    for _ in range(2):
        code, err = _interrupt_once_compiling(["solve", "--method", "mpsp"], ": compiling",
                                              tmp_path, wait_s=1.0)
        assert code == 130, err
        assert err.strip().splitlines()[-1] == "sff-jax: interrupted"
        assert "Traceback" not in err


def test_ctrl_c_while_a_sweep_compiles_exits_130_and_cleans_up(tmp_path):
    out = tmp_path / "new" / "deeper" / "out"
    code, err = _interrupt_once_compiling(["sweep", "--method", "mpsp", "--e", "0.1:0.2:2",
                                           "--out", str(out)], "0/2", tmp_path)
    assert code == 130, err
    assert err.strip().splitlines()[-1] == "sff-jax: interrupted"
    assert not (tmp_path / "new").exists()  # no chunk written: every directory it made goes


def test_ctrl_c_during_a_sweep_keeps_its_chunks_and_it_resumes(tmp_path, capsys):
    """Interrupted after its first chunks, a sweep exits 130, keeps them, leaves no lock (no
    "stale lock" on resume), and `--resume` completes it (a chunk being written when the
    signal came is left under its hidden partial name, which the resume removes)."""
    out = tmp_path / "s"
    argv = ["sweep", "--method", "mpsp", "--model", "kepler", "--scenario-file",
            _bounded_file(tmp_path, u_max=None), "--e", "0:0.3:160", "--chunk", "8",
            "--out", str(out)]
    code, err = _interrupt_once_compiling(argv, out / "chunk-00001.parquet", tmp_path,
                                          wait_s=0.0)
    assert code == 130, err
    assert err.strip().splitlines()[-1] == "sff-jax: interrupted"
    kept = sorted(p.name for p in out.iterdir())
    assert "_metadata.json" in kept and "chunk-00001.parquet" in kept
    assert not [n for n in kept if n.startswith(".lock")]  # (a partial chunk may be left)
    assert len(kept) < 21  # stopped before the end
    assert main([*argv, "--resume", "--quiet"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert len(list(out.glob("chunk-*.parquet"))) == 20
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
