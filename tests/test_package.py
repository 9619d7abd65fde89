"""The package as a user imports it: names on first use from the type stub, float64 whichever of
JAX and sff_jax comes first, the CLI's quick commands answering without JAX, and the release
records (CHANGELOG.md, CITATION.cff) agreeing with the version."""

import ast
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml

import sff_jax as sj
from sff_jax._cli.main import COMMANDS, build_parser

STUB = Path(sj.__file__).with_suffix(".pyi")
ROOT = Path(__file__).resolve().parents[1]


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
    # the public submodules need no import of their own
    assert _python("import sff_jax as sj; print(sj.experiments.__name__)") == \
        "sff_jax.experiments"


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


def test_changelog_citation_and_version_agree():
    """CHANGELOG.md follows Keep a Changelog: `[Unreleased]` first, then one `## [X.Y.Z] - date`
    section per version, newest first, the package's own version among them; CITATION.cff
    states that version and its date."""
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    headings = re.findall(r"^## (.*)$", text, re.M)
    assert headings[0] == "[Unreleased]", headings[0]
    versions = []
    for heading in headings[1:]:
        m = re.fullmatch(r"\[(\d+)\.(\d+)\.(\d+)\] - (\d{4}-\d{2}-\d{2})", heading)
        assert m, f"CHANGELOG.md: {heading!r} is not '[X.Y.Z] - YYYY-MM-DD'"
        versions.append((tuple(map(int, m.groups()[:3])), m.group(4)))
    assert versions == sorted(versions, reverse=True), "versions not newest first"
    dates = {".".join(map(str, v)): date for v, date in versions}
    assert sj.__version__ in dates, f"CHANGELOG.md has no section for {sj.__version__}"
    for section in re.split(r"^## ", text, flags=re.M)[1:]:
        for sub in re.findall(r"^### (.*)$", section, re.M):
            assert sub in ("Added", "Changed", "Deprecated", "Removed", "Fixed", "Security"), sub
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert str(cff["version"]) == sj.__version__
    assert str(cff["date-released"]) == dates[sj.__version__]
    urls = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["urls"]
    assert cff["repository-code"] == urls["Repository"]
