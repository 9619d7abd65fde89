"""MkDocs hooks: the pages built from the code, and the checks that keep the docs in step with it.

- `scenario-file.md`: the markers `<!-- scenario-keys -->` and `<!-- presets -->` become the key
  table and the preset table. Which keys a section has and which are required come from the
  reader's own key lists (`sff_jax._scenario.toml_file`), defaults from the `Scenario`
  dataclasses, units from the sweep axes, "sweep"/"grad" from `sff_jax._batch.sweep.AXES` and
  `sff_jax.SCENARIO_KEYS`; the presets from `sff_jax.PRESETS`. The wording of each key's
  meaning and rule is `KEY_TEXT` below: a key the reader accepts without an entry there (or an
  entry for a key it does not accept) fails the build.
- `scenario.schema.json`: the JSON Schema of the same table. The copy in `docs/` (which
  editors point at) must equal the generated one, or the build fails; `python docs/hooks.py`
  rewrites it.
- `cli.md`: the marker `<!-- cli-help -->` becomes the `--help` of `sff-jax` and of every
  subcommand, from the parser itself (`sff_jax._cli.main.build_parser`).
- `api.md`: must document every name of `sff_jax.__all__` (one `::: sff_jax.NAME` each). A
  constant whose source is an expression rather than its value (`SCENARIO_KEYS`, `PRESETS`,
  `MODELS`, `ERROR_KEYS`) is rendered with `show_attribute_values: false`, and the marker
  `<!-- value: NAME -->` below it becomes a table of its actual value (`api_value`).
- The notebooks in `notebooks/` are added to the site as they are stored (mkdocs-jupyter
  renders them; nothing is executed).
"""

import argparse
import dataclasses
import functools
import json
import logging
import os
import re
import sys
from pathlib import Path

from markdown.extensions import Extension
from markdown.preprocessors import Preprocessor
from mkdocs.plugins import event_priority

ROOT = Path(__file__).resolve().parents[1]
SCHEMA_FILE = ROOT / "docs" / "scenario.schema.json"
log = logging.getLogger("mkdocs.hooks.sff_jax")

# Meaning and rule of every scenario-file key, in the reader's words: (type, meaning, rule,
# JSON Schema constraints). Units and defaults come from the code (see the module docstring).
_NUMBER = "a finite number"
_ORBIT = {
    "rho_km": ("number", "size ρ of the relative orbit", "≥ 0", {"minimum": 0}),
    "theta_deg": ("number", "phase θ: φ = ωt + θ", _NUMBER, {}),
    "a_km": ("number", "radial offset a (drifts along-track at −1.5ωa)", _NUMBER, {}),
    "b_km": ("number", "along-track offset b", _NUMBER, {}),
    "m": ("number", "cross-track amplitude in phase with x: z = mρ sin φ + 2nρ cos φ",
          _NUMBER, {}),
    "n": ("number", "cross-track amplitude in quadrature with x (see m)", _NUMBER, {}),
}
def _error_keys() -> dict:
    """`[errors]`: each key and its meaning without the unit (the table has a unit column)."""
    from sff_jax._scenario.scenario import ERROR_KEYS

    return {k: v.rsplit(", ", 1)[0] if k.endswith(("_km", "_km_s", "_deg", "_km_s2")) else v
            for k, v in ERROR_KEYS.items()}


