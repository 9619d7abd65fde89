"""A differentiable upper quantile of Monte-Carlo samples, for robust design
(docs/guidance.md, robust design)."""

import functools

import jax
import jax.numpy as jnp

BISECTIONS = 100
"""Bisection steps of the primal root find (each halves the bracket; 100 reach float64's
resolution from any bracket that float64 can hold)."""


@functools.partial(jax.custom_jvp, nondiff_argnums=(1, 2))
def smooth_quantile(x, q: float, width: float):
    """The q-quantile of the samples `x` (R,) under a logistic smoothing of their empirical
    distribution function: the t with mean_i σ((t − x_i)/width) = q, σ the logistic function.

    It is a smooth function of the samples (so of whatever they depend on: design keys at
    fixed seeds), and tends to the sample quantile as `width` → 0 (within about `width`
    once the samples near the quantile are further apart than it). `width` is in the samples'
    unit; choose it against their spread (a tenth of it, say). The root is found by bisection
    and differentiated implicitly: ∂t/∂x_i = σ'_i / Σ_j σ'_j.
    """
    x = jnp.asarray(x)
    lo = jnp.min(x) - 40.0 * width
    hi = jnp.max(x) + 40.0 * width

    def step(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        below = jnp.mean(jax.nn.sigmoid((mid - x) / width)) < q
        return jnp.where(below, mid, lo), jnp.where(below, hi, mid)

    lo, hi = jax.lax.fori_loop(0, BISECTIONS, step, (lo, hi))
    return 0.5 * (lo + hi)


@smooth_quantile.defjvp
def _smooth_quantile_jvp(q, width, primals, tangents):
    (x,), (dx,) = primals, tangents
    t = smooth_quantile(x, q, width)
    s = jax.nn.sigmoid((t - x) / width)
    weight = s * (1.0 - s)
    return t, jnp.sum(weight * dx) / jnp.sum(weight)
