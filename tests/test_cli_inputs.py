"""The command line against hostile and careless input (issue 43): every refusal exit 2 with
one line on stderr, every `--help` without JAX, Ctrl-C exit 130, and the gradient check's
steps scaled to each key."""

import re
import subprocess
import sys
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


def test_the_parsers_lists_are_the_library_registries():
    from sff_jax._autodiff.report import GRAD_SOLVE_METHODS, OUTPUT_ALIASES, OUTPUTS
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
