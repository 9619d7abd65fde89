"""Checking a gradient against central finite differences (float64)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

FLOOR = 1e-4
"""Relative errors are taken against max(|gradient|, |finite difference|, FLOOR·|f(x)|/s_i),
s_i = max(|x_i|, scale_i): a derivative below 1e-4 of the output's own sensitivity scale
|f|/s_i counts as zero and is compared at that level. A converged solve reproduces f to
~1e-13 relative, so with the default step (1e-4·s_i) the finite difference's rounding noise
is ~1e-9·|f|/s_i, i.e. 1e-5 of the floor: exactly-zero derivatives (e.g. of the effort with
respect to the weights, which do not move the minimum-norm optimum) then check as ≤ 1e-5."""


@dataclasses.dataclass(frozen=True)
class GradientCheck:
    """Result of `check_gradient`; arrays of shape (k,) like x."""

    value: float
    """f(x)."""
    gradient: np.ndarray
    """The gradient under test (given, or `jax.grad(f)(x)`)."""
    finite_difference: np.ndarray
    """Central differences (f(x + h_i e_i) − f(x − h_i e_i))/(2h_i)."""
    relative_error: np.ndarray
    """|gradient − finite_difference| over the larger of the two per parameter (with a floor scaled
    by |f|, so a zero gradient is compared in absolute terms); inf where the gradient is not
    finite."""
    steps: np.ndarray
    """The finite-difference step h_i used for each parameter."""

    @property
    def max_relative_error(self) -> float:
        """The largest `relative_error` (0 for k = 0)."""
        return float(np.max(self.relative_error)) if self.relative_error.size else 0.0


def check_gradient(f, x, gradient=None, *, rel_step: float = 1e-4, scale=None,
                   vectorized: bool = True, evaluate=None) -> GradientCheck:
    """Compare the gradient of the scalar `f` at `x` (shape (k,)) with central differences.

    Step per parameter: h_i = rel_step · max(|x_i|, scale_i) (`scale` defaults to 1 for
    every parameter: pass the typical size of a parameter whose value may be 0 or tiny).
    The central difference's error is O(h²) and its rounding error O(ε|f|/h): 1e-4 balances
    them for smooth f evaluated to ~1e-14, as converged float64 solves are. `gradient`
    defaults to `jax.grad(f)(x)`. `vectorized=True` evaluates all 2k perturbed points as one
    `jax.vmap(f)` call (one compile); False calls f point by point (any Python f).
    `evaluate(points (M, k)) -> (M,)` replaces both (e.g. one jitted evaluator reused across
    checks, so that it compiles once).
    """
    x = jnp.asarray(x, dtype=jnp.float64)
    if x.ndim != 1:
        raise ValueError(f"x must be a 1-D array of parameters, got shape {x.shape}")
    k = x.shape[0]
    s = jnp.ones(k) if scale is None else jnp.broadcast_to(jnp.asarray(scale, jnp.float64), (k,))
    h = rel_step * jnp.maximum(jnp.abs(x), s)
    if gradient is None:
        gradient = jax.jit(jax.grad(f))(x)
    points = jnp.concatenate([x[None], x + jnp.diag(h), x - jnp.diag(h)])  # (2k + 1, k)
    if evaluate is None:
        evaluate = (jax.jit(jax.vmap(f)) if vectorized
                    else (lambda pts: np.array([float(f(p)) for p in pts])))
    values = np.asarray(evaluate(points), dtype=np.float64)
    f0, values = float(values[0]), values[1:]
    fd = (values[:k] - values[k:]) / (2 * np.asarray(h))
    g = np.asarray(gradient, dtype=np.float64)
    floor = FLOOR * abs(f0) / np.asarray(jnp.maximum(jnp.abs(x), s))
    denom = np.maximum(np.maximum(np.abs(g), np.abs(fd)), floor)
    rel = np.abs(g - fd) / np.where(denom > 0, denom, 1.0)
    rel = np.where(np.isfinite(g), rel, np.inf)
    return GradientCheck(value=f0, gradient=g, finite_difference=fd, relative_error=rel,
                         steps=np.asarray(h))
