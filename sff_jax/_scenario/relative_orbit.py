"""Relative-orbit parameters → Hill state (docs/conventions.md, relative-orbit parameters;
thesis eqns eqnsf–eqnsl, corrected as in docs/conventions.md, erratum 1)."""

import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import HillState, ScalarLike
from sff_jax._scenario.params import RelativeOrbitParams, ScenarioParams


def relative_orbit_state(orbit: RelativeOrbitParams, t: ScalarLike,
                         omega: ScalarLike) -> HillState:
    """Hill state [x, ẋ, y, ẏ, z, ż] (km, km/s) on the HCW relative orbit `orbit` at time `t` (s).

    With φ = ωt + θ (ω = sqrt(μ/a³), rad/s):
    x = ρ sin φ + a, y = 2ρ cos φ − 1.5ω a t + b, z = mρ sin φ + 2nρ cos φ and their exact time
    derivatives. The printed ẋ = ρ cos φ misses the factor ω (docs/conventions.md, erratum 1).
    This is the general solution of the HCW equations (thesis LINEAR_EOM) with no drift.
    """
    phi = omega * t + orbit.theta
    s, c = jnp.sin(phi), jnp.cos(phi)
    rho = orbit.rho
    x = rho * s + orbit.a_off
    xd = rho * omega * c
    y = 2 * rho * c - 1.5 * omega * orbit.a_off * t + orbit.b_off
    yd = -2 * rho * omega * s - 1.5 * omega * orbit.a_off
    z = orbit.m * rho * s + 2 * orbit.n * rho * c
    zd = orbit.m * rho * omega * c - 2 * orbit.n * rho * omega * s
    return jnp.stack([x, xd, y, yd, z, zd])


def initial_state(params: ScenarioParams) -> HillState:
    """X(0): the initial relative orbit at t = 0 (rates from the design chief's mean motion)."""
    return relative_orbit_state(params.initial, 0.0, params.dynamics.mean_motion)


def target_state(params: ScenarioParams) -> HillState:
    """X*(t_f): the final relative orbit at t = t_f."""
    return relative_orbit_state(params.final, params.tf, params.dynamics.mean_motion)


def relative_orbit_rate(orbit: RelativeOrbitParams, t: ScalarLike,
                        omega: ScalarLike) -> HillState:
    """Time derivative d/dt of `relative_orbit_state` (km/s, km/s²): Ẋ_d of a tracked orbit."""
    return jax.jvp(lambda s: relative_orbit_state(orbit, s, omega), (jnp.asarray(t, float),),
                   (jnp.ones(()),))[1]


def separation_error_pct(position, target_position):
    """%ρ_e (docs/conventions.md, what a solve reports): (ρ − ρ_d)/ρ_d·100, with ρ = |(x, y, z)|
    of `position` and ρ_d of `target_position` (km; the three components on the leading axis,
    any trailing batch axes).

    A percentage of ρ_d is undefined for a rendezvous or co-location target (ρ_d = 0): it is NaN
    there (JSON `null`), and the MPSP/G-MPSP stopping rule then relies on the position
    tolerance alone. The division is guarded, so gradients elsewhere stay finite.
    """
    rho = jnp.linalg.norm(position, axis=0)
    rho_d = jnp.linalg.norm(target_position, axis=0)
    defined = rho_d > 0
    return jnp.where(defined, (rho - rho_d) / jnp.where(defined, rho_d, 1.0) * 100.0, jnp.nan)
