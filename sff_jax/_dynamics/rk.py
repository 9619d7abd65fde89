"""One explicit Runge–Kutta step with the stages written out (diffrax's Butcher tableaux).

`diffrax.diffeqsolve` and the solvers' own `step` run the stages of a step in an internal
loop with the tableau indexed at run time; for a 6-state field that costs several µs per
Dopri8 step on a CPU, most of it loop machinery. For the thousands of short, fixed steps of
G-MPSP (one per control interval, forward and adjoint) the same tableau is applied here with
the stages unrolled and the coefficients as compile-time constants: the same arithmetic,
fused into straight-line code. Adaptive integration stays with diffrax.
"""

from collections.abc import Callable

import diffrax
import jax
import numpy as np

TABLEAUX = {"dopri8": diffrax.Dopri8.tableau, "dopri5": diffrax.Dopri5.tableau,
            "tsit5": diffrax.Tsit5.tableau, "bosh3": diffrax.Bosh3.tableau}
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
