"""Discrete maps X_{k+1} = F_k(X_k, U_k) of any model (thesis ch. 6, eq. discrete_sys_state).

`euler` is the thesis' map (eq. Euler_EQN3); `rk4` is the classical fourth-order Runge–Kutta
step with the control held over the step and the chief's exact anomaly at the sub-steps (the
models evaluate ν(t) from Kepler's equation at whatever t they are given).
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from ._custom_types import Array, Control, Float, ScalarLike
from ._models import Model
from ._params import DynamicsParams

SCHEMES = ("euler", "rk4")


class DiscreteMap(eqx.Module):
    """F(t_k, X_k, U_k) for `model` with step `dt` and `scheme` in `SCHEMES`."""

    model: Model
    scheme: str = eqx.field(static=True, default="rk4")

    def __check_init__(self):
        if self.scheme not in SCHEMES:
            raise ValueError(f"unknown scheme {self.scheme!r}: choose one of "
                             f"{', '.join(SCHEMES)}")

    def __call__(self, t: ScalarLike, x: Array, u: Control, params: DynamicsParams,
                 dt: ScalarLike) -> Array:
        f = self.model.vector_field
        if self.scheme == "euler":
            return x + dt * f(t, x, u, params)
        k1 = f(t, x, u, params)
        k2 = f(t + 0.5 * dt, x + 0.5 * dt * k1, u, params)
        k3 = f(t + 0.5 * dt, x + 0.5 * dt * k2, u, params)
        k4 = f(t + dt, x + dt * k3, u, params)
        return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def rollout(self, x0: Array, controls: Float[Array, "N 3"], params: DynamicsParams,
                dt: ScalarLike) -> Float[Array, "N+1 n"]:
        """States X_0…X_N of the model under `controls` (one `lax.scan`)."""

        def step(x, ku):
            k, u = ku
            x_next = self(k * dt, x, u, params, dt)
            return x_next, x_next

        ks = jnp.arange(controls.shape[0], dtype=jnp.float64)
        _, xs = jax.lax.scan(step, x0, (ks, controls))
        return jnp.concatenate([x0[None], xs])
