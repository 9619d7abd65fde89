"""A user-written model: differential atmospheric drag on the inertial plant.

Chief and deputy in ECI (two-body ± J2, as `sff_jax.InertialTruth`), each slowed by an
exponential atmosphere co-rotating with the Earth, with its own ballistic coefficient
β = C_D·A/m (m²/kg). The ballistic coefficients are array fields of the model: solves vmap over
them and `jax.grad` differentiates with respect to them.
"""

import jax
import jax.numpy as jnp

import sff_jax as sj

EARTH_RATE_RAD_S = 7.2921159e-5


class DifferentialDrag(sj.InertialTruth):
    """`InertialTruth` plus drag: a = −½ ρ(h) β |v_rel| v_rel, v_rel = v − ω_E × r."""

    beta_chief: jax.Array  # m²/kg
    beta_deputy: jax.Array  # m²/kg
    rho0_kg_m3: float = 1e-11  # density at the reference altitude
    h0_km: float = 350.0  # reference altitude above R_E
    scale_height_km: float = 50.0

    def drag(self, r, v, beta, params):
        """Drag acceleration (km/s²) at ECI position r (km) and velocity v (km/s)."""
        altitude = jnp.linalg.norm(r) - params.r_e
        rho = self.rho0_kg_m3 * jnp.exp(-(altitude - self.h0_km) / self.scale_height_km)
        v_rel = v - jnp.cross(jnp.array([0.0, 0.0, EARTH_RATE_RAD_S]), r)
        # kg/m³ → kg/km³ (×1e9) and m²/kg → km²/kg (×1e-6): km/s² overall
        return -0.5 * (rho * 1e9) * (beta * 1e-6) * jnp.linalg.norm(v_rel) * v_rel

    def field(self, chief, x, U, params):
        r_c, v_c, dr, dv = x[0:3], x[3:6], x[6:9], x[9:12]
        a_c = self.drag(r_c, v_c, self.beta_chief, params)
        a_d = self.drag(r_c + dr, v_c + dv, self.beta_deputy, params)
        extra = jnp.concatenate([jnp.zeros(3), a_c, jnp.zeros(3), a_d - a_c])
        return super().field(chief, x, U, params) + extra


def leo_scenario(tf_s: float = 1500.0) -> sj.Scenario:
    """A low chief (350 km, nearly circular, 51.6°) and a 1 km → 2 km transfer, Δt = 1 s."""
    base = sj.get_scenario("thesis-mpsp-ecc")
    return base.replace(
        name="leo-drag", tf_s=tf_s, dt_s=1.0,
        chief=sj.ChiefElements(sj.R_EARTH_KM + 350.0, 0.001, 51.6, 30.0, 0.0, 0.0),
        initial=sj.RelativeOrbit(1.0, 0.0, 0.0, 0.0, 0.5, 0.0),
        final=sj.RelativeOrbit(2.0, 90.0, 0.0, 0.0, 0.5, 0.0))
