"""Array-valued parameter pytrees: what the models and solvers see inside `jit`/`vmap`/`grad`.

The host-side, validated description of a problem is `Scenario` (`_scenario.py`); its
`.params()` gives a `ScenarioParams`. Every leaf is a float64 scalar array, so a batch of
scenarios is the same pytree with a leading axis and `vmap` maps over it without recompiling.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Scalar


class DynamicsParams(eqx.Module):
    """Chief orbit and force model: the `params` argument of every model `f(t, X, U, params)`.

    Angles in radians. `j2 = 0` switches the J2 perturbation off without recompiling.
    """

    a: Scalar
    """Chief semi-major axis, km."""
    e: Scalar
    """Chief eccentricity."""
    i: Scalar
    """Chief inclination, rad."""
    raan: Scalar
    """Chief right ascension of the ascending node Ω, rad."""
    argp: Scalar
    """Chief argument of perigee ω, rad."""
    nu0: Scalar
    """Chief true anomaly at t = 0, rad."""
    mu: Scalar
    """Gravitational parameter, km³/s²."""
    j2: Scalar
    """J2 coefficient (0 when J2 is off)."""
    r_e: Scalar
    """Earth's equatorial radius, km."""

    @property
    def mean_motion(self) -> Scalar:
        """Chief mean motion ω = sqrt(μ/a³), rad/s (the HCW rate)."""
        return jnp.sqrt(self.mu / self.a**3)


class RelativeOrbitParams(eqx.Module):
    """Relative-orbit parameters (docs/conventions.md, relative-orbit parameters; thesis eqns
    eqnsf–eqnsl); θ in radians."""

    rho: Scalar
    """Size ρ, km."""
    theta: Scalar
    """Phase θ, rad."""
    a_off: Scalar
    """Radial offset a, km."""
    b_off: Scalar
    """Along-track offset b, km."""
    m: Scalar
    """Out-of-plane slope m (z amplitude in phase with x)."""
    n: Scalar
    """Out-of-plane slope n (z amplitude in phase with y)."""


class ControlLimits(eqx.Module):
    """The thrust limit of a `[limits]` section: |u_i| ≤ `u_max` km/s² on each Hill axis
    (`norm="box"`) or |u| ≤ `u_max` (`norm="ball"`). `u_max` is an array leaf (a sweep axis, a
    gradient input); the norm is static."""

    u_max: Scalar
    """Largest control acceleration, km/s²."""
    norm: str = eqx.field(static=True, default="box")
    """"box" (per Hill axis) or "ball" (Euclidean norm)."""

    def clip(self, u):
        """The admissible command nearest to `u` (3,) km/s²: each axis clipped (box), or `u`
        scaled back onto the sphere |u| = u_max (ball). A saturated thruster."""
        return project_onto_limits(u, self.u_max, self.norm, axis=-1)


class ObjectiveParams(eqx.Module):
    """What a solve minimises (`[objective]`, `sff_jax.Objective`): `cost` "energy" or
    "fuel", and the fuel cost's `norm` ("ball" or "box"). Static: one objective per compiled
    program."""

    cost: str = eqx.field(static=True, default="energy")
    """"energy" (½Σ r·Δt|U_k|²) or "fuel" (Σ Δt|U_k|_n)."""
    norm: str = eqx.field(static=True, default="ball")
    """The fuel cost's norm: "ball" (|U|₂) or "box" (|U|₁); unused by the energy cost."""

    def __check_init__(self):
        if self.cost not in ("energy", "fuel") or self.norm not in ("ball", "box"):
            raise ValueError(f"objective cost = {self.cost!r}, norm = {self.norm!r}: cost "
                             "'energy' or 'fuel', norm 'ball' or 'box'")

    @property
    def fuel(self) -> bool:
        """Whether the cost is the fuel (Δv) cost."""
        return self.cost == "fuel"


SATURATION_RTOL = 1e-9
"""A control counts as on its limit (active) when |u_i| (box) or |u| (ball) ≥ u_max·(1 − this)."""


def saturated(u, u_max, norm: str, axis: int):
    """Where the controls in `u` sit on their limit (`SATURATION_RTOL`): box, per component
    (the shape of `u`); ball, per vector (the shape of `u` with `axis` kept as size 1). Shapes
    as in `project_onto_limits`."""
    size = jnp.abs(u) if norm == "box" else jnp.linalg.norm(u, axis=axis, keepdims=True)
    return size >= u_max * (1 - SATURATION_RTOL)


