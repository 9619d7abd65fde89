"""Model 4, the inertial truth plant (docs/models.md, inertial truth).

State (12,) = [r_c, v_c, δr, δv]: the chief's ECI position and velocity (km, km/s) and the
deputy's ECI position and velocity relative to the chief (δ = deputy − chief). Carrying the
deputy relative to the chief is Encke's formulation of the same inertial equations: it keeps the
adaptive integrator's error relative to |δ| rather than to |r_c|, so the Hill-frame output is
accurate to far below a millimetre. Both satellites feel two-body gravity plus J2 (when
`params.j2` is non-zero); the thrust U is given in the chief's osculating Hill frame.
"""

import jax.numpy as jnp

from sff_jax._common.custom_types import (
    Array,
    Control,
    Float,
    HillState,
    Matrix3,
    ScalarLike,
    Vector3,
)
from sff_jax._common.traced_once import traced_once
from sff_jax._dynamics.gravity import (
    gravity_acceleration,
    j2_acceleration,
    relative_j2_acceleration,
    relative_two_body_acceleration,
)
from sff_jax._dynamics.kepler import elements_to_rv, hill_rotation_from_rv
from sff_jax._scenario.params import DynamicsParams

TruthState = Float[Array, "12"]


@traced_once
def osculating_hill_frame(r: Vector3, v: Vector3,
                          params: DynamicsParams) -> tuple[Matrix3, Vector3]:
    """Rotation ECI → the chief's osculating Hill frame and that frame's angular velocity.

    The angular velocity (rad/s, Hill components) is [r·a_n/h, 0, h/r²], a_n the chief's
    perturbing (J2) acceleration along the orbit normal, h = |r × v|.
    """
    rot = hill_rotation_from_rv(r, v)
    h = jnp.linalg.norm(jnp.cross(r, v))
    r_norm = jnp.linalg.norm(r)
    a_normal = rot[2] @ j2_acceleration(r, params.mu, params.j2, params.r_e)
    omega = jnp.stack([r_norm * a_normal / h, 0.0 * h, h / r_norm**2])
    return rot, omega


@traced_once
def truth(t: ScalarLike, state: TruthState, U: Control, params: DynamicsParams) -> TruthState:
    """Model 4 vector field: chief and deputy in ECI (two-body ± J2), thrust in the chief's
    osculating Hill frame. `t` is unused (the plant is autonomous)."""
    del t
    r_c, v_c, dr, dv = state[0:3], state[3:6], state[6:9], state[9:12]
    rot = hill_rotation_from_rv(r_c, v_c)
    mu, j2c, r_e = params.mu, params.j2, params.r_e
    acc_c = gravity_acceleration(r_c, mu, j2c, r_e)
    acc_rel = (relative_two_body_acceleration(r_c, dr, mu)
               + relative_j2_acceleration(r_c, dr, mu, j2c, r_e) + rot.T @ U)
    return jnp.concatenate([v_c, acc_c, dv, acc_rel])


@traced_once
def truth_to_hill(state: TruthState, params: DynamicsParams) -> HillState:
    """Deputy state in the chief's osculating Hill frame, thesis order (km, km/s).

    ρ = C δr and ρ̇ = C δv − ω × ρ with ω the frame's angular velocity (`osculating_hill_frame`).
    """
    r_c, v_c, dr, dv = state[0:3], state[3:6], state[6:9], state[9:12]
    rot, omega = osculating_hill_frame(r_c, v_c, params)
    rho = rot @ dr
    rho_dot = rot @ dv - jnp.cross(omega, rho)
    return jnp.stack([rho[0], rho_dot[0], rho[1], rho_dot[1], rho[2], rho_dot[2]])


@traced_once
def truth_initial_state(X_hill: HillState, params: DynamicsParams) -> TruthState:
    """Truth state at t = 0: the chief at its (osculating) elements with ν = ν0, the deputy
    placed at Hill state `X_hill` in the chief's osculating Hill frame (inverse of
    `truth_to_hill`)."""
    r_c, v_c = elements_to_rv(params.a, params.e, params.i, params.raan, params.argp,
                              jnp.cos(params.nu0), jnp.sin(params.nu0), params.mu)
    return truth_with_hill(jnp.concatenate([r_c, v_c, jnp.zeros(6)]), X_hill, params)


@traced_once
def truth_with_hill(state: TruthState, X_hill: HillState, params: DynamicsParams) -> TruthState:
    """The truth state with the chief kept and the deputy placed at Hill state `X_hill` in the
    chief's osculating Hill frame (inverse of `truth_to_hill` for the deputy part): where a
    re-plan from an estimated Hill state starts."""
    r_c, v_c = state[0:3], state[3:6]
    rot, omega = osculating_hill_frame(r_c, v_c, params)
    rho = jnp.stack([X_hill[0], X_hill[2], X_hill[4]])
    rho_dot = jnp.stack([X_hill[1], X_hill[3], X_hill[5]])
    dr = rot.T @ rho
    dv = rot.T @ (rho_dot + jnp.cross(omega, rho))
    return jnp.concatenate([r_c, v_c, dr, dv])
