"""Scenario files (TOML; docs/scenario-file.md): read, check every key, build a `Scenario`; and
write one."""

import math
import tomllib
from pathlib import Path

from sff_jax._scenario.scenario import (
    ERROR_KEYS,
    ChiefElements,
    Errors,
    Limits,
    Objective,
    PlantOverride,
    RelativeOrbit,
    Scenario,
    ScenarioError,
)

_CHIEF_KEYS = ("a_km", "e", "i_deg", "raan_deg", "argp_deg", "nu0_deg")
_CHIEF_OPTIONAL = ("allow_subsurface_perigee",)
_ORBIT_KEYS = ("rho_km", "theta_deg", "a_km", "b_km", "m", "n")
_TRANSFER_KEYS = ("tf_s", "dt_s")
_MODEL_OPTIONAL = ("j2", "mu_km3_s2")
_WEIGHTS_OPTIONAL = ("q", "r")
_PLANT_OPTIONAL = ("a_km", "e", "j2")
_LIMITS_KEYS = ("u_max_km_s2",)
_LIMITS_OPTIONAL = ("norm",)
_OBJECTIVE_OPTIONAL = ("cost", "norm")
_TOP_LEVEL = ("chief", "deputy", "transfer", "model", "weights", "plant", "limits", "errors",
              "objective", "name", "notes")


def _table(doc: dict, key: str, path: str, required: bool = True) -> dict:
    if key not in doc:
        if required:
            raise ScenarioError(f"{path}: missing section (required)")
        return {}
    value = doc[key]
    if not isinstance(value, dict):
        raise ScenarioError(f"{path} = {value!r}: must be a section ([{path}])")
    return value


def _keys(table: dict, path: str, required: tuple[str, ...], optional: tuple[str, ...] = ()):
    for key in table:
        if key not in required + optional:
            allowed = ", ".join(required + optional)
            raise ScenarioError(f"{path}.{key}: unknown key (allowed in [{path}]: {allowed})")
    for key in required:
        if key not in table:
            raise ScenarioError(f"{path}.{key}: missing key (required)")


