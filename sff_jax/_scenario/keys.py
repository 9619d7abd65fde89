"""Scenario-file keys as differentiable inputs: `ScenarioParams` as a function of key values.

A key is a scenario-file key with its section (docs/scenario-file.md), e.g. `chief.e`,
`deputy.final.rho_km`, `transfer.tf_s`, `model.mu_km3_s2`; its value is in the key's own unit
(degrees for `*_deg`), so a derivative with respect to it is per that unit. Chief keys move the
real plant's chief too, except where the scenario's `[plant]` section overrides the field.
`transfer.tf_s` keeps N = t_f/Δt fixed and changes Δt; `model.j2` is the J2 coefficient (0 when
J2 is off).
"""

import dataclasses
import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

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
"""Every numeric scenario-file key: the names of inputs everywhere (`params_with` and
`solve_gradient(wrt=...)` in Python, the command line's `grad --wrt` and
`sweep --axis`)."""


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
    """Raise `ScenarioError` naming the first key that is not in `SCENARIO_KEYS`, `TypeError`
    for a key that is not a string."""
    for key in keys:
        if not isinstance(key, str):
            raise TypeError(f"scenario key {key!r}: must be a string such as 'chief.e'")
        if key not in SCENARIO_KEYS:
            raise ScenarioError(f"{key!r}: not a scenario key (a numeric scenario-file key "
                                f"with its section); keys are {', '.join(SCENARIO_KEYS)}")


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


def _key_tuple(keys) -> tuple[str, ...]:
    """`keys` as a checked tuple: not a bare string, at least one, each a `SCENARIO_KEYS` name,
    no repeats."""
    if isinstance(keys, str):
        raise TypeError(f"keys = {keys!r} is one string: pass a tuple of scenario keys, e.g. "
                        f"({keys!r},)")
    try:
        keys = tuple(keys)
    except TypeError:
        raise TypeError(f"keys = {keys!r}: pass a tuple of scenario keys, e.g. "
                        "('chief.e',)") from None
    if not keys:
        raise ValueError("keys = (): give at least one scenario key, e.g. ('chief.e',)")
    check_keys(keys)
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise ValueError(f"keys repeat {', '.join(repeated)}: give each scenario key once")
    return keys


def check_values(scenario: Scenario, keys: tuple[str, ...], values) -> None:
    """Raise `ScenarioError` when the scenario with `keys` set to the concrete `values` (one
    per key, in the keys' units) breaks a scenario rule (docs/scenario-file.md): the scenario
    is rebuilt with them and checked as a file would be (e ∈ [0, 1), a > 0 and the perigee
    above the surface, ρ ≥ 0, t_f, Δt, μ, r, u_max > 0, q ≥ 0, every value finite).
    `transfer.tf_s` keeps N and moves Δt, as `params_with` does."""
    chief, initial, final = scenario.chief, scenario.initial, scenario.final
    dt, n = scenario.dt_s, scenario.n_steps
    changes = {}
    for key, value in zip(keys, values, strict=True):
        value = float(value)
        section, _, name = key.rpartition(".")
        if section == "chief":
            chief = dataclasses.replace(chief, **{name: value})
        elif section == "deputy.initial":
            initial = dataclasses.replace(initial, **{name: value})
        elif section == "deputy.final":
            final = dataclasses.replace(final, **{name: value})
        elif key == "transfer.tf_s":
            dt = value / n
        elif key == "transfer.dt_s":
            dt = value
        elif key == "limits.u_max_km_s2":
            _need_limits(scenario, key)
            changes["limits"] = dataclasses.replace(scenario.limits, u_max_km_s2=value)
        elif key == "model.j2":
            if not math.isfinite(value):
                raise ScenarioError(f"model.j2 = {value}: must be a finite number")
        else:
            changes[{"weights.q": "q_weight", "weights.r": "r_weight",
                     "model.mu_km3_s2": "mu_km3_s2"}[key]] = value
    scenario.replace(chief=chief, initial=initial, final=final, tf_s=dt * n, dt_s=dt,
                     **changes)


def params_with(scenario: Scenario, keys: tuple[str, ...]) -> Callable:
    """The scenario's parameters as a function of some of its keys.

    **Arguments:**
    - `scenario`: the `Scenario` whose other values the parameters keep.
    - `keys`: a tuple of `SCENARIO_KEYS` names, e.g. `("chief.e", "deputy.final.rho_km")`
      (a tuple even for one key; each key once).

    **Returns:** `build(x, base=None) -> ScenarioParams`, the scenario with `keys` set to the
    entries of `x`, an array of shape `(len(keys),)` in the keys' units (degrees for
    `*_deg`). It is traceable: `jax.grad`, `jax.jit` and `jax.vmap` (over a batch of such
    vectors) go through it, and `build(base_values)` equals `scenario.params()`. `base`
    replaces the scenario's own params (e.g. a traced batch of scenarios with the same
    `[plant]` layout, to share one compiled function).

    Concrete values of `x` are checked against the scenario rules (`ScenarioError` naming the
    key, e.g. `chief.e = -0.2`); traced values cannot be, so a solve on parameters that break
    a rule ends with the status `failed` (`ScenarioParams.in_range`).
    """
    keys = _key_tuple(keys)
    own = scenario.params()
    setters = [key_setter(scenario, k) for k in keys]

    def build(x, base: ScenarioParams | None = None) -> ScenarioParams:
        try:
            x = jnp.asarray(x, dtype=jnp.float64)
        except TypeError as err:
            raise TypeError(f"x = {x!r}: need an array of {len(keys)} number(s), one per key "
                            f"of {keys} ({err})") from None
        if x.shape != (len(keys),):
            hint = " (for one key, x[None] or jnp.array([value]))" if x.ndim == 0 else ""
            raise ValueError(f"x has shape {x.shape}: need ({len(keys)},), one value per key "
                             f"of {keys}{hint}")
        if not isinstance(x, jax.core.Tracer):
            try:
                check_values(scenario, keys, np.asarray(x))
            except ScenarioError as err:
                raise ScenarioError(f"params_with: {err}") from None
        p = own if base is None else base
        for i, set_ in enumerate(setters):
            p = set_(p, x[i])
        return p
    return build