def project_onto_limits(u, u_max, norm: str, axis: int):
    """The projection onto the admissible set of the controls in `u` whose Hill components
    lie along `axis`: each component clipped to ±u_max ("box"), or the vector scaled back onto
    |u| = u_max where it is longer ("ball"). `u_max` has the shape of the axes after `axis`
    (batch-last layouts: `u` (N, m, ...), axis 1, `u_max` (...); one command: `u` (3,),
    axis -1, `u_max` a scalar)."""
    if norm == "box":
        return jnp.clip(u, -u_max, u_max)
    size = jnp.linalg.norm(u, axis=axis, keepdims=True)
    return u * jnp.minimum(1.0, u_max / jnp.maximum(size, 1e-300))


class ErrorParams(eqx.Module):
    """The `[errors]` of a guided flight as arrays (`Errors.params()`): each a 1σ, so that a
    Monte-Carlo statistic can be differentiated with respect to it, and a zero switches it off
    without recompiling (docs/guidance.md, error models)."""

    nav_r: Scalar
    """Navigation error per Hill position component, km."""
    nav_v: Scalar
    """Navigation error per Hill velocity component, km/s."""
    thrust_scale: Scalar
    """Thrust magnitude bias per run (fraction)."""
    thrust_noise: Scalar
    """Thrust magnitude error per step (fraction)."""
    pointing: Scalar
    """Pointing error per axis of the thrust's rotation vector, rad."""
    initial_r: Scalar
    """Initial-state dispersion per Hill position component, km."""
    initial_v: Scalar
    """Initial-state dispersion per Hill velocity component, km/s."""
    accel: Scalar
    """Constant unmodelled Hill-frame acceleration per axis, km/s²."""


class ScenarioParams(eqx.Module):
    """Everything numeric about a transfer. `n_steps` (the grid size N) is the only static part."""

    dynamics: DynamicsParams
    """Chief orbit and force model the controller designs with."""
    plant: DynamicsParams
    """Chief orbit and force model of the real plant (equal to `dynamics` unless the scenario
    gives a `[plant]` section)."""
    initial: RelativeOrbitParams
    """The deputy's relative orbit at t = 0."""
    final: RelativeOrbitParams
    """The relative orbit to reach, evaluated at t_f."""
    dt: Scalar
    """Control step Δt, s."""
    q_weight: Scalar
    """State weight q (Q = q·I₆)."""
    r_weight: Scalar
    """Control weight r (R = r·I₃)."""
    n_steps: int = eqx.field(static=True)
    """Number of control steps N = t_f/Δt."""
    limits: ControlLimits | None = None
    """The control limit (`None`: unbounded controls)."""
    objective: ObjectiveParams = ObjectiveParams()
    """What the iterative solvers minimise (energy by default)."""

    def in_range(self) -> jax.Array:
        """Whether the values obey the scenario rules (docs/scenario-file.md) that arrays can
        break, for the design and the plant chief alike: 0 ≤ e < 1, a, μ, Δt, r > 0, q ≥ 0,
        ρ ≥ 0, u_max > 0, every leaf finite (the perigee rule, which a scenario may waive, is
        not checked). A bool array, traceable: `sff_jax.solve` marks a solve on parameters out
        of range `failed`, as `sff_jax.params_with` cannot check a traced value."""
        ok = jnp.all(jnp.asarray([jnp.all(jnp.isfinite(leaf)) for leaf in
                                  jax.tree.leaves(self)]))
        for d in (self.dynamics, self.plant):
            ok = ok & (d.e >= 0) & (d.e < 1) & (d.a > 0) & (d.mu > 0)
        ok = ok & (self.dt > 0) & (self.r_weight > 0) & (self.q_weight >= 0)
        ok = ok & (self.initial.rho >= 0) & (self.final.rho >= 0)
        if self.limits is not None:
            ok = ok & (self.limits.u_max > 0)
        return ok

    @property
    def tf(self) -> Scalar:
        """Transfer time t_f = N·Δt, s."""
        return self.n_steps * self.dt

    @property
    def times(self) -> jax.Array:
        """Grid t_k = k·Δt, k = 0…N, shape (N+1,), s."""
        return self.dt * jnp.arange(self.n_steps + 1, dtype=jnp.float64)
