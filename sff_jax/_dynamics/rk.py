"""One explicit Runge–Kutta step with the stages written out (diffrax's Butcher tableaux).

`diffrax.diffeqsolve` and the solvers' own `step` run the stages of a step in an internal
loop with the tableau indexed at run time; for a 6-state field that costs several µs per
Dopri8 step on a CPU, most of it loop machinery. For the thousands of short, fixed steps of
G-MPSP (one per control interval, forward and adjoint) the same tableau is applied here with
the stages unrolled and the coefficients as compile-time constants: the same arithmetic,
fused into straight-line code. Adaptive integration stays with diffrax.
"""

from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np


class _Tableaux(Mapping):
    """diffrax's tableaux by name, diffrax imported on first use (not with the package)."""

    _SOLVERS = {"dopri8": "Dopri8", "dopri5": "Dopri5", "tsit5": "Tsit5", "bosh3": "Bosh3"}

    def __getitem__(self, name: str):
        import diffrax

        return getattr(diffrax, self._SOLVERS[name]).tableau

    def __iter__(self):
        return iter(self._SOLVERS)

    def __len__(self) -> int:
        return len(self._SOLVERS)


TABLEAUX = _Tableaux()
"""Explicit tableaux by name: Dopri8 (order 8), Dopri5 and Tsit5 (order 5), Bosh3 (order 3)."""


def _axpy(y, h, coeffs, ks):
    """y + h Σ_j coeffs[j] k_j over pytrees, skipping zero coefficients."""
    terms = [(float(c), k) for c, k in zip(coeffs, ks, strict=False) if c != 0.0]
    if not terms:
        return y
    return jax.tree.map(lambda y_, *k_: y_ + h * sum(c * kk for (c, _), kk in zip(terms, k_,
                                                                                      strict=True)),
                        y, *[k for _, k in terms])


def stage_nodes(method: str) -> np.ndarray:
    """The stage times of `method` as fractions c_i of the step (c_1 = 0)."""
    return np.concatenate([[0.0], np.asarray(TABLEAUX[method].c)])


def rk_step(field: Callable, stage_args, y0, h, method: str = "dopri8"):
    """y(t0 + h) by one step of `method` for ẏ = field(arg_i, y), where `stage_args` holds,
    with a leading axis of one entry per stage, whatever the field needs at the stage time
    t0 + c_i h (`stage_nodes`): the time itself, or time-only quantities evaluated beforehand
    for all steps at once (a Keplerian chief's anomaly, which would otherwise cost a Kepler
    solve per stage inside the sequential loop). `y0` any pytree; `h` may be negative
    (backward in time). Returns the solution estimate of the tableau's `b_sol`."""
    tab = TABLEAUX[method]

    def arg(i):
        return jax.tree.map(lambda a: a[i], stage_args)

    ks = [field(arg(0), y0)]
    for i, a_row in enumerate(tab.a_lower):
        ks.append(field(arg(i + 1), _axpy(y0, h, np.asarray(a_row), ks)))
    return _axpy(y0, h, np.asarray(tab.b_sol), ks)


def rk_step_looped(field: Callable, stage_args, y0, h, method: str = "dopri8"):
    """`rk_step` with the stages as one `lax.fori_loop` over the tableau's rows (the slopes
    kept in a (stages, …) array): one copy of `field` in the program instead of one per
    stage. The same step to rounding (the stage sums run over every coefficient, zeros
    included); for fields long enough that the unrolled stages dominate the compile
    (`sff_jax._dynamics.discrete.STAGE_LOOP_MODELS`)."""
    tab = TABLEAUX[method]
    s = len(tab.a_lower) + 1
    a = np.zeros((s, s))
    for i, row in enumerate(tab.a_lower):
        a[i + 1, :len(row)] = row
    a, b = jnp.asarray(a), jnp.asarray(np.asarray(tab.b_sol, dtype=float))

    def stage(i, ks):
        y = jax.tree.map(lambda y_, k: y_ + h * jnp.tensordot(a[i], k, 1), y0, ks)
        k_i = field(jax.tree.map(lambda arg: jnp.asarray(arg)[i], stage_args), y)
        return jax.tree.map(lambda K, k: K.at[i].set(k), ks, k_i)

    ks = jax.tree.map(lambda y_: jnp.zeros((s, *jnp.shape(y_)), jnp.result_type(y_)), y0)
    ks = jax.lax.fori_loop(0, s, stage, ks)
    return jax.tree.map(lambda y_, k: y_ + h * jnp.tensordot(b, k, 1), y0, ks)
