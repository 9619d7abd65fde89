"""MPSP's batched update for second-order Hill models: only the acceleration rows are
differentiated, and every array is a tuple of per-component vectors over the batch.

For the Hill-frame models (`Model.second_order`), the vector field is f = (v, a(X) + U): the
position rows are the velocity, and the control adds to the acceleration. So ∂f/∂X has three
constant rows and three rows J = ∂a/∂X (3×6), and ∂f/∂U = [0; I]. Per step only J is
differentiated (six forward-mode products of the model's `acceleration`, one per state
component; the chief quantities enter as constants), and the products with the sensitivity
rows W are written out with that structure (thesis eq. b_coeff). For the Euler map (eq.
Euler_EQN3), F = X + Δt f, so B_k = Δt W_{k+1}[:, acc] and W_k = W_{k+1} + Δt W_{k+1} ∂f/∂X.
The sums A = Σ B_kB_kᵀ and b = Σ B_kU_k of eq. MPSP_CNTRL accumulate in the same reverse
scan. G-MPSP's backward adjoint (thesis ch. 7) gets the same treatment:
Ẇ = −W∂f/∂X = −W·[kinematic rows; J] and Ṡ = −W∂f/∂U = −W[:, acc] (`hill_adjoint_rhs`).

Layout: a state is a tuple of six arrays of shape (G,) (G scenarios of a chunk), W a tuple of
rows of such tuples (MPSP-Euler) or of its six columns, arrays (p, G) (G-MPSP's adjoint, whose
Runge–Kutta stages multiply the operation count), and no loop body ever stacks them into one
array: on XLA:CPU a stacked (6, G) array built inside a loop body is a concatenation the
vectoriser cannot see through, while written this way each step is one flat elementwise
kernel, about twice as fast as the dense-Jacobian kernel of
`sff_jax._static_programming.batch_last`. Same sums in another order: the results agree to
rounding (tested).

RK4 stays on the dense kernel: through its four stages the same structure no longer compiles to
one tight loop, while the dense kernel's nine tangents, batched, vectorise well. The layouts
tried and their times are in docs/performance.md (the batched Hill kernels' layouts).
"""

import jax
import jax.numpy as jnp

from sff_jax._common import small_linalg as small_linalg
from sff_jax._dynamics.discrete import DiscreteMap
from sff_jax._dynamics.rk import rk_step
from sff_jax._static_programming.iteration import closed_form_update_last, multipliers_last

ACC = (1, 3, 5)
"""Indices of the acceleration rows (ẍ, ÿ, z̈) in the Hill state [x, ẋ, y, ẏ, z, ż]."""


def _split(a):
    """(k, ...) array → tuple of its k leading slices."""
    return tuple(a[i] for i in range(a.shape[0]))


def second_order_field(model, chief, X: tuple, u: tuple, params) -> tuple:
    """f = (ẋ, a_x + u_x, ẏ, a_y + u_y, ż, a_z + u_z) of a second-order model as a component
    tuple, from `model.acceleration` (broadcasts over trailing batch axes)."""
    a = model.acceleration(chief, X, params)
    return (X[1], a[0] + u[0], X[3], a[1] + u[1], X[5], a[2] + u[2])


def acceleration_jacobian(model, chief, X: tuple, params) -> tuple:
    """J[a][j] = ∂a_a/∂X_j (3 × 6 nested tuples of arrays of X's shape), by one forward-mode
    product per state component (symbolic zeros where the acceleration does not depend on
    it)."""
    cols = []
    for j in range(len(X)):
        def along(xj, j=j):
            return model.acceleration(chief, X[:j] + (xj,) + X[j + 1:], params)

        tangent = jax.jvp(along, (X[j],), (jnp.ones_like(X[j]),))[1]
        cols.append(tangent)
    return tuple(tuple(cols[j][a] for j in range(len(X))) for a in range(3))


def rows_times_field_jacobian(M: tuple, J: tuple) -> tuple:
    """M ∂f/∂X for rows M (tuple of p rows of 6) and ∂f/∂X = [kinematic rows; J]: each row
    is `columns_times_field_jacobian` of its six entries."""
    return tuple(columns_times_field_jacobian(row, J) for row in M)