KEY_TEXT = {
    "name": ("string", "the scenario's name (default: the file name without .toml)",
             "a string", {}),
    "notes": ("string", "free text", "a string", {}),
    "chief.a_km": ("number", "semi-major axis of the chief's osculating orbit at t = 0",
                   "> 0; perigee a(1 − e) ≥ R_E = 6378.137 km unless "
                   "`allow_subsurface_perigee`", {"exclusiveMinimum": 0}),
    "chief.e": ("number", "eccentricity", "0 ≤ e < 1", {"minimum": 0, "exclusiveMaximum": 1}),
    "chief.i_deg": ("number", "inclination", _NUMBER, {}),
    "chief.raan_deg": ("number", "right ascension of the ascending node Ω", _NUMBER, {}),
    "chief.argp_deg": ("number", "argument of perigee ω", _NUMBER, {}),
    "chief.nu0_deg": ("number", "true anomaly ν₀ at t = 0", _NUMBER, {}),
    "chief.allow_subsurface_perigee": (
        "boolean", "accept a chief (or `[plant]` chief) whose perigee is below the Earth's "
        "surface (the thesis' chapter-8 plant: erratum 9 of the conventions)",
        "true or false", {}),
    **{f"deputy.{which}.{key}": (kind, f"{what} ({which} relative orbit)", rule, schema)
       for which in ("initial", "final") for key, (kind, what, rule, schema) in _ORBIT.items()},
    "transfer.tf_s": ("number", "transfer time t_f", "> 0; t_f/Δt a whole number ≥ 1",
                      {"exclusiveMinimum": 0}),
    "transfer.dt_s": ("number", "control step Δt (zero-order hold); N = t_f/Δt steps",
                      "> 0", {"exclusiveMinimum": 0}),
    "model.j2": ("boolean", "J2 (1.08263e-3) on for the plant and the J2-aware models",
                 "true or false", {}),
    "model.mu_km3_s2": ("number", "gravitational parameter μ", "> 0", {"exclusiveMinimum": 0}),
    "weights.q": ("number", "state weight: Q = q·I₆", "≥ 0", {"minimum": 0}),
    "weights.r": ("number", "control weight: R = r·I₃", "> 0", {"exclusiveMinimum": 0}),
    "plant.a_km": ("number", "the real plant's chief semi-major axis (default: `chief.a_km`)",
                   "as `chief.a_km`", {"exclusiveMinimum": 0}),
    "plant.e": ("number", "the real plant's chief eccentricity (default: `chief.e`)",
                "as `chief.e`", {"minimum": 0, "exclusiveMaximum": 1}),
    "plant.j2": ("boolean", "J2 on the real plant (default: `model.j2`)", "true or false", {}),
    "limits.u_max_km_s2": ("number", "largest control acceleration u_max", "> 0",
                           {"exclusiveMinimum": 0}),
    "limits.norm": ("string", "`\"box\"`: |u_i| ≤ u_max on each Hill axis; `\"ball\"`: "
                    "|u| ≤ u_max", "one of the two", {}),
    "objective.cost": ("string", "what MPSP and G-MPSP minimise: `\"energy\"`, ½Σ r·Δt|U_k|²; "
                       "`\"fuel\"`, the Δv Σ Δt|U_k| ([fuel](fuel.md))", "one of the two", {}),
    "objective.norm": ("string", "the fuel cost's norm: `\"ball\"`, |U|₂ (one steerable "
                       "thruster); `\"box\"`, |U|₁ (a thruster pair per Hill axis); default the "
                       "`[limits]` norm, else `\"ball\"`", "one of the two; the limit's if "
                       "both are given", {}),
    **{f"errors.{key}": ("number", f"{what} ([guidance](guidance.md#error-models))", "≥ 0",
                         {"minimum": 0})
       for key, what in _error_keys().items()},
}
_UNITS = {"km": "km", "deg": "deg", "km3/s2": "km³/s²", "km/s2": "km/s²", "s": "s", "": ""}


def _sections():
    """[(section, [(key, required)])] of the scenario file, as the reader checks them."""
    from sff_jax._scenario import toml_file as t

    def keys(required, optional=()):
        return [(k, True) for k in required] + [(k, False) for k in optional]

    return [
        ("", keys((), ("name", "notes"))),
        ("chief", keys(t._CHIEF_KEYS, t._CHIEF_OPTIONAL)),
        ("deputy.initial", keys(t._ORBIT_KEYS)),
        ("deputy.final", keys(t._ORBIT_KEYS)),
        ("transfer", keys(t._TRANSFER_KEYS)),
        ("model", keys((), t._MODEL_OPTIONAL)),
        ("weights", keys((), t._WEIGHTS_OPTIONAL)),
        ("plant", keys((), t._PLANT_OPTIONAL)),
        ("limits", keys(t._LIMITS_KEYS, t._LIMITS_OPTIONAL)),
        ("errors", keys((), tuple(t.ERROR_KEYS))),
        ("objective", keys((), t._OBJECTIVE_OPTIONAL)),
    ]


_REQUIRED_SECTIONS = ("chief", "deputy", "transfer")


def _top_level_check():
    """The sections above must be the reader's top-level keys."""
    from sff_jax._scenario import toml_file as t

    ours = {s.split(".")[0] for s, _ in _sections() if s} | {"name", "notes"}
    if ours != set(t._TOP_LEVEL):
        log.warning("docs/hooks.py: the scenario file's top-level keys are %s, the docs list %s",
                    sorted(t._TOP_LEVEL), sorted(ours))


