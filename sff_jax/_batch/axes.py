"""The keys a sweep can vary: the registry of sweep axes, and their short CLI aliases.

Without JAX, so that `sff-jax sweep --help` lists the keys from this registry (not from a hand
list) without importing it; `sff_jax._batch.sweep` builds tables and solves them over these axes.
"""

import dataclasses
import re

from sff_jax._batch.sweep_dir import SweepError


@dataclasses.dataclass(frozen=True)
class AxisSpec:
    """One sweep axis: the scenario-file key that names it everywhere (the `--axis` key and the
    Parquet column), its unit, and the `Scenario` attribute it sets (`section`: chief, initial,
    final, plant, or None for a top-level field)."""

    key: str
    unit: str
    section: str | None
    field: str

    @property
    def column(self) -> str:
        return self.key


_ORBIT_UNITS = {"rho_km": "km", "theta_deg": "deg", "a_km": "km", "b_km": "km", "m": "",
                "n": ""}
AXES: dict[str, AxisSpec] = {a.key: a for a in (
    *(AxisSpec(f"chief.{f}", u, "chief", f) for f, u in (
        ("a_km", "km"), ("e", ""), ("i_deg", "deg"), ("raan_deg", "deg"), ("argp_deg", "deg"),
        ("nu0_deg", "deg"))),
    *(AxisSpec(f"deputy.initial.{f}", u, "initial", f) for f, u in _ORBIT_UNITS.items()),
    *(AxisSpec(f"deputy.final.{f}", u, "final", f) for f, u in _ORBIT_UNITS.items()),
    AxisSpec("plant.a_km", "km", "plant", "a_km"),
    AxisSpec("plant.e", "", "plant", "e"),
    AxisSpec("weights.q", "", None, "q_weight"),
    AxisSpec("weights.r", "", None, "r_weight"),
    AxisSpec("model.mu_km3_s2", "km3/s2", None, "mu_km3_s2"),
    AxisSpec("limits.u_max_km_s2", "km/s2", "limits", "u_max_km_s2"),
)}
"""Every numeric scenario-file key a sweep can vary (`--axis KEY=SPEC`): the chief's elements,
both relative orbits, the real plant's chief a and e (the `[plant]` section: model
uncertainty, chapter 8), the weights, μ and the control limit (a base scenario without a
`[limits]` section gets one with the default norm, "box"). (`transfer.*` would change the
grid size N, which one compiled sweep cannot; J2 on/off is `--j2`.)"""

AXIS_ALIASES = {"e": "chief.e", "rho_f": "deputy.final.rho_km",
                "theta0": "deputy.initial.theta_deg", "a_km": "chief.a_km",
                "i_deg": "chief.i_deg", "theta_f": "deputy.final.theta_deg",
                "plant_a": "plant.a_km", "plant_e": "plant.e"}
"""The short CLI flags (`--e`, `--rho-f`, …) and the keys they stand for."""
J2_COLUMN = "model.j2"


def axis_key(name: str) -> str:
    """The scenario key of an axis given by key or by its short alias."""
    key = AXIS_ALIASES.get(name, name)
    if key not in AXES:
        raise SweepError(f"unknown axis {name!r}: axes are the scenario keys "
                         f"{', '.join(AXES)} (aliases {', '.join(AXIS_ALIASES)})")
    return key


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_GRID = re.compile(rf"^\s*({_NUM})\s*:\s*({_NUM})\s*:\s*(\d+)\s*$")
_DIST = re.compile(rf"^\s*(uniform|normal)\s*\(\s*({_NUM})\s*,\s*({_NUM})\s*\)\s*$")
_VALUE = re.compile(rf"^\s*({_NUM})\s*$")
"""An axis spec's forms: a grid START:STOP:COUNT, a distribution, one value."""


def canonical_spec(spec: str) -> str:
    """An axis spec in one spelling: its numbers as floats (`0.20` and `.2` are `0.2`), no
    spaces; a spec of none of the forms is returned as it is."""
    if m := _GRID.match(spec):
        return f"{float(m[1])!r}:{float(m[2])!r}:{int(m[3])}"
    if m := _DIST.match(spec):
        return f"{m[1]}({float(m[2])!r},{float(m[3])!r})"
    if m := _VALUE.match(spec):
        return repr(float(m[1]))
    return spec


def canonical_identity(identity: dict) -> dict:
    """A sweep identity (`sweep_dir.sweep_identity`) with its `inputs` resolved: the axes by
    their keys (a short flag's alias is its key), in registry order, each spec in one spelling
    (`canonical_spec`), and no seed when nothing is drawn (`samples` None: the seed changes no
    row). Two identities that differ only in how the same sweep was spelled are then equal."""
    inputs = dict(identity.get("inputs") or {})
    axes = inputs.get("axes")
    if isinstance(axes, dict):
        given = {axis_key(str(name)): canonical_spec(str(spec)) for name, spec in axes.items()}
        inputs["axes"] = {key: given[key] for key in AXES if key in given}
    if inputs.get("samples") is None and "seed" in inputs:
        inputs["seed"] = None
    return {**identity, "inputs": inputs}
