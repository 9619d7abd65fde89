"""Scenarios: the validated, host-side description of one transfer (docs/scenario-file.md).

A `Scenario` is checked once, when it is built, with one message per bad field that names the
field by its scenario-file key and the rule it breaks. `Scenario.params()` turns it into the
`ScenarioParams` pytree that everything under `jit`/`vmap` works with.

This module and the presets import no JAX until `params()` is called, so that the CLI can list and
print scenarios without starting it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sff_jax._common.constants import J2_EARTH, MU_EARTH_KM3_S2, R_EARTH_KM

if TYPE_CHECKING:
    from sff_jax._scenario.params import (
        ControlLimits,
        DynamicsParams,
        ErrorParams,
        ObjectiveParams,
        RelativeOrbitParams,
        ScenarioParams,
    )

LIMIT_NORMS = ("box", "ball")
"""`[limits] norm`: "box" bounds each Hill axis, |u_i| ≤ u_max; "ball" the magnitude,
|u| ≤ u_max."""


class ScenarioError(ValueError):
    """A scenario field breaks a rule; the message names the field (scenario-file key)."""


def _f64(value):
    import jax.numpy as jnp

    return jnp.asarray(value, dtype=jnp.float64)


def _check_number(key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ScenarioError(f"{key} = {value!r}: must be a number")
    try:
        value = float(value)
    except OverflowError:  # a TOML integer beyond float range (1 followed by 400 zeros)
        digits = int(value.bit_length() * math.log10(2)) + 1
        raise ScenarioError(f"{key} = (an integer of about {digits} digits): too large for a "
                            "float64 number") from None
    if not math.isfinite(value):
        raise ScenarioError(f"{key} = {value}: must be a finite number (not NaN or infinity)")
    return value


@dataclass(frozen=True)
class ChiefElements:
    """Osculating classical elements of the chief at t = 0 (km, degrees)."""

    a_km: float
    """Semi-major axis a, km (> 0)."""
    e: float
    """Eccentricity e, 0 ≤ e < 1."""
    i_deg: float = 0.0
    """Inclination i, degrees."""
    raan_deg: float = 0.0
    """Right ascension of the ascending node Ω, degrees."""
    argp_deg: float = 0.0
    """Argument of perigee ω, degrees."""
    nu0_deg: float = 10.0
    """True anomaly ν at t = 0, degrees."""

    def check(self, prefix: str = "chief") -> None:
        """Raise `ScenarioError` on a non-number, a ≤ 0 or e ∉ [0, 1)."""
        for f in dataclasses.fields(self):
            _check_number(f"{prefix}.{f.name}", getattr(self, f.name))
        if self.a_km <= 0:
            raise ScenarioError(f"{prefix}.a_km = {self.a_km}: semi-major axis must be > 0 km")
        if not 0.0 <= self.e < 1.0:
            raise ScenarioError(f"{prefix}.e = {self.e}: eccentricity must satisfy 0 <= e < 1")

    @property
    def perigee_km(self) -> float:
        """Perigee radius a(1 − e), km."""
        return self.a_km * (1.0 - self.e)


@dataclass(frozen=True)
class RelativeOrbit:
    """Relative-orbit parameters (docs/conventions.md, relative-orbit parameters): km, degrees,
    dimensionless slopes m, n."""

    rho_km: float
    """ρ: the size of the relative orbit, its radial amplitude (the along-track one is 2ρ), km
    (≥ 0)."""
    theta_deg: float
    """θ: the phase at t = 0 (φ = ωt + θ), degrees."""
    a_km: float = 0.0
    """Radial offset a, km; an orbit with a ≠ 0 drifts along-track at −1.5ωa."""
    b_km: float = 0.0
    """Along-track offset b, km."""
    m: float = 0.0
    """Cross-track amplitude in phase with x, z = mρ sin φ + 2nρ cos φ (dimensionless)."""
    n: float = 0.0
    """Cross-track amplitude in quadrature with x (see `m`; dimensionless)."""

    def check(self, prefix: str) -> None:
        """Raise `ScenarioError` on a non-number or ρ < 0."""
        for f in dataclasses.fields(self):
            _check_number(f"{prefix}.{f.name}", getattr(self, f.name))
        if self.rho_km < 0:
            raise ScenarioError(f"{prefix}.rho_km = {self.rho_km}: rho must be >= 0 km")

    def params(self) -> RelativeOrbitParams:
        """The relative orbit as a float64 pytree (θ in radians) for `jit`/`vmap`/`grad`."""
        from sff_jax._scenario.params import RelativeOrbitParams

        return RelativeOrbitParams(rho=_f64(self.rho_km), theta=_f64(math.radians(self.theta_deg)),
                                   a_off=_f64(self.a_km), b_off=_f64(self.b_km),
                                   m=_f64(self.m), n=_f64(self.n))


@dataclass(frozen=True)
class PlantOverride:
    """The real plant's chief where it differs from the one the controller is designed on
    (thesis chapter 8: the controller's model is nominal, the plant is not). `None` keeps the
    design value."""

    a_km: float | None = None
    """The real chief's semi-major axis, km; None: the design chief's."""
    e: float | None = None
    """The real chief's eccentricity; None: the design chief's."""
    j2: bool | None = None
    """Whether the real plant has J2; None: the scenario's `j2`."""


@dataclass(frozen=True)
class Limits:
    """The `[limits]` section: the thruster's largest acceleration `u_max_km_s2` (km/s², > 0),
    per Hill axis (`norm = "box"`, |u_i| ≤ u_max) or in magnitude (`norm = "ball"`,
    |u| ≤ u_max). MPSP and G-MPSP solve the bounded problem; LQR and SDRE fly clipped
    commands."""

    u_max_km_s2: float
    """The largest thrust acceleration u_max, km/s² (> 0)."""
    norm: str = "box"
    """"box" (default): |u_i| ≤ u_max on each Hill axis; "ball": |u| ≤ u_max."""

    def check(self) -> None:
        """Raise `ScenarioError` on a non-number, u_max ≤ 0 or an unknown norm."""
        u = _check_number("limits.u_max_km_s2", self.u_max_km_s2)
        if u <= 0:
            raise ScenarioError(f"limits.u_max_km_s2 = {u}: the control limit must be > 0 km/s²")
        if self.norm not in LIMIT_NORMS:
            raise ScenarioError(f"limits.norm = {self.norm!r}: choose one of "
                                f"{', '.join(repr(n) for n in LIMIT_NORMS)}")

    def params(self) -> ControlLimits:
        """The limit as a pytree: `u_max` a float64 array (a scenario key: differentiable), `norm`
        static."""
        from sff_jax._scenario.params import ControlLimits

        return ControlLimits(u_max=_f64(self.u_max_km_s2), norm=self.norm)


OBJECTIVE_COSTS = ("energy", "fuel")
"""`[objective] cost`: "energy", ½Σ_k r·Δt|U_k|² (the thesis' cost), or "fuel", the Δv
Σ_k Δt|U_k|_n (docs/fuel.md)."""
OBJECTIVE_NORMS = ("ball", "box")
"""`[objective] norm` of the fuel cost: "ball", |U|₂ (one steerable thruster), or "box",
|U|₁ = Σ_i |U_i| (a thruster pair per Hill axis)."""


@dataclass(frozen=True)
class Objective:
    """The `[objective]` section: what MPSP and G-MPSP minimise. `cost = "energy"` (default,
    the thesis' ½Σ r·Δt|U_k|²) or `"fuel"` (the Δv Σ Δt|U_k|_n, docs/fuel.md); `norm` of the
    fuel cost, `"ball"` (one steerable thruster, |U|₂) or `"box"` (a thruster pair per Hill
    axis, |U|₁); default the `[limits]` norm, else `"ball"`."""

    cost: str = "energy"
    """"energy" (default, ½Σ r·Δt|U_k|²) or "fuel" (Σ Δt|U_k|_n)."""
    norm: str | None = None
    """The fuel cost's norm, "ball" or "box"; None: the `[limits]` norm, else "ball". With limits it
    must be theirs."""

    def check(self, limits: Limits | None = None) -> None:
        """Raise `ScenarioError` on an unknown cost or norm, or a fuel norm other than the
        limit's (one thruster model for both)."""
        if self.cost not in OBJECTIVE_COSTS:
            raise ScenarioError(f"objective.cost = {self.cost!r}: choose one of "
                                f"{', '.join(repr(c) for c in OBJECTIVE_COSTS)}")
        if self.norm is not None and self.norm not in OBJECTIVE_NORMS:
            raise ScenarioError(f"objective.norm = {self.norm!r}: choose one of "
                                f"{', '.join(repr(n) for n in OBJECTIVE_NORMS)}")
        if (self.cost == "fuel" and limits is not None and self.norm is not None
                and self.norm != limits.norm):
            raise ScenarioError(f"objective.norm = {self.norm!r} with limits.norm = "
                                f"{limits.norm!r}: the fuel cost and the thrust limit describe "
                                "the same thrusters, so they take the same norm")

    def fuel_norm(self, limits: Limits | None = None) -> str:
        """The fuel cost's norm: `norm`, else the limit's, else "ball"."""
        if self.norm is not None:
            return self.norm
        return "ball" if limits is None else limits.norm

    def params(self, limits: Limits | None = None) -> ObjectiveParams:
        """The static `ObjectiveParams` (the energy objective's is always the default one, so
        energy scenarios share one pytree structure whatever their limits)."""
        from sff_jax._scenario.params import ObjectiveParams

        if self.cost == "energy":
            return ObjectiveParams()
        return ObjectiveParams(cost=self.cost, norm=self.fuel_norm(limits))


ERROR_KEYS = {
    "nav_r_km": "1σ navigation error of each Hill position component at each guidance "
                "instant (white), km",
    "nav_v_km_s": "1σ navigation error of each Hill velocity component at each guidance "
                  "instant (white), km/s",
    "thrust_scale": "1σ thrust magnitude error (fraction), a bias per run (0.01 = 1 %)",
    "thrust_noise": "1σ thrust magnitude error (fraction), drawn anew each control step",
    "thrust_pointing_deg": "1σ per Hill axis of the rotation vector turning each step's thrust "
                           "off its command, degrees",
    "initial_r_km": "1σ dispersion of each Hill position component of the true initial state "
                    "about the nominal, km",
    "initial_v_km_s": "1σ dispersion of each Hill velocity component of the initial state, km/s",
    "accel_km_s2": "1σ per Hill axis of a constant unmodelled acceleration per run, km/s²",
}
"""The keys of the `[errors]` section (all optional, 0 by default, each ≥ 0) and what each
1σ means (docs/guidance.md, error models)."""


@dataclass(frozen=True)
class Errors:
    """The `[errors]` section: the navigation, actuation, initial-state and model errors a
    guided flight is flown under (docs/guidance.md). Every field is a 1σ of a zero-mean
    normal draw, ≥ 0, default 0; `ERROR_KEYS` says what each means. The draws come from a
    JAX PRNG key per run, so a flight is reproducible from its seed."""

    nav_r_km: float = 0.0
    """1σ navigation error of each Hill position component at each guidance instant (white), km."""
    nav_v_km_s: float = 0.0
    """1σ navigation error of each Hill velocity component at each guidance instant (white),
    km/s."""
    thrust_scale: float = 0.0
    """1σ thrust magnitude error, a bias per run (fraction: 0.01 = 1 %)."""
    thrust_noise: float = 0.0
    """1σ thrust magnitude error drawn anew each control step (fraction)."""
    thrust_pointing_deg: float = 0.0
    """1σ per Hill axis of the rotation vector that turns each step's thrust off its command,
    degrees."""
    initial_r_km: float = 0.0
    """1σ dispersion of each Hill position component of the true initial state about the nominal,
    km."""
    initial_v_km_s: float = 0.0
    """1σ dispersion of each Hill velocity component of the initial state, km/s."""
    accel_km_s2: float = 0.0
    """1σ per Hill axis of a constant unmodelled acceleration per run, km/s²."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = _check_number(f"errors.{f.name}", getattr(self, f.name))
            if value < 0:
                raise ScenarioError(f"errors.{f.name} = {value}: a standard deviation must be "
                                    ">= 0")

    @property
    def any(self) -> bool:
        """Whether any error is non-zero."""
        return any(getattr(self, f.name) for f in dataclasses.fields(self))

    def params(self) -> ErrorParams:
        """The errors as a float64 pytree (pointing in radians) for `jit`/`vmap`/`grad`."""
        from sff_jax._scenario.params import ErrorParams

        return ErrorParams(
            nav_r=_f64(self.nav_r_km), nav_v=_f64(self.nav_v_km_s),
            thrust_scale=_f64(self.thrust_scale), thrust_noise=_f64(self.thrust_noise),
            pointing=_f64(math.radians(self.thrust_pointing_deg)),
            initial_r=_f64(self.initial_r_km), initial_v=_f64(self.initial_v_km_s),
            accel=_f64(self.accel_km_s2))


@dataclass(frozen=True)
class Scenario:
    """One reconfiguration problem: chief, deputy initial → final relative orbit, timing, model.

    Units: km, s, degrees. `j2` switches J2 on (value `J2_EARTH`) for the plant and the J2-aware
    models. `q_weight`, `r_weight` give Q = q·I₆ and R = r·I₃ (thesis: Q = I₆, R = 1e9·I₃).
    A chief whose perigee is below the Earth's surface is refused unless
    `allow_subsurface_perigee` is set (docs/conventions.md, erratum 9). `errors`: the
    `[errors]` a guided flight is flown under (`sff_jax.fly`, `sff-jax guide`); solves ignore
    it.
    """

    chief: ChiefElements
    """The chief's osculating elements at t = 0 (`[chief]`)."""
    initial: RelativeOrbit
    """The deputy's relative orbit at t = 0 (`[deputy.initial]`)."""
    final: RelativeOrbit
    """The relative orbit to reach at t_f (`[deputy.final]`), evaluated at t_f."""
    tf_s: float
    """Transfer time t_f, s (> 0, a whole number of steps `dt_s`)."""
    dt_s: float
    """Control step Δt, s: the controls are held over each step; N = t_f/Δt."""
    j2: bool = False
    """J2 on (coefficient `J2_EARTH`) in the plant and the J2-aware models."""
    mu_km3_s2: float = MU_EARTH_KM3_S2
    """Gravitational parameter μ, km³/s² (the thesis presets use `MU_THESIS_KM3_S2`)."""
    q_weight: float = 1.0
    """State weight q, Q = q·I₆ (≥ 0; the feedback controllers)."""
    r_weight: float = 1e9
    """Control weight r, R = r·I₃ (> 0): every method's cost ½∫UᵀRU dt."""
    plant: PlantOverride | None = None
    """The real plant's chief where it differs from the design chief (`[plant]`, thesis chapter 8);
    None: the same."""
    allow_subsurface_perigee: bool = False
    """Accept a chief whose perigee a(1 − e) is below the Earth's radius (refused by default:
    docs/conventions.md, erratum 9)."""
    limits: Limits | None = None
    """The thrust limit (`[limits]`); None: unbounded controls."""
    errors: Errors | None = None
    """The errors a guided flight is flown under (`[errors]`; `sff_jax.fly`, `sff-jax guide`);
    solves ignore it."""
    objective: Objective = Objective()
    """What MPSP and G-MPSP minimise (`[objective]`; energy by default)."""
    name: str = "custom"
    """The scenario's name (a preset's canonical name, or the file's `name`)."""
    notes: str = ""
    """Free text: what the scenario is and where it comes from."""

    def __post_init__(self):
        self.chief.check("chief")
        self.initial.check("deputy.initial")
        self.final.check("deputy.final")
        tf = _check_number("transfer.tf_s", self.tf_s)
        dt = _check_number("transfer.dt_s", self.dt_s)
        if tf <= 0:
            raise ScenarioError(f"transfer.tf_s = {tf}: transfer time must be > 0 s")
        if dt <= 0:
            raise ScenarioError(f"transfer.dt_s = {dt}: time step must be > 0 s")
        ratio = tf / dt
        if not math.isfinite(ratio):
            raise ScenarioError(f"transfer.tf_s / transfer.dt_s = {tf} / {dt}: the step count "
                                "is beyond float range")
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise ScenarioError(f"transfer.tf_s / transfer.dt_s = {tf} / {dt} = {ratio:.10g}: "
                                "the transfer time must be a whole number of time steps")
        if round(ratio) < 1:
            raise ScenarioError(f"transfer.dt_s = {dt}: the time step is longer than the "
                                f"transfer time transfer.tf_s = {tf} (t_f/Δt rounds to "
                                f"{round(ratio)} steps; at least 1 is needed)")
        mu = _check_number("model.mu_km3_s2", self.mu_km3_s2)
        if mu <= 0:
            raise ScenarioError(f"model.mu_km3_s2 = {mu}: gravitational parameter must be > 0")
        if _check_number("weights.q", self.q_weight) < 0:
            raise ScenarioError(f"weights.q = {self.q_weight}: state weight must be >= 0")
        if _check_number("weights.r", self.r_weight) <= 0:
            raise ScenarioError(f"weights.r = {self.r_weight}: control weight must be > 0")
        for key, value in (("model.j2", self.j2),
                           ("chief.allow_subsurface_perigee", self.allow_subsurface_perigee)):
            if not isinstance(value, bool):
                raise ScenarioError(f"{key} = {value!r}: must be true or false")
        if self.plant is not None:
            plant = self.plant_chief
            plant.check("plant")
            if self.plant.j2 is not None and not isinstance(self.plant.j2, bool):
                raise ScenarioError(f"plant.j2 = {self.plant.j2!r}: must be true or false")
        self._check_perigee("chief", self.chief)
        if self.plant is not None:
            self._check_perigee("plant", self.plant_chief)
        if self.limits is not None:
            if not isinstance(self.limits, Limits):
                raise ScenarioError(f"limits = {self.limits!r}: must be a [limits] section")
            self.limits.check()
        if self.errors is not None and not isinstance(self.errors, Errors):
            raise ScenarioError(f"errors = {self.errors!r}: must be an [errors] section")
        if not isinstance(self.objective, Objective):
            raise ScenarioError(f"objective = {self.objective!r}: must be an [objective] "
                                "section (sff_jax.Objective)")
        self.objective.check(self.limits)

    def _check_perigee(self, prefix: str, chief: ChiefElements) -> None:
        if chief.perigee_km < R_EARTH_KM and not self.allow_subsurface_perigee:
            raise ScenarioError(
                f"{prefix}.a_km, {prefix}.e = {chief.a_km}, {chief.e}: perigee "
                f"a(1-e) = {chief.perigee_km:.3f} km is below the Earth's surface "
                f"(R_E = {R_EARTH_KM} km); set chief.allow_subsurface_perigee = true to "
                "allow it")

    @property
    def n_steps(self) -> int:
        """Number of control steps N = t_f/Δt."""
        return int(round(self.tf_s / self.dt_s))

    @property
    def plant_chief(self) -> ChiefElements:
        """The real plant's chief elements (the design chief with `plant` overrides applied)."""
        if self.plant is None:
            return self.chief
        changes = {k: v for k, v in (("a_km", self.plant.a_km), ("e", self.plant.e))
                   if v is not None}
        return dataclasses.replace(self.chief, **changes)

    @property
    def plant_j2(self) -> bool:
        """Whether the real plant has J2."""
        if self.plant is not None and self.plant.j2 is not None:
            return self.plant.j2
        return self.j2

    def _dynamics(self, chief: ChiefElements, j2_on: bool) -> DynamicsParams:
        from sff_jax._scenario.params import DynamicsParams

        return DynamicsParams(
            a=_f64(chief.a_km), e=_f64(chief.e), i=_f64(math.radians(chief.i_deg)),
            raan=_f64(math.radians(chief.raan_deg)), argp=_f64(math.radians(chief.argp_deg)),
            nu0=_f64(math.radians(chief.nu0_deg)), mu=_f64(self.mu_km3_s2),
            j2=_f64(J2_EARTH if j2_on else 0.0), r_e=_f64(R_EARTH_KM))

    def dynamics_params(self) -> DynamicsParams:
        """The design model's `DynamicsParams` (radians, J2 coefficient or 0)."""
        return self._dynamics(self.chief, self.j2)

    def plant_params(self) -> DynamicsParams:
        """The real plant's `DynamicsParams`."""
        return self._dynamics(self.plant_chief, self.plant_j2)

    def params(self) -> ScenarioParams:
        """The scenario as a float64 pytree for `jit`/`vmap`/`grad`."""
        from sff_jax._scenario.params import ScenarioParams

        return ScenarioParams(dynamics=self.dynamics_params(), plant=self.plant_params(),
                              initial=self.initial.params(), final=self.final.params(),
                              dt=_f64(self.dt_s), q_weight=_f64(self.q_weight),
                              r_weight=_f64(self.r_weight), n_steps=self.n_steps,
                              limits=None if self.limits is None else self.limits.params(),
                              objective=self.objective.params(self.limits))

    def replace(self, **changes) -> Scenario:
        """A copy with fields changed, validated again."""
        return dataclasses.replace(self, **changes)

    def summary(self) -> dict:
        """JSON-ready description (the `sff-jax scenarios --json` record)."""
        c = self.chief
        out = {
            "name": self.name,
            "chief": dataclasses.asdict(c),
            "deputy": {"initial": dataclasses.asdict(self.initial),
                       "final": dataclasses.asdict(self.final)},
            "tf_s": self.tf_s, "dt_s": self.dt_s, "n_steps": self.n_steps,
            "j2": self.j2, "mu_km3_s2": self.mu_km3_s2,
            "weights": {"q": self.q_weight, "r": self.r_weight},
            "notes": self.notes,
        }
        if self.plant is not None:
            out["plant"] = {"a_km": self.plant_chief.a_km, "e": self.plant_chief.e,
                            "j2": self.plant_j2}
        if self.limits is not None:
            out["limits"] = dataclasses.asdict(self.limits)
        if self.errors is not None:
            out["errors"] = dataclasses.asdict(self.errors)
        if self.objective != Objective():
            out["objective"] = {"cost": self.objective.cost,
                                "norm": self.objective.fuel_norm(self.limits)}
        return out