def _default(path: str):
    """The value a key takes when it is left out (None: required, or no fixed default)."""
    from sff_jax._scenario.scenario import Limits, Scenario

    fields = {f.name: f for f in dataclasses.fields(Scenario)}
    field = {"model.j2": "j2", "model.mu_km3_s2": "mu_km3_s2", "weights.q": "q_weight",
             "weights.r": "r_weight", "chief.allow_subsurface_perigee":
             "allow_subsurface_perigee"}.get(path)
    if field is not None:
        return fields[field].default
    if path == "limits.norm":
        return {f.name: f for f in dataclasses.fields(Limits)}["norm"].default
    if path == "objective.cost":
        return "energy"
    if path.startswith("errors."):
        return 0.0
    return None


def _unit(path: str) -> str:
    from sff_jax._batch.sweep import AXES

    if path in AXES:
        return _UNITS[AXES[path].unit]
    for suffix, unit in (("_km3_s2", "km³/s²"), ("_km_s2", "km/s²"), ("_km_s", "km/s"),
                         ("_km", "km"), ("_deg", "deg"), ("_s", "s")):
        if path.endswith(suffix):
            return unit
    return ""


@functools.cache
def key_rows() -> list[dict]:
    """One record per scenario-file key, in file order."""
    from sff_jax._batch.sweep import AXES
    from sff_jax._scenario.keys import SCENARIO_KEYS

    rows = []
    for section, keys in _sections():
        for key, required in keys:
            path = f"{section}.{key}" if section else key
            if path not in KEY_TEXT:
                log.warning("docs/hooks.py: scenario key %s has no entry in KEY_TEXT", path)
                continue
            kind, meaning, rule, schema = KEY_TEXT[path]
            rows.append(dict(section=section, key=key, path=path, required=required, kind=kind,
                             meaning=meaning, rule=rule, schema=schema, unit=_unit(path),
                             default=_default(path), sweep=path in AXES,
                             grad=path in SCENARIO_KEYS))
    known = {r["path"] for r in rows}
    for path in sorted(set(KEY_TEXT) - known):
        log.warning("docs/hooks.py: KEY_TEXT describes %s, which the scenario reader does not "
                    "accept", path)
    return rows


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float) and value.is_integer() and abs(value) >= 1e6:
        return f"{value:.0e}".replace("e+0", "e").replace("e+", "e")  # 1e9, as one writes it
    return repr(value)


def key_table() -> str:
    """The Markdown key table of scenario-file.md."""
    out = []
    for section, _ in _sections():
        rows = [r for r in key_rows() if r["section"] == section]
        title = f"`[{section}]`" if section else "Top level"
        if section in ("model", "weights", "plant"):
            title += " (optional section)"
        elif section == "errors":
            title += " (optional section: the errors a guided flight is flown under)"
        elif section == "limits":
            title += " (optional section; `u_max_km_s2` required in it)"
        elif section == "objective":
            title += " (optional section: energy by default)"
        out += [f"### {title}", "", "| key | meaning | unit | required / default | rule | "
                "sweep axis | gradient key |", "|---|---|---|---|---|---|---|"]
        for r in rows:
            if r["required"]:
                need = "required"
            elif r["default"] is not None:
                need = f"default `{_toml(r['default'])}`"
            else:
                need = "optional"
            rule, meaning = (r[k].replace("|", "\\|") for k in ("rule", "meaning"))
            out.append(f"| `{r['key']}` | {meaning} | {r['unit'] or '—'} | {need} | {rule} |"
                       f" {'yes' if r['sweep'] else '—'} | "
                       f"{'yes' if r['grad'] else '—'} |")
        out.append("")
    return "\n".join(out)


def _schema_property(r: dict) -> dict:
    unit = f" [{r['unit']}]" if r["unit"] else ""
    prop = {"type": r["kind"], "description": f"{r['meaning']}{unit}; {r['rule']}"
            .replace("`", "")}
    if r["path"] == "limits.norm":
        from sff_jax._scenario.scenario import LIMIT_NORMS

        prop["enum"] = list(LIMIT_NORMS)
    if r["path"] in ("objective.cost", "objective.norm"):
        from sff_jax._scenario.scenario import OBJECTIVE_COSTS, OBJECTIVE_NORMS

        prop["enum"] = list(OBJECTIVE_COSTS if r["path"].endswith("cost") else OBJECTIVE_NORMS)
    prop.update(r["schema"])
    if r["default"] is not None:
        prop["default"] = r["default"]
    return prop