def euler_step_adjoint(model, params, dt, chief, x, u, W):
    """(W_k, B_k) of one Euler step from W = W_{k+1}: W + Δt W∂f/∂X and Δt W[:, acc]."""
    del u
    J = acceleration_jacobian(model, chief[0], x, params)
    WJ = rows_times_field_jacobian(W, J)
    W_k = tuple(tuple(w + dt * v for w, v in zip(rw, rj, strict=True))
                for rw, rj in zip(W, WJ, strict=True))
    return W_k, tuple(tuple(dt * row[i] for i in ACC) for row in W)


STEP_ADJOINTS = {"euler": euler_step_adjoint}
"""The discrete maps this kernel handles (see the module docstring for RK4)."""


def euler_rollout(model, params, dt, x0: tuple, U: tuple, chiefs, history: bool = True):
    """X_0…X_{N−1} and X_N of the Euler map (eq. Euler_EQN3) as component tuples: six
    arrays (N, G) (None with `history=False`) and six (G,), from `x0` (six (G,)) under `U`
    (three (N, G))."""

    def advance(x, cu):
        (chief,), u = cu
        f = second_order_field(model, chief, x, u, params)
        return tuple(xi + dt * fi for xi, fi in zip(x, f, strict=True)), x if history else None

    x_N, xs = jax.lax.scan(advance, x0, (chiefs, U))
    return xs, x_N


def hill_chunk_terminal(fmap: DiscreteMap, U, x0, chiefs, dyn, dt):
    """X_N (6, G) of G scenarios under `U` (N, 3, G) from `x0` (6, G), Euler map, batch last
    (component tuples inside the loop)."""
    U_seq = tuple(U[:, i] for i in range(U.shape[1]))
    _, x_N = euler_rollout(fmap.model, dyn, dt, _split(x0), U_seq, chiefs, history=False)
    return jnp.stack(x_N)


def hill_chunk_update(fmap: DiscreteMap, U, x0, dY, chiefs, dyn, dt, r_k, limits=None):
    """One MPSP update for G scenarios of a second-order model, arrays batch last (the
    signature of `sff_jax._static_programming.batch_last.chunk_update` without its `states`:
    this kernel rolls out itself, fused with its adjoint): `U` (N, 3, G), `x0` (6, G),
    `dY` (p, G), `chiefs` leaves (N, G), `dyn` leaves (G,), `dt` and `r_k` (G,). The states
    under `U` are rolled out here, as component tuples. `limits`: as `chunk_update`'s.

    **Returns:** U_new (N, 3, G), cond₁(A_λ) (G,), infeasible (G,).
    """
    model = fmap.model
    step_adjoint = STEP_ADJOINTS[fmap.scheme]
    U_seq = tuple(U[:, i] for i in range(U.shape[1]))
    xs, x_N = euler_rollout(model, dyn, dt, _split(x0), U_seq, chiefs)
    W_N = jax.vmap(jax.jacfwd(model.to_hill), in_axes=-1, out_axes=-1)(jnp.stack(x_N), dyn)
    zero = jnp.zeros_like(dt)

    def back(carry, xs):
        W, A, b = carry
        chief, x, u = xs
        W_k, B_k = step_adjoint(model, dyn, dt, chief, x, u, W)
        return (W_k, *_accumulate(A, b, B_k, u)), B_k

    init = _initial_carry(W_N, zero)
    (_, A_rows, b_rows), B = jax.lax.scan(back, init, (chiefs, xs, U_seq), reverse=True)
    return _closed_form(B, A_rows, b_rows, dY, r_k, limits, U)


def _initial_carry(W_N, zero):
    """(W_N as row tuples, zero lower triangle of A, zero b) for the reverse scans."""
    p = W_N.shape[0]
    return (tuple(_split(W_N[r]) for r in range(p)),
            tuple(tuple(zero for _ in range(r + 1)) for r in range(p)),
            tuple(zero for _ in range(p)))


def _accumulate(A, b, B_k, u):
    """A + B_kB_kᵀ (lower triangle) and b + B_kU_k (eq. MPSP_CNTRL's sums), row tuples."""
    p = len(b)
    A = tuple(tuple(A[r][s] + B_k[r][0] * B_k[s][0] + B_k[r][1] * B_k[s][1]
                    + B_k[r][2] * B_k[s][2] for s in range(r + 1)) for r in range(p))
    b = tuple(b[r] + B_k[r][0] * u[0] + B_k[r][1] * u[1] + B_k[r][2] * u[2]
              for r in range(p))
    return A, b


