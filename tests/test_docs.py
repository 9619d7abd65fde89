"""The documentation: the site builds with `mkdocs build --strict` (a broken link or anchor, an
API name that does not resolve, a public name left undocumented, a stale scenario schema all
fail it), every citation of the docs in the package's docstrings, comments and `--help` texts
resolves to a page and a section that exist, none of the old "SPEC §N" / bare "erratum N"
citations is left, and the scenario JSON Schema accepts every preset and the documented
example while refusing what the reader refuses."""

import ast
import io
import json
import re
import subprocess
import sys
import tokenize
import tomllib
from html.parser import HTMLParser
from pathlib import Path

import jsonschema
import pytest

import sff_jax as sj

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sff_jax"
DOCS = ROOT / "docs"

CITATION = re.compile(r"\bdocs/([\w./-]+?\.md)(?:#([\w-]+))?(?:,\s+([^);:,]+))?")
"""`docs/PAGE.md`, optionally `#anchor` or `, SECTION` (the words up to `)`, `;`, `:` or `,`),
SECTION naming a heading of PAGE, e.g. "(docs/conventions.md, relative-orbit parameters)"."""
ERRATUM = re.compile(r"\berratum\s+\d+", re.I)
CITED_ERRATUM = re.compile(r"\bdocs/[\w./-]+?\.md,\s+erratum\s+\d+", re.I)
OLD_SPEC = re.compile(r"\bSPEC\s*§|\bSPEC\s+section", re.I)


def _texts(path: Path) -> list[str]:
    """Every string literal (docstrings, help texts, f-string parts) and comment of a source
    file, whitespace collapsed and comment markers dropped, so a citation wrapped over lines
    reads as one."""
    source = path.read_text(encoding="utf-8")
    texts = [node.value for node in ast.walk(ast.parse(source))
             if isinstance(node, ast.Constant) and isinstance(node.value, str)]
    texts += [tok.string.lstrip("#") for tok in
              tokenize.generate_tokens(io.StringIO(source).readline)
              if tok.type == tokenize.COMMENT]
    return [" ".join(t.split()) for t in texts]


def _sources() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _headings(page: Path) -> list[str]:
    """The headings of a docs page: text without attribute lists, code marks or links."""
    out = []
    for line in page.read_text(encoding="utf-8").splitlines():
        if m := re.match(r"#{1,6}\s+(.*)", line):
            text = re.sub(r"\{[^}]*\}", "", m.group(1)).replace("`", "")
            out.append(" ".join(text.split()).lower())
    return out


def _anchors(page: Path) -> set[str]:
    explicit = set(re.findall(r"\{#([\w-]+)\}", page.read_text(encoding="utf-8")))
    return explicit | {re.sub(r"[-\s]+", "-", re.sub(r"[^\w\s-]", "", h)).strip("-")
                       for h in _headings(page)}


def _citations():
    for path in _sources():
        for text in _texts(path):
            for m in CITATION.finditer(text):
                yield path.relative_to(ROOT), m.group(1), m.group(2), m.group(3)


def test_no_old_spec_or_bare_erratum_citation_is_left():
    bad = []
    for path in _sources():
        for text in _texts(path):
            if OLD_SPEC.search(text):
                bad.append(f"{path.relative_to(ROOT)}: {OLD_SPEC.search(text).group()!r} "
                           "(cite the docs page instead: '(docs/PAGE.md)' or '(docs/PAGE.md, "
                           "SECTION)')")
            errata = ERRATUM.findall(text)
            cited = CITED_ERRATUM.findall(text)
            if len(errata) != len(cited):
                bad.append(f"{path.relative_to(ROOT)}: an erratum cited without its page in "
                           f"{text[:120]!r} (write 'docs/conventions.md, erratum N')")
    assert not bad, "\n".join(bad)


def test_every_cited_docs_page_and_section_exists():
    cited, bad = 0, []
    for where, page, anchor, section in _citations():
        cited += 1
        target = DOCS / page
        if not target.is_file():
            bad.append(f"{where}: docs/{page} does not exist")
            continue
        if anchor and anchor not in _anchors(target):
            bad.append(f"{where}: docs/{page} has no anchor #{anchor}")
        if section:
            words = section.strip().lower()
            pattern = re.compile(rf"(?<!\w){re.escape(words)}(?!\w)")
            if not any(pattern.search(h) for h in _headings(target)):
                bad.append(f"{where}: docs/{page} has no heading for {section.strip()!r}")
    assert cited > 20, f"only {cited} docs citations found in sff_jax/: is the pattern right?"
    assert not bad, "\n".join(bad)


def test_cli_help_cites_docs_pages(monkeypatch):
    """The `--help` texts users see point at pages of the site."""
    monkeypatch.setenv("COLUMNS", "1000")  # no wrapping: textwrap would break "scenario-file"
    from sff_jax._cli.main import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    helps = " ".join(" ".join(p.format_help().split()) for p in sub.choices.values())
    assert "docs/scenario-file.md" in helps
    assert not OLD_SPEC.search(helps)
    for m in CITATION.finditer(helps):
        assert (DOCS / m.group(1)).is_file(), m.group(0)