def scenario_schema() -> dict:
    """The JSON Schema (draft 2020-12) of a scenario file, parsed from TOML."""
    rows = key_rows()

    def section(name: str) -> dict:
        mine = [r for r in rows if r["section"] == name]
        return {"type": "object", "additionalProperties": False,
                "required": [r["key"] for r in mine if r["required"]],
                "properties": {r["key"]: _schema_property(r) for r in mine}}

    top = {r["key"]: _schema_property(r) for r in rows if r["section"] == ""}
    sections = {name: section(name) for name, _ in _sections() if name and "." not in name}
    sections["deputy"] = {
        "type": "object", "additionalProperties": False, "required": ["initial", "final"],
        "properties": {"initial": section("deputy.initial"), "final": section("deputy.final")}}
    properties = {**top}
    for name in ("chief", "deputy", "transfer", "model", "weights", "plant", "limits", "errors",
                 "objective"):
        properties[name] = sections[name]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "sff_jax scenario file",
        "description": "A transfer for sff-jax (--scenario-file): chief elements at t = 0, "
                       "the deputy's initial and final relative orbits, t_f and Δt, optional "
                       "model, weights, real plant, control limits and the errors of a "
                       "guided flight. Checked beyond this "
                       "schema: t_f/Δt a whole number ≥ 1, the chief's perigee above R_E "
                       "(unless chief.allow_subsurface_perigee), every number finite.",
        "type": "object",
        "additionalProperties": False,
        "required": list(_REQUIRED_SECTIONS),
        "properties": properties,
    }


def schema_text() -> str:
    return json.dumps(scenario_schema(), indent=2, ensure_ascii=False) + "\n"


def preset_table() -> str:
    """The Markdown preset table of scenario-file.md."""
    from sff_jax import PRESETS

    def orbit(o) -> str:
        values = (o.rho_km, o.theta_deg, o.a_km, o.b_km, o.m, o.n)
        return "(" + ", ".join(f"{v:.10g}" for v in values) + ")"

    out = ["| name | chief a [km], e, i [deg] | deputy (ρ, θ, a, b, m, n), initial → final | "
           "t_f, Δt [s] | μ [km³/s²] | J2 | real plant | what it is |",
           "|---|---|---|---|---|---|---|---|"]
    for s in PRESETS.values():
        c = s.chief
        plant = "—"
        if s.plant is not None:
            p = s.plant_chief
            plant = f"a = {p.a_km:.10g} km, e = {p.e:.10g}, J2 {'on' if s.plant_j2 else 'off'}"
        out.append(f"| `{s.name}` | {c.a_km:.10g}, {c.e:.10g}, {c.i_deg:.10g} | "
                   f"{orbit(s.initial)} → {orbit(s.final)} | {s.tf_s:.10g}, {s.dt_s:.10g} | "
                   f"{s.mu_km3_s2:.10g} | {'on' if s.j2 else 'off'} | {plant} | {s.notes} |")
    return "\n".join(out)


def api_value(name: str) -> str:
    """The value of the public constant `sff_jax.NAME` as a Markdown table (api.md)."""
    import sff_jax

    if name == "SCENARIO_KEYS":
        out = ["| key | unit | meaning |", "|---|---|---|"]
        for key in sff_jax.SCENARIO_KEYS:
            meaning = KEY_TEXT[key][1].replace("|", "\\|") if key in KEY_TEXT else ""
            out.append(f"| `{key}` | {_unit(key) or '—'} | {meaning} |")
        return "\n".join(out)
    if name == "PRESETS":
        out = ["| name | what it is |", "|---|---|"]
        out += [f"| `{key}` | {s.notes.replace('|', chr(92) + '|')} |"
                for key, s in sff_jax.PRESETS.items()]
        return "\n".join(out + ["", "Their chiefs, deputies, timing and plants: "
                                "[scenario file, presets](scenario-file.md#presets)."])
    if name == "MODELS":
        out = ["| key | value | state | what it is |", "|---|---|---|---|"]
        out += [f"| `{key}` | `{type(m).__name__}()` | {m.state_dim} | {m.description} |"
                for key, m in sff_jax.MODELS.items()]
        return "\n".join(out)
    if name == "ERROR_KEYS":
        out = ["| key | value: what its 1σ is |", "|---|---|"]
        out += [f"| `{key}` | {text} |" for key, text in sff_jax.ERROR_KEYS.items()]
        return "\n".join(out)
    log.warning("docs/api.md: no value table for %s (docs/hooks.py, api_value)", name)
    return ""


