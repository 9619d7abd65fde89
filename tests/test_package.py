"""The package as a user imports it: names on first use from the type stub, float64 whichever of
JAX and sff_jax comes first, and the CLI's quick commands answering without JAX."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import sff_jax as sj
from sff_jax._cli.main import COMMANDS, build_parser

STUB = Path(sj.__file__).with_suffix(".pyi")


def _python(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_every_public_name_resolves_and_is_listed():
    assert len(sj.__all__) == len(set(sj.__all__))
    for name in sj.__all__:
        assert getattr(sj, name) is not None, name
    assert set(sj.__all__) <= set(dir(sj))
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        sj.not_a_name  # noqa: B018


def test_the_stub_imports_what_all_lists():
    tree = ast.parse(STUB.read_text())
    imported = {a.asname or a.name for node in tree.body if isinstance(node, ast.ImportFrom)
                for a in node.names}
    assert set(sj.__all__) <= imported
    assert imported - set(sj.__all__) == {"__version__"}
    for node in tree.body:  # a stub line names the object it re-exports, under its own module
        if isinstance(node, ast.ImportFrom):
            assert node.module.startswith("sff_jax._")


def test_import_alone_starts_no_jax_and_float64_holds_either_order():
    assert _python("import sys, sff_jax; print('jax' in sys.modules)") == "False"
    assert _python("import sff_jax, jax.numpy as jnp; print(jnp.ones(1).dtype)") == "float64"
    assert _python("import jax.numpy as jnp, sff_jax; print(jnp.ones(1).dtype)") == "float64"
    assert _python("import sff_jax.experiments, jax.numpy as jnp; print(jnp.ones(1).dtype)") \
        == "float64"


@pytest.mark.parametrize("argv", [[], ["--help"], ["--version"], ["scenarios"],
                                  ["scenarios", "show", "thesis-mpsp-j2", "--toml"],
                                  ["scenarios", "--json"]])
def test_quick_commands_do_not_import_jax(argv):
    code = (f"import sys\nfrom sff_jax._cli.main import main\ntry:\n    main({argv!r})\n"
            "except SystemExit:\n    pass\nprint('jax' in sys.modules, file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stderr.strip().splitlines()[-1] == "False"
    assert done.stdout  # it answered


def test_a_command_built_alone_is_the_command_built_with_the_rest():
    full = build_parser()
    assert build_parser(only="").format_help() == full.format_help()

    def command_help(parser, name):
        sub = next(a for a in parser._actions if a.dest == "command")  # noqa: SLF001
        return sub.choices[name].format_help()

    for name in COMMANDS:
        assert command_help(build_parser(only=name), name) == command_help(full, name), name
