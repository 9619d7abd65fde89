"""The random draws of one guided flight and what the errors do with them (docs/guidance.md,
error models).

Every draw is a standard normal taken from the run's PRNG key and scaled by its 1σ from
`ErrorParams` where it is used. So the same key gives every method the same draws (common
random numbers), a 1σ of zero switches an error off without recompiling, and a Monte-Carlo
statistic can be differentiated with respect to a 1σ at fixed seeds.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from sff_jax._common.custom_types import Array
from sff_jax._scenario.params import ErrorParams


class Draws(eqx.Module):
    """Standard-normal draws of one run (N control steps)."""

    initial: Array
    """(6,) the true initial state's dispersion, Hill order."""
    accel: Array
    """(3,) the constant unmodelled Hill-frame acceleration."""
    scale: Array
    """() the thrust magnitude bias."""
    noise: Array
    """(N,) the thrust magnitude error of each step."""
    pointing: Array
    """(N, 3) the rotation vector of each step's thrust direction."""
    nav: Array
    """(N+1, 6) the navigation error at each grid time t_k (a guidance loop uses those at
    its instants, a feedback controller every one)."""


def run_key(seed: int, run: Array) -> Array:
    """The PRNG key of run `run` of a Monte Carlo seeded with `seed`:
    `fold_in(PRNGKey(seed), run)`, so a run's draws do not depend on the batch it is in."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), run)


def draw(key: Array, n_steps: int) -> Draws:
    """Every draw of one run from its key."""
    k = jax.random.split(key, 6)
    normal = jax.random.normal
    f64 = jnp.float64
    return Draws(initial=normal(k[0], (6,), f64), accel=normal(k[1], (3,), f64),
                 scale=normal(k[2], (), f64), noise=normal(k[3], (n_steps,), f64),
                 pointing=normal(k[4], (n_steps, 3), f64),
                 nav=normal(k[5], (n_steps + 1, 6), f64))


def hill_offset(z: Array, sigma_r, sigma_v) -> Array:
    """A Hill-state offset (6,) from standard normals `z` (6,): position components scaled by
    `sigma_r` (km), velocity components by `sigma_v` (km/s), thesis order [x, ẋ, y, ẏ, z, ż]."""
    return z * jnp.array([1.0, 0.0, 1.0, 0.0, 1.0, 0.0]) * sigma_r + z * jnp.array(
        [0.0, 1.0, 0.0, 1.0, 0.0, 1.0]) * sigma_v


def rotate(phi: Array, u: Array) -> Array:
    """u (3,) rotated by the rotation vector φ (3,), rad (Rodrigues' formula in the form
    u + sinc θ (φ × u) + ½ sinc²(θ/2) φ × (φ × u), θ = |φ|, smooth at φ = 0)."""
    theta = jnp.sqrt(jnp.sum(phi**2) + 1e-300)
    first = jnp.sinc(theta / jnp.pi)
    second = 0.5 * jnp.sinc(theta / (2.0 * jnp.pi)) ** 2
    cross = jnp.cross(phi, u)
    return u + first * cross + second * jnp.cross(phi, cross)


def actuate(u: Array, k, draws: Draws, errors: ErrorParams) -> Array:
    """The thrust acceleration (3,) km/s² the thrusters deliver at step k for the command
    `u` (3,): its magnitude scaled by 1 + thrust_scale·z_bias + thrust_noise·z_k and its
    direction rotated by a rotation vector of 1σ `pointing` per axis (the component along
    the thrust does nothing, so the angle between command and thrust is Rayleigh-distributed
    with scale σ)."""
    gain = 1.0 + errors.thrust_scale * draws.scale + errors.thrust_noise * draws.noise[k]
    return gain * rotate(errors.pointing * draws.pointing[k], u)


def estimate(X: Array, k, draws: Draws, errors: ErrorParams) -> Array:
    """The navigation's estimate of the Hill state `X` (6,) at grid time t_k."""
    return X + hill_offset(draws.nav[k], errors.nav_r, errors.nav_v)


def true_initial_state(X0: Array, draws: Draws, errors: ErrorParams) -> Array:
    """The run's true initial Hill state: the nominal `X0` plus its dispersion."""
    return X0 + hill_offset(draws.initial, errors.initial_r, errors.initial_v)


def disturbance(draws: Draws, errors: ErrorParams) -> Array:
    """The run's constant unmodelled Hill-frame acceleration (3,), km/s²."""
    return errors.accel * draws.accel