def _closed_form(B, A_rows, b_rows, dY, r_k, limits=None, U=None):
    """Eq. MPSP_CNTRL from B (rows of three (N, G) arrays) and the accumulated lower triangle
    of A = Σ B_kB_kᵀ and b = Σ B_kU_k. **Returns:** U_new (N, 3, G), cond₁(A_λ) (G,),
    infeasible (G,). (Unbounded, B stays in rows: stacking it would copy the (N, p, 3, G)
    history once more; the bounded subproblem stacks it.)"""
    p = len(b_rows)
    A_acc = jnp.stack([jnp.stack([A_rows[max(r, s)][min(r, s)] for s in range(p)])
                       for r in range(p)])
    b_acc = jnp.stack(b_rows)
    if limits is not None:
        B_arr = jnp.stack([jnp.stack(B[r], axis=1) for r in range(p)], axis=1)  # (N, p, 3, G)
        return closed_form_update_last(B_arr, dY, r_k, A_acc, b_acc, limits, U)
    nu, cond = multipliers_last(dY, r_k, A_acc, b_acc)
    U_new = [sum(B[r][a] * nu[r] for r in range(p)) / r_k for a in range(3)]
    return jnp.stack(U_new, axis=1), cond, jnp.zeros(cond.shape, dtype=bool)


def columns_times_field_jacobian(Wc: tuple, J: tuple) -> tuple:
    """W ∂f/∂X for W given by its six columns (arrays (p, ...)) and ∂f/∂X = [kinematic rows;
    J]: column j is Σ_a W[:, ACC_a] J[a][j], plus W[:, j − 1] for a velocity index j."""
    out = []
    for j in range(len(Wc)):
        s = Wc[ACC[0]] * J[0][j] + Wc[ACC[1]] * J[1][j] + Wc[ACC[2]] * J[2][j]
        out.append(s + Wc[j - 1] if j % 2 else s)
    return tuple(out)


def hill_adjoint_rhs(model, params, chief, y, u):
    """(Ẋ, Ẇ, Ṡ) = (f, −W∂f/∂X, −W∂f/∂U) of G-MPSP's backward adjoint (see
    `sff_jax._static_programming.gmpsp._adjoint_rhs`) for a second-order model: X six component
    arrays (G,),
    W and S by their columns (six and three arrays (p, G)); ∂f/∂X = [kinematic rows; J] with
    J from `acceleration_jacobian`, ∂f/∂U = [0; I]."""
    x, Wc, _ = y
    J = acceleration_jacobian(model, chief, x, params)
    return (second_order_field(model, chief, x, u, params),
            tuple(-c for c in columns_times_field_jacobian(Wc, J)),
            tuple(-Wc[i] for i in ACC))


def hill_gmpsp_chunk_update(model, method: str, U, states, dY, chiefs, dyn, dt, r_k,
                            limits=None):
    """`sff_jax._static_programming.gmpsp.gmpsp_chunk_update` for a second-order model: the same
    backward
    adjoint (one `method` step per interval, state re-anchored at X_{k+1}), with the
    structured right-hand side `hill_adjoint_rhs`; the state as component arrays, W and S as
    columns (p, G) (a sixth of the operations of a per-entry layout: same speed, compiles in
    about two thirds of the time), A = Σ B_kB_kᵀ and b = Σ B_kU_k accumulated in the scan."""
    n = states.shape[1]
    W_N = jax.vmap(jax.jacfwd(model.to_hill), in_axes=-1, out_axes=-1)(states[-1], dyn)
    U_seq = tuple(U[:, i] for i in range(U.shape[1]))
    x_next = tuple(states[1:, i] for i in range(n))
    zero_col = jnp.zeros_like(W_N[:, 0])

    def back(carry, xs):
        Wc, A, b = carry
        u, x1, chief = xs
        y0 = (x1, Wc, (zero_col,) * len(u))
        _, W_k, B_k = rk_step(lambda c, y: hill_adjoint_rhs(model, dyn, c, y, u), chief, y0,
                              -dt, method)
        A = A + sum(B_a[:, None] * B_a[None] for B_a in B_k)
        b = b + sum(B_a * u_a for B_a, u_a in zip(B_k, u, strict=True))
        return (W_k, A, b), jnp.stack(B_k, axis=1)

    init = (tuple(W_N[:, j] for j in range(n)), zero_col[:, None] * zero_col[None], zero_col)
    (_, A_acc, b_acc), B = jax.lax.scan(back, init, (U_seq, x_next, chiefs), reverse=True)
    return closed_form_update_last(B, dY, r_k, A_acc, b_acc, limits, U)
