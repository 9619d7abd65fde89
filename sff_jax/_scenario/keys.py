"""Scenario-file keys as differentiable inputs: `ScenarioParams` as a function of key values.

A key is a scenario-file key with its section (docs/scenario-file.md), e.g. `chief.e`,
`deputy.final.rho_km`, `transfer.tf_s`, `model.mu_km3_s2`; its value is in the key's own unit
(degrees for `*_deg`), so a derivative with respect to it is per that unit. Chief keys move the
real plant's chief too, except where the scenario's `[plant]` section overrides the field.
`transfer.tf_s` keeps N = t_f/Δt fixed and changes Δt; `model.j2` is the J2 coefficient (0 when
J2 is off).
"""

import math
from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp

from sff_jax._common.constants import J2_EARTH
from sff_jax._scenario.params import ScenarioParams
from sff_jax._scenario.scenario import Scenario, ScenarioError

_CHIEF = {"a_km": ("a", 1.0), "e": ("e", 1.0), "i_deg": ("i", math.pi / 180),
          "raan_deg": ("raan", math.pi / 180), "argp_deg": ("argp", math.pi / 180),
          "nu0_deg": ("nu0", math.pi / 180)}
_ORBIT = {"rho_km": ("rho", 1.0), "theta_deg": ("theta", math.pi / 180),
          "a_km": ("a_off", 1.0), "b_km": ("b_off", 1.0), "m": ("m", 1.0), "n": ("n", 1.0)}

SCENARIO_KEYS: tuple[str, ...] = (
    *(f"chief.{k}" for k in _CHIEF),
    *(f"deputy.initial.{k}" for k in _ORBIT),
    *(f"deputy.final.{k}" for k in _ORBIT),
    "transfer.tf_s", "transfer.dt_s", "weights.q", "weights.r", "model.mu_km3_s2", "model.j2",
    "limits.u_max_km_s2",
)
"""Every numeric scenario-file key: the names of inputs everywhere (gradients `--wrt`, sweep
`--axis`, the Python API)."""


def _plant_follows(scenario: Scenario, field: str) -> bool:
    plant = scenario.plant
    return plant is None or getattr(plant, field, None) is None


def base_value(scenario: Scenario, key: str) -> float:
    """The scenario's value of `key`, in the key's unit."""
    check_keys([key])
    section, _, name = key.rpartition(".")
    if section == "chief":
        return float(getattr(scenario.chief, name))
    if section.startswith("deputy."):
        return float(getattr(getattr(scenario, section.split(".")[1]), name))
    if key == "limits.u_max_km_s2":
        _need_limits(scenario, key)
        return float(scenario.limits.u_max_km_s2)
    return {"transfer.tf_s": scenario.tf_s, "transfer.dt_s": scenario.dt_s,
            "weights.q": scenario.q_weight, "weights.r": scenario.r_weight,
            "model.mu_km3_s2": scenario.mu_km3_s2,
            "model.j2": J2_EARTH if scenario.j2 else 0.0}[key]


def _need_limits(scenario: Scenario, key: str) -> None:
    if scenario.limits is None:
        raise ScenarioError(f"{key}: the scenario has no [limits] section (add one, with its "
                            "norm, to use the control limit as an input)")


def check_keys(keys) -> None:
    """Raise `ScenarioError` naming the first key that is not in `SCENARIO_KEYS`."""
    for key in keys:
        if key not in SCENARIO_KEYS:
            raise ScenarioError(f"--wrt {key}: not a differentiable scenario key; keys are "
                                f"{', '.join(SCENARIO_KEYS)}")


def key_setter(scenario: Scenario, key: str) -> Callable:
    """`set_(params, value) -> params` with `key` set to `value` (in the key's unit; an array
    of values gives a batch), following the scenario's `[plant]` layout (module doc)."""
    section, _, name = key.rpartition(".")
    if section == "chief":
        field, to_rad = _CHIEF[name]
        plant_field = {"a": "a_km", "e": "e"}.get(field)
        both = plant_field is None or _plant_follows(scenario, plant_field)

        def set_chief(p, v):
            p = eqx.tree_at(lambda q: getattr(q.dynamics, field), p, v * to_rad)
            return eqx.tree_at(lambda q: getattr(q.plant, field), p, v * to_rad) if both else p
        return set_chief
    if section.startswith("deputy."):
        which = section.split(".")[1]
        field, to_rad = _ORBIT[name]
        return lambda p, v: eqx.tree_at(lambda q: getattr(getattr(q, which), field), p,
                                        v * to_rad)
    if key == "transfer.tf_s":
        return lambda p, v: eqx.tree_at(lambda q: q.dt, p, v / p.n_steps)
    if key == "transfer.dt_s":
        return lambda p, v: eqx.tree_at(lambda q: q.dt, p, v)
    if key == "weights.q":
        return lambda p, v: eqx.tree_at(lambda q: q.q_weight, p, v)
    if key == "weights.r":
        return lambda p, v: eqx.tree_at(lambda q: q.r_weight, p, v)
    if key == "limits.u_max_km_s2":
        _need_limits(scenario, key)
        return lambda p, v: eqx.tree_at(lambda q: q.limits.u_max, p, v)
    if key == "model.mu_km3_s2":
        return lambda p, v: eqx.tree_at(lambda q: q.plant.mu, eqx.tree_at(
            lambda q: q.dynamics.mu, p, v), v)
    # model.j2: the design model's coefficient, and the plant's unless [plant] sets j2
    both = _plant_follows(scenario, "j2")

    def set_j2(p, v):
        p = eqx.tree_at(lambda q: q.dynamics.j2, p, v)
        return eqx.tree_at(lambda q: q.plant.j2, p, v) if both else p
    return set_j2


def params_with(scenario: Scenario, keys: tuple[str, ...]) -> Callable:
    """`build(x, base=None) -> ScenarioParams`: the scenario with `keys` set to the entries of
    the array x (traceable: differentiate through it); `build(base_values)` equals
    `scenario.params()`. `base` replaces the scenario's own params (e.g. a traced batch of
    scenarios with the same `[plant]` layout, to share one compiled function)."""
    check_keys(keys)
    own = scenario.params()
    setters = [key_setter(scenario, k) for k in keys]

    def build(x, base: ScenarioParams | None = None) -> ScenarioParams:
        p = own if base is None else base
        for i, set_ in enumerate(setters):
            p = set_(p, jnp.asarray(x[i], dtype=jnp.float64))
        return p
    return build