def cli_reference() -> str:
    """`--help` of `sff-jax` and of every subcommand, as rendered text blocks."""
    from sff_jax._cli.main import build_parser

    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"  # argparse wraps to the terminal: fix the width
    try:
        parser = build_parser()
        out = ["### `sff-jax`", "", "```text", parser.format_help().rstrip(), "```", ""]
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        for name, command in sub.choices.items():
            out += [f"### `sff-jax {name}`", "", "```text", command.format_help().rstrip(),
                    "```", ""]
    finally:
        if saved is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = saved
    return "\n".join(out)


def _check_api(markdown: str) -> None:
    import sff_jax

    documented = set(re.findall(r"^::: sff_jax\.(\w+)\s*$", markdown, re.M))
    missing = [n for n in sff_jax.__all__ if n not in documented and n != "__version__"]
    extra = sorted(documented - set(sff_jax.__all__))
    if missing:
        log.warning("docs/api.md does not document %s (sff_jax.__all__)", ", ".join(missing))
    if extra:
        log.warning("docs/api.md documents %s, which sff_jax.__all__ does not list",
                    ", ".join(extra))


class _ListsAfterText(Extension):
    """The docstrings write a list straight under its lead-in ("**Arguments:**" then
    "- `params`: ..."); Markdown starts a list only after a blank line, so one is inserted
    there. Runs after fenced code is set aside, and leaves indented code alone."""

    ITEM = re.compile(r" {0,3}([-*+]|\d+\.) \S")

    class _Pre(Preprocessor):
        def run(self, lines):
            out, in_list = [], False
            for line in lines:
                item = bool(_ListsAfterText.ITEM.match(line))
                if item and not in_list and out and out[-1].strip():
                    out.append("")
                if not line.strip() or (not item and not line.startswith((" ", "\t"))):
                    in_list = False
                if item:
                    in_list = True
                out.append(line)
            return out

    def extendMarkdown(self, md):  # noqa: N802 (Python-Markdown's name)
        md.preprocessors.register(self._Pre(md), "sff_jax_lists_after_text", 15)


# --- MkDocs events ------------------------------------------------------------------------

@event_priority(100)  # before mkdocstrings reads the Markdown extensions for the docstrings
def on_config(config):
    config.markdown_extensions.append(_ListsAfterText())
    sys.path.insert(0, str(ROOT))
    _top_level_check()
    stored = json.loads(SCHEMA_FILE.read_text(encoding="utf-8")) if SCHEMA_FILE.exists() else None
    if stored != scenario_schema():
        log.warning("docs/scenario.schema.json is not the schema of the scenario reader: run "
                    "`python docs/hooks.py` to rewrite it")
    return config


@event_priority(50)  # before mkdocs-jupyter's on_files, which wraps the notebooks
def on_files(files, config):
    """Add the stored notebooks as pages (mkdocs-jupyter renders them without running)."""
    from mkdocs.structure.files import File

    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        files.append(File(f"notebooks/{path.name}", str(ROOT), config["site_dir"],
                          config["use_directory_urls"]))
    return files


def on_post_build(config):
    """The site serves the schema generated from the reader (equal to the stored copy when the
    check in `on_config` passed)."""
    (Path(config["site_dir"]) / SCHEMA_FILE.name).write_text(schema_text(), encoding="utf-8")


def on_page_markdown(markdown, page, config, files):
    src = page.file.src_uri
    if src == "scenario-file.md":
        markdown = markdown.replace("<!-- scenario-keys -->", key_table())
        markdown = markdown.replace("<!-- presets -->", preset_table())
    elif src == "cli.md":
        markdown = markdown.replace("<!-- cli-help -->", cli_reference())
    elif src == "api.md":
        _check_api(markdown)
        markdown = re.sub(r"<!-- value: (\w+) -->", lambda m: api_value(m.group(1)), markdown)
    return markdown


if __name__ == "__main__":
    SCHEMA_FILE.write_text(schema_text(), encoding="utf-8")
    print(f"wrote {SCHEMA_FILE.relative_to(ROOT)}")
