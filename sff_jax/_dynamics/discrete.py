"""Discrete maps X_{k+1} = F_k(X_k, U_k) of any model (thesis ch. 6, eq. discrete_sys_state).

`euler` is the thesis' map (eq. Euler_EQN3); `rk4` is the classical fourth-order Runge–Kutta
step with the control held over the step and the chief's exact anomaly at the sub-steps (the
models evaluate ν(t) from Kepler's equation at whatever t they are given).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._common.custom_types import Array, Control, Float, ScalarLike
from sff_jax._dynamics.model import InertialTruth, Model
from sff_jax._scenario.params import DynamicsParams

SCHEMES = ("euler", "rk4")
RK4_NODES = (0.0, 0.5, 1.0)
"""The distinct stage times of the RK4 step, as fractions of Δt."""
RK4_STAGES = (0.0, 0.5, 0.5, 1.0)
"""The fraction of Δt (and of the previous stage's slope) each RK4 stage starts from."""
RK4_WEIGHTS = (1.0, 2.0, 2.0, 1.0)
"""Each stage's slope's weight in the step, over 6."""
STAGE_LOOP_MODELS = (InertialTruth,)
"""Models whose Runge–Kutta steps run their stages as a loop (one copy of the field, and of its
derivative, in the program) rather than unrolled: the inertial truth, whose field is long
enough that the loop compiles in a third of the time and runs no slower. The Hill models run
markedly slower through a loop and keep the unrolled stages (docs/performance.md, a first
solve's compile)."""


def chiefs_at_nodes(model: Model, params: DynamicsParams, n_steps: int, dt: ScalarLike,
                    nodes):
    """`model.chief` at t_k + c_i Δt for k = 0…N−1 and the fractions c_i of `nodes` (static,
    in [0, 1]): a pytree with leaves (N, len(nodes)), vectorised over time.

    Each distinct time is evaluated once, all in one vectorised call (one Kepler solve each for
    the Keplerian chief): a node that repeats within a step, and the step ends c = 0 and c = 1,
    which neighbouring steps share (t_k + Δt = t_{k+1}), come from one evaluation.
    """
    nodes = np.asarray(nodes, dtype=float)
    inner = np.unique(nodes[(nodes > 0.0) & (nodes < 1.0)])
    q = len(inner)
    n_ends = n_steps + 1 if np.any((nodes == 0.0) | (nodes == 1.0)) else 0
    k = jnp.arange(n_steps, dtype=jnp.float64)
    times = jnp.concatenate([dt * jnp.arange(n_ends, dtype=jnp.float64),
                             ((k[:, None] + inner[None, :]) * dt).reshape(-1)])
    values = jax.vmap(model.chief, in_axes=(0, None))(times, params)

    def column(leaf, c):
        if c == 0.0:
            return leaf[:n_steps]
        if c == 1.0:
            return leaf[1:n_ends]
        j = n_ends + int(np.searchsorted(inner, c))
        return leaf[j:n_ends + n_steps * q:q]

    return jax.tree.map(lambda leaf: jnp.stack([column(leaf, c) for c in nodes], axis=1),
                        values)


class DiscreteMap(eqx.Module):
    """F(t_k, X_k, U_k) for `model` with step `dt` and `scheme` in `SCHEMES`.

    The chief's anomaly does not depend on the state, so `chiefs` evaluates it for every step
    (and RK4 sub-step) at once, vectorised over time; `step` and `rollout` then use it, and the
    sequential loops carry no Kepler solve.
    """

    model: Model
    """The continuous-time model discretised."""
    scheme: str = eqx.field(static=True, default="rk4")
    """"rk4" (default: classical RK4, the control held over the step) or "euler" (forward Euler, the
    thesis' MPSP map)."""

    def __check_init__(self):
        if self.scheme not in SCHEMES:
            raise ValueError(f"unknown scheme {self.scheme!r}: choose one of "
                             f"{', '.join(SCHEMES)}")

    def chiefs(self, n_steps: int, params: DynamicsParams, dt: ScalarLike):
        """Chief quantities per step: at t_k (Euler), or at (t_k, t_k + Δt/2, t_k + Δt) (RK4);
        leaves with a leading axis N."""
        if self.scheme == "euler":
            return (jax.vmap(self.model.chief, in_axes=(0, None))(
                dt * jnp.arange(n_steps, dtype=jnp.float64), params),)
        stages = chiefs_at_nodes(self.model, params, n_steps, dt, RK4_NODES)
        return tuple(jax.tree.map(lambda leaf, i=i: leaf[:, i], stages)
                     for i in range(len(RK4_NODES)))

    def step(self, chief, x: Array, u: Control, params: DynamicsParams, dt: ScalarLike) -> Array:
        """X_{k+1} from X_k, U_k and this step's entry of `chiefs`."""
        f = self.model.field
        if self.scheme == "euler":
            return x + dt * f(chief[0], x, u, params)
        if type(self.model) in STAGE_LOOP_MODELS:
            return self._looped_step(chief, x, u, params, dt)
        c0, ch, c1 = chief
        k1 = f(c0, x, u, params)
        k2 = f(ch, x + 0.5 * dt * k1, u, params)
        k3 = f(ch, x + 0.5 * dt * k2, u, params)
        k4 = f(c1, x + dt * k3, u, params)
        return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def jacobians(self, chiefs, states: Float[Array, "N+1 n"], controls: Float[Array, "N m"],
                  params: DynamicsParams, dt: ScalarLike) -> tuple[Array, Array]:
        """(∂F_k/∂X_k (N, n, n), ∂F_k/∂U_k (N, n, m)) of every step at once about the
        states X_0…X_N under `controls`: one `jax.jacfwd` of `step`, vectorised over the steps.
        For `STAGE_LOOP_MODELS` (the inertial truth) the step, and so its derivative, runs the
        RK4 stages as a loop."""
        jac = jax.vmap(jax.jacfwd(self.step, argnums=(1, 2)), in_axes=(0, 0, 0, None, None))
        return jac(chiefs, states[:-1], controls, params, dt)

    def _looped_step(self, chief, x: Array, u: Control, params: DynamicsParams,
                     dt: ScalarLike) -> Array:
        """The RK4 step with its four stages as one `lax.scan`: the operations of the unrolled
        step in the same order, so the same result (`STAGE_LOOP_MODELS`)."""
        c0, ch, c1 = chief
        stage_chiefs = jax.tree.map(lambda a, b, c: jnp.stack([a, b, b, c]), c0, ch, c1)
        starts, weights = jnp.asarray(RK4_STAGES), jnp.asarray(RK4_WEIGHTS)

        def stage(carry, i):
            k, total = carry
            c = jax.tree.map(lambda leaf: leaf[i], stage_chiefs)
            k = self.model.field(c, x + starts[i] * dt * k, u, params)
            return (k, total + weights[i] * k), None

        (_, total), _ = jax.lax.scan(stage, (jnp.zeros_like(x), jnp.zeros_like(x)),
                                     jnp.arange(4))
        return x + dt / 6.0 * total

    def rollout(self, x0: Array, controls: Float[Array, "N 3"], params: DynamicsParams,
                dt: ScalarLike, chiefs=None, reset=None) -> Float[Array, "N+1 n"]:
        """States X_0…X_N of the model under `controls` (one `lax.scan`). `reset = (k, x_k)`:
        the state is set to x_k at step k (`reset_rollout`)."""
        if chiefs is None:
            chiefs = self.chiefs(controls.shape[0], params, dt)
        return reset_rollout(lambda chief, x, u: self.step(chief, x, u, params, dt), x0,
                             chiefs, controls, reset)

    def terminal(self, x0: Array, controls: Float[Array, "N 3"], params: DynamicsParams,
                 dt: ScalarLike, chiefs=None) -> Array:
        """X_N alone (the rollout without storing the history)."""
        if chiefs is None:
            chiefs = self.chiefs(controls.shape[0], params, dt)

        def step(x, cu):
            chief, u = cu
            return self.step(chief, x, u, params, dt), None

        return jax.lax.scan(step, x0, (chiefs, controls))[0]


def reset_rollout(step, x0: Array, chiefs, controls: Array, reset=None) -> Array:
    """X_0…X_N (N+1, n, ...) of X_{k+1} = step(chief_k, X_k, U_k) from `x0`, one `lax.scan`
    over (chiefs, controls).

    `reset = (k, x_k)`: the state is replaced by x_k at step k, so X_k = x_k and the steps
    before k have no effect on X_k…X_N. This is a re-plan from an estimated state at t_k on
    the full-horizon grid (the guidance loop, docs/guidance.md): the shapes stay those of the
    whole transfer whatever k is. Any layout: one scenario (`k` a scalar, `x_k` (n,)) or batch
    last (`k` (G,), `x_k` (n, G)); k = 0 starts from x_k instead of `x0`.
    """
    if reset is None:
        def plain(x, cu):
            chief, u = cu
            x_next = step(chief, x, u)
            return x_next, x_next

        _, xs = jax.lax.scan(plain, x0, (chiefs, controls))
        return jnp.concatenate([x0[None], xs])
    k_reset, x_reset = reset

    def stepped(x, cuk):
        chief, u, k = cuk
        x_next = step(chief, jnp.where(k == k_reset, x_reset, x), u)
        return x_next, x_next

    ks = jnp.arange(controls.shape[0])
    _, xs = jax.lax.scan(stepped, x0, (chiefs, controls, ks))
    states = jnp.concatenate([x0[None], xs])
    at_k = jnp.arange(states.shape[0]).reshape((-1,) + (1,) * (states.ndim - 1)) == k_reset
    return jnp.where(at_k, x_reset, states)