def test_site_builds_strict(tmp_path):
    site = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(site)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert json.loads((site / "scenario.schema.json").read_text(encoding="utf-8"))["properties"]
    cli = (site / "cli" / "index.html").read_text(encoding="utf-8")
    for command in ("scenarios", "simulate", "solve", "compare", "sweep", "bench", "grad"):
        assert f"sff-jax {command}" in cli
    assert "--scenario-file" in cli
    for notebook in sorted((ROOT / "notebooks").glob("*.ipynb")):
        assert (site / "notebooks" / notebook.stem / "index.html").is_file(), notebook.name
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    assert "sff_jax.solve" in api
    assert not _empty_members(api), f"API members rendered with no text: {_empty_members(api)}"
    for internal in ("run", "map_chiefs", "forward_states", "solve", "feedback", "label"):
        assert f'id="sff_jax.MPSP.{internal}"' not in api, internal  # internals are not shown
    assert 'id="sff_jax.MPSP.max_iter"' in api  # the inherited options are
    assert "eqx.field(" not in api  # fields show their defaults (docs/griffe_values.py)
    for value in ("thesis-mpsp-ecc", "deputy.final.rho_km", "InertialTruth()", "nav_r_km"):
        assert value in api  # PRESETS, SCENARIO_KEYS, MODELS, ERROR_KEYS as value tables
    keys = (site / "scenario-file" / "index.html").read_text(encoding="utf-8")
    for key in ("u_max_km_s2", "allow_subsurface_perigee", "mu_km3_s2", "thesis-lqrnn"):
        assert key in keys


class _ApiObjects(HTMLParser):
    """Each object mkdocstrings renders (`div.doc-object`) with the text of its own body: what
    its `div.doc-contents` holds outside its members, its signature and its "Bases:" line."""

    VOID = {"br", "img", "hr", "meta", "link", "input", "wbr"}

    def __init__(self):
        super().__init__()
        self.stack, self.objects, self.open = [], [], []

    def handle_starttag(self, tag, attrs):
        if tag in self.VOID:
            return
        attrs = dict(attrs)
        classes = (attrs.get("class") or "").split()
        role = next((r for r in ("doc-object", "doc-contents", "doc-children", "doc-signature",
                                 "doc-class-bases", "doc-heading") if r in classes), None)
        if role == "doc-object":
            self.objects.append({"id": None, "text": ""})
            self.open.append(self.objects[-1])
        if role == "doc-heading" and self.open and self.open[-1]["id"] is None:
            self.open[-1]["id"] = attrs.get("id")
        self.stack.append((tag, role))

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        while self.stack:
            t, role = self.stack.pop()
            if role == "doc-object":
                self.open.pop()
            if t == tag:
                break

    def handle_data(self, data):
        roles = [r for _, r in self.stack if r]
        if "doc-object" not in roles:
            return
        inner = roles[len(roles) - roles[::-1].index("doc-object"):]
        if inner[:1] == ["doc-contents"] and len(inner) == 1:
            self.open[-1]["text"] += data


def _empty_members(html: str) -> list[str]:
    """The API objects whose body has no text of their own (no docstring)."""
    parser = _ApiObjects()
    parser.feed(html)
    return [o["id"] for o in parser.objects
            if not re.sub(r"Bases:\s*[\w., ]*", "", o["text"]).strip()]


def _schema() -> dict:
    return json.loads((DOCS / "scenario.schema.json").read_text(encoding="utf-8"))


def _example_toml() -> str:
    page = (DOCS / "scenario-file.md").read_text(encoding="utf-8")
    return re.search(r"```toml\n(.*?)```", page, re.S).group(1)


@pytest.mark.parametrize("name", list(sj.PRESETS))
def test_schema_accepts_every_preset(name):
    doc = tomllib.loads(sj.scenario_to_toml(sj.get_scenario(name)))
    jsonschema.validate(doc, _schema())


def test_schema_accepts_the_documented_example_and_refuses_bad_files():
    text = _example_toml()
    doc = tomllib.loads(text)
    jsonschema.validate(doc, _schema())
    sj.scenario_from_mapping(doc)  # the reader takes it too
    for bad in ({**doc, "extra": 1}, {**doc, "chief": {**doc["chief"], "e": 1.0}},
                {**doc, "transfer": {"tf_s": 2000.0}},
                {**doc, "limits": {"u_max_km_s2": 1e-6, "norm": "cube"}}):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, _schema())
        with pytest.raises(sj.ScenarioError):
            sj.scenario_from_mapping(bad)


THESIS_LABEL = (re.compile(r"\beqs?\.\s+([A-Za-z][A-Za-z0-9_]*)"),
                re.compile(r"\bthesis\s+([A-Z][A-Z0-9_]{3,})\b"),
                re.compile(r"\blabels?\s+([A-Za-z][A-Za-z0-9_:]*)"))


def test_every_thesis_label_the_code_cites_is_on_a_docs_page():
    """A reader of the method pages finds each thesis equation and table label that a docstring
    cites (labels are the thesis' LaTeX labels: names with a capital, a digit, '_' or ':')."""
    labels = set()
    for path in _sources():
        for text in _texts(path):
            for pattern in THESIS_LABEL:
                labels |= {m for m in pattern.findall(text) if re.search(r"[A-Z0-9_:]", m)}
    docs = " ".join(p.read_text(encoding="utf-8") for p in DOCS.rglob("*.md"))
    assert len(labels) > 20
    missing = sorted(label for label in labels if label not in docs)
    assert not missing, f"thesis labels cited in sff_jax/ but on no docs page: {missing}"