def scenario_from_mapping(doc: dict, name: str = "custom") -> Scenario:
    """Build a `Scenario` from a parsed scenario document (the TOML layout of
    docs/scenario-file.md).

    Raises `ScenarioError` naming the first bad key: unknown, missing, wrong type, NaN or out of
    range.
    """
    for key in doc:
        if key not in _TOP_LEVEL:
            raise ScenarioError(f"{key}: unknown key (allowed at top level: "
                                f"{', '.join(_TOP_LEVEL)})")
    chief = _table(doc, "chief", "chief")
    _keys(chief, "chief", _CHIEF_KEYS, _CHIEF_OPTIONAL)
    deputy = _table(doc, "deputy", "deputy")
    _keys(deputy, "deputy", (), ("initial", "final"))
    orbits = {}
    for which in ("initial", "final"):
        table = _table(deputy, which, f"deputy.{which}")
        _keys(table, f"deputy.{which}", _ORBIT_KEYS)
        orbits[which] = RelativeOrbit(**{k: table[k] for k in _ORBIT_KEYS})
    transfer = _table(doc, "transfer", "transfer")
    _keys(transfer, "transfer", _TRANSFER_KEYS)
    model = _table(doc, "model", "model", required=False)
    _keys(model, "model", (), _MODEL_OPTIONAL)
    weights = _table(doc, "weights", "weights", required=False)
    _keys(weights, "weights", (), _WEIGHTS_OPTIONAL)
    plant = None
    if "plant" in doc:
        plant_table = _table(doc, "plant", "plant")
        _keys(plant_table, "plant", (), _PLANT_OPTIONAL)
        plant = PlantOverride(**plant_table)
    limits = None
    if "limits" in doc:
        limits_table = _table(doc, "limits", "limits")
        _keys(limits_table, "limits", _LIMITS_KEYS, _LIMITS_OPTIONAL)
        limits = Limits(**limits_table)
    errors = None
    if "errors" in doc:
        errors_table = _table(doc, "errors", "errors")
        _keys(errors_table, "errors", (), tuple(ERROR_KEYS))
        errors = Errors(**errors_table)
    objective = Objective()
    if "objective" in doc:
        objective_table = _table(doc, "objective", "objective")
        _keys(objective_table, "objective", (), _OBJECTIVE_OPTIONAL)
        for key, value in objective_table.items():
            if not isinstance(value, str):
                raise ScenarioError(f"objective.{key} = {value!r}: must be a string")
        objective = Objective(**objective_table)
    for key in ("name", "notes"):
        if key in doc and not isinstance(doc[key], str):
            raise ScenarioError(f"{key} = {doc[key]!r}: must be a string")
    defaults = Scenario.__dataclass_fields__
    return Scenario(
        chief=ChiefElements(**{k: chief[k] for k in _CHIEF_KEYS}),
        initial=orbits["initial"], final=orbits["final"],
        tf_s=transfer["tf_s"], dt_s=transfer["dt_s"],
        j2=model.get("j2", defaults["j2"].default),
        mu_km3_s2=model.get("mu_km3_s2", defaults["mu_km3_s2"].default),
        q_weight=weights.get("q", defaults["q_weight"].default),
        r_weight=weights.get("r", defaults["r_weight"].default),
        plant=plant, limits=limits, errors=errors, objective=objective,
        allow_subsurface_perigee=chief.get("allow_subsurface_perigee", False),
        name=doc.get("name", name), notes=doc.get("notes", ""),
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file (docs/scenario-file.md; UTF-8, a leading byte-order mark
    allowed). Raises `ScenarioError` with the file and key named."""
    if not str(path).strip():
        raise ScenarioError("scenario file name is empty (an unset shell variable?)")
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read scenario file ({err.strerror})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[:err.start].count(b"\n") + 1
        raise ScenarioError(f"{path}: not UTF-8 text (byte 0x{data[err.start]:02x} on line "
                            f"{line}); TOML files must be UTF-8") from None
    # One leading byte-order mark (what some Windows editors write) is read as the UTF-8
    # signature it is: TOML 1.0 asks for "a valid UTF-8 encoded Unicode document", which a
    # BOM'd file is, and most TOML readers skip it; tomllib does not, so it is removed here.
    text = text.removeprefix("\ufeff")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        bom = ""
        if "\ufeff" in text:
            line = text[:text.index("\ufeff")].count("\n") + 1
            bom = (f"; line {line} holds a byte-order mark (U+FEFF, bytes EF BB BF), which "
                   "TOML allows only as the file's first character: remove it")
        raise ScenarioError(f"{path}: not valid TOML ({err}{bom})") from None
    except ValueError as err:  # e.g. an integer past Python's int-string conversion limit
        raise ScenarioError(f"{path}: not a readable TOML value ({err})") from None
    try:
        return scenario_from_mapping(doc, name=path.stem)
    except ScenarioError as err:
        raise ScenarioError(f"{path}: {err}") from None


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return repr(float(value))


def scenario_to_toml(scenario: Scenario) -> str:
    """The scenario as a TOML document that `load_scenario` reads back to an equal scenario."""
    s = scenario
    lines = [f"name = {_toml_value(s.name)}", f"notes = {_toml_value(s.notes)}", "", "[chief]"]
    for key in _CHIEF_KEYS:
        lines.append(f"{key} = {_toml_value(getattr(s.chief, key))}")
    if s.allow_subsurface_perigee:
        lines.append("allow_subsurface_perigee = true")
    for which, orbit in (("initial", s.initial), ("final", s.final)):
        lines += ["", f"[deputy.{which}]"]
        lines += [f"{key} = {_toml_value(getattr(orbit, key))}" for key in _ORBIT_KEYS]
    lines += ["", "[transfer]", f"tf_s = {_toml_value(s.tf_s)}", f"dt_s = {_toml_value(s.dt_s)}",
              "", "[model]", f"j2 = {_toml_value(s.j2)}",
              f"mu_km3_s2 = {_toml_value(s.mu_km3_s2)}",
              "", "[weights]", f"q = {_toml_value(s.q_weight)}", f"r = {_toml_value(s.r_weight)}"]
    if s.plant is not None:
        lines += ["", "[plant]"]
        for key in _PLANT_OPTIONAL:
            value = getattr(s.plant, key)
            if value is not None:
                lines.append(f"{key} = {_toml_value(value)}")
    if s.limits is not None:
        lines += ["", "[limits]", f"u_max_km_s2 = {_toml_value(s.limits.u_max_km_s2)}",
                  f"norm = {_toml_value(s.limits.norm)}"]
    if s.errors is not None:
        lines += ["", "[errors]"]
        lines += [f"{key} = {_toml_value(getattr(s.errors, key))}" for key in ERROR_KEYS]
    if s.objective != Objective():
        lines += ["", "[objective]", f"cost = {_toml_value(s.objective.cost)}"]
        if s.objective.norm is not None:
            lines.append(f"norm = {_toml_value(s.objective.norm)}")
    return "\n".join(lines) + "\n"
