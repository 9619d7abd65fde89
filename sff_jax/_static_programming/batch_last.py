"""MPSP's sensitivities and update for a batch of scenarios, with the batch as the last axis.

Under plain `jax.vmap`, the backward recursion W_k = W_{k+1}∂F_k/∂X_k carries (batch, p, n)
arrays whose innermost axis has 6 entries, and every per-step product becomes a batched 6×6
matrix product: on a CPU the time goes to shuffling, not arithmetic (3.4 ms per iteration per
scenario at N = 2000, Euler, batch 64, against 1.2 ms for one scenario alone). Here the
batch is the last (contiguous) axis instead: per step, the Jacobian columns of all scenarios
come from n + m forward-mode products (`jax.jvp` against the basis tangents) and the products
with W are written out as sums of elementwise products over the middle index, which XLA fuses
into a few vectorised loops. The batch is cut into chunks of `CHUNK` scenarios (padded with
copies of the last one) so that one step's arrays stay in the first-level cache; chunks run
one after another (`lax.map`).

`batch_last(single, chunk_kernel)` wraps any one-scenario function with
`jax.custom_batching.custom_vmap`: called for one scenario it is the one-scenario code; under
`vmap` it runs the chunk kernel. `batched_iterations` is MPSP's whole iteration this way: on
each chunk the loop runs with the batch last and calls `chunk_update` (this kernel, or, for the
second-order Hill models under the Euler map, the acceleration-rows kernel of
`sff_jax._static_programming.hill_kernel`) and `chunk_evaluate` (its evaluation of Y_N) directly,
so nothing is
transposed inside the loop; G-MPSP's iteration runs the same way (`iterations_batch_last`)
with its fixed-step forward rollout and its adjoint kernel. The results are the same sums in
another order (agreement to rounding, tested).

The states the update linearises about are the ones the previous evaluation of Y_N rolled
out: the iteration's carry holds them, batch last inside each chunk, so each iteration
integrates the map once (the Euler map of the Hill models keeps its fused kernel, which rolls
out inside the update and evaluates only X_N).
"""

from typing import ClassVar

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

from sff_jax._dynamics.discrete import DiscreteMap
from sff_jax._dynamics.model import Model
from sff_jax._static_programming.hill_kernel import STEP_ADJOINTS as HILL_SCHEMES
from sff_jax._static_programming.hill_kernel import (
    hill_chunk_terminal,
    hill_chunk_update,
    second_order_field,
)
from sff_jax._static_programming.iteration import (
    IterationOptions,
    closed_form_update_last,
    iterate,
)

CHUNK = 64
"""Scenarios per chunk of the batch-last kernel."""


def matmul_last(a, b):
    """(p, n, B) × (n, m, B) → (p, m, B): one matrix product per batch entry, as an explicit
    sum over n of broadcast elementwise products (fused, vectorised over B)."""
    out = a[:, 0, None, :] * b[None, 0, :, :]
    for i in range(1, a.shape[1]):
        out = out + a[:, i, None, :] * b[None, i, :, :]
    return out


def field_last(model):
    """The model's vector field for G scenarios at once, batch last: `(chief, X (n, G),
    U (m, G), params) -> Ẋ (n, G)`. For the second-order Hill models it is written from
    `model.acceleration`, which broadcasts over the batch (one stack of the six rows); for
    others, the field vmapped over the last axis."""
    if model.second_order:
        def field(chief, X, U, params):
            return jnp.stack(second_order_field(model, chief, tuple(X[i] for i in range(6)),
                                                tuple(U[i] for i in range(3)), params))

        return field
    return jax.vmap(model.field, in_axes=-1, out_axes=-1)


def map_last(fmap: DiscreteMap) -> DiscreteMap:
    """The discrete map on `field_last`: its `step`, `rollout` and `terminal` then take
    arrays with the batch as the last axis (G scenarios at once)."""
    return DiscreteMap(model_last(fmap.model), fmap.scheme)


def model_last(model: Model) -> Model:
    """`model` with `field_last` as its vector field (for code written on `Model.field`)."""
    return _BatchLastModel(model)


class _BatchLastModel(Model):
    """A model whose `field` is `field_last(model)` (the discrete map's stages unchanged)."""

    inner: Model
    name: ClassVar[str] = "batch-last"
    state_dim: ClassVar[int] = 0
    description: ClassVar[str] = "batch-last view of a model"

    def field(self, chief, x, U, params):
        return field_last(self.inner)(chief, x, U, params)


def update_last(B, U, dY, r_k, limits=None):
    """The closed-form update (thesis eq. MPSP_CNTRL) from the sensitivities `B` (N, p, m, G)
    at the controls `U` (N, m, G), batch last: the sums A = Σ B_kB_kᵀ and b = Σ B_kU_k as
    fused reductions over k (accumulating them inside the scan was slower), then
    `closed_form_update_last`."""
    A_acc = (B[:, :, None] * B[:, None]).sum(axis=(0, 3))
    b_acc = (B * U[:, None]).sum(axis=(0, 2))
    return closed_form_update_last(B, dY, r_k, A_acc, b_acc, limits, U)


def chunk_update(fmap: DiscreteMap, U, states, x0, dY, chiefs, dyn, dt, r_k, limits=None):
    """One MPSP update for G scenarios, all arrays batch last: `U` (N, m, G), `states`
    (N+1, n, G) under `U` (from `chunk_evaluate`), `x0` (n, G), `dY` (p, G), `chiefs` leaves
    (N, G), `dyn` leaves (G,), `dt` and `r_k` (G,), `limits` (`ControlLimits` with `u_max`
    (G,), or None).

    B_k from `chunk_sensitivities`, then `update_last`.
    """
    del x0
    return update_last(chunk_sensitivities(fmap, U, states, chiefs, dyn, dt), U, dY, r_k,
                       limits)


def chunk_sensitivities(fmap: DiscreteMap, U, states, chiefs, dyn, dt):
    """B_k = ∂Y_N/∂U_k (N, p, m, G) of G scenarios, batch last (arguments as
    `chunk_update`'s): W_N = ∂h/∂X_N, then per step, in one reverse scan, the columns of
    ∂F_k/∂X_k and ∂F_k/∂U_k by n + m JVPs, B_k = W_{k+1}∂F_k/∂U_k, W_k = W_{k+1}∂F_k/∂X_k
    (thesis eq. b_coeff)."""
    fmap_last = map_last(fmap)
    n, m, G = states.shape[1], U.shape[1], U.shape[-1]
    step = fmap_last.step
    W_N = jax.vmap(jax.jacfwd(fmap.model.to_hill), in_axes=-1, out_axes=-1)(states[-1], dyn)
    basis = jnp.eye(n + m)
    tangent_x = jnp.broadcast_to(basis[:, :n, None], (n + m, n, G))
    tangent_u = jnp.broadcast_to(basis[:, n:, None], (n + m, m, G))

    def back(W, xs):
        chief, x, u = xs

        def column(tx, tu):
            return jax.jvp(lambda xx, uu: step(chief, xx, uu, dyn, dt), (x, u), (tx, tu))[1]

        cols = jnp.moveaxis(jax.vmap(column)(tangent_x, tangent_u), 0, 1)  # (n, n+m, G)
        B_k = matmul_last(W, cols[:, n:])  # (p, m, G)
        return matmul_last(W, cols[:, :n]), B_k

    _, B = jax.lax.scan(back, W_N, (chiefs, states[:-1], U), reverse=True)  # (N, p, m, G)
    return B


def _to_chunks(x, size, chunk):
    """(size, ...) → (C, ..., chunk), padding with copies of the last entry."""
    c = -(-size // chunk)
    pad = c * chunk - size
    if pad:
        x = jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad,) + x.shape[1:])])
    return jnp.moveaxis(x.reshape((c, chunk) + x.shape[1:]), 1, -1)


def _from_chunks(x, size):
    """(C, ..., chunk) → (size, ...)."""
    x = jnp.moveaxis(x, -1, 1)
    return x.reshape((-1,) + x.shape[2:])[:size]


def batch_last(single, chunk_kernel):
    """`single(*args) -> outputs` for one scenario, made to run `chunk_kernel(*args)` (every
    argument and output with the batch as its last axis, `CHUNK` scenarios at a time) when
    vmapped (`jax.custom_batching.custom_vmap`). Unbatched arguments are broadcast."""

    @custom_vmap
    def fn(*args):
        return single(*args)

    @fn.def_vmap
    def rule(axis_size, in_batched, *args):
        args = jax.tree.map(
            lambda a, batched: a if batched else jnp.broadcast_to(a, (axis_size,) + jnp.shape(a)),
            args, tuple(in_batched))
        chunk = min(CHUNK, axis_size)
        chunked = jax.tree.map(lambda a: _to_chunks(a, axis_size, chunk), args)
        out = jax.lax.map(lambda a: chunk_kernel(*a), chunked)
        out = jax.tree.map(lambda o: _from_chunks(o, axis_size), out)
        return out, jax.tree.map(lambda _: True, out)

    return fn


def chunk_terminal(fmap: DiscreteMap, U, x0, chiefs, dyn, dt):
    """Y_N = h(X_N) (p, G) of G scenarios under `U` (N, m, G), batch last, for the Hill
    models' Euler map (component tuples inside the loop; only X_N is kept)."""
    x_N = hill_chunk_terminal(fmap, U, x0, chiefs, dyn, dt)
    return jax.vmap(fmap.model.to_hill, in_axes=-1, out_axes=-1)(x_N, dyn)


def chunk_evaluate(fmap: DiscreteMap, U, x0, chiefs, dyn, dt):
    """(states, Y_N) of G scenarios under `U` (N, m, G), batch last: the states (N+1, n, G)
    the next update linearises about, or `()` for the fused Hill/Euler kernel, which rolls
    out inside its update and here evaluates only X_N."""
    if _hill(fmap):
        return (), chunk_terminal(fmap, U, x0, chiefs, dyn, dt)
    states = map_last(fmap).rollout(x0, U, dyn, dt, chiefs)
    return states, jax.vmap(fmap.model.to_hill, in_axes=-1, out_axes=-1)(states[-1], dyn)


def batched_iterations(fmap: DiscreteMap, single_update, options: IterationOptions,
                       batched: bool = True, unrolled: bool = False):
    """`iterations(U0, x0, chiefs, dyn, dt, r_k, target, limits) -> IterationResult`: MPSP's
    whole iteration (`sff_jax._static_programming.iteration.iterate`) from the guess `U0`
    (N, m) towards `target` (p,) within `limits` (None: unbounded), with
    `single_update(U, states, x0, dY, chiefs, dyn, dt, r_k, limits) -> (U_new, cond,
    infeasible)` and the discrete map's terminal output h(X_N) as the evaluation. The
    evaluation's states (N+1, n) under U are carried to the next update (`states`), so the map
    is integrated once per iteration; under `vmap`, the Hill models' Euler map, whose fused
    kernel rolls out inside its update, carries `()` instead (`chunk_evaluate`). The result's
    `model_states` are the states under the final controls, or `()` for that kernel.

    Under `vmap` (`batched=True`) the iteration itself runs batch last, one chunk of `CHUNK`
    scenarios at a time, calling the chunk kernels (`chunk_update` or `hill_chunk_update`,
    `chunk_evaluate`) directly (`iterations_batch_last`). `batched=False`: the one-scenario
    iteration alone (plain `vmap`); `unrolled=True`: its fixed-length, differentiable form
    (`iterate`), one scenario only.
    """
    fused = batched and _hill(fmap)  # the Hill/Euler chunk kernel rolls out in its update

    def single_evaluate(U, x0, chiefs, dyn, dt):
        if fused:  # the same carry as the fused chunk kernel's
            return (), fmap.model.to_hill(fmap.terminal(x0, U, dyn, dt, chiefs), dyn)
        states = fmap.rollout(x0, U, dyn, dt, chiefs)
        return states, fmap.model.to_hill(states[-1], dyn)

    if _hill(fmap):
        def kernel(U, states, *args):
            return hill_chunk_update(fmap, U, *args)
    else:
        def kernel(*args):
            return chunk_update(fmap, *args)
    return iterations_batch_last(single_evaluate, single_update,
                                 lambda *a: chunk_evaluate(fmap, *a), kernel, options,
                                 batched=batched, unrolled=unrolled)


def iterations_batch_last(single_evaluate, single_update, chunk_evaluate, chunk_update,
                          options: IterationOptions, batched: bool = True,
                          unrolled: bool = False):
    """`iterations(U0, x0, chiefs, dyn, dt, r_k, target, limits) -> IterationResult`: the
    MPSP/G-MPSP iteration (`iterate`) with `evaluate(U, x0, chiefs, dyn, dt) -> (states,
    Y_N)` and `update(U, states, x0, dY, chiefs, dyn, dt, r_k, limits) -> (U_new, cond,
    infeasible)` (`chiefs`: whatever pytree of chief quantities the two need).

    For one scenario, or under a plain `vmap` with `batched=False`, the loop calls the
    one-scenario functions. Under `vmap` (`batched=True`) the loop itself runs batch last on
    each chunk of `CHUNK` scenarios (`batch_last`) and calls the chunk functions, whose every
    argument and output has the batch as its last axis: the loop carries the controls as
    (N, m, G), so the inputs (the chief values above all) are laid out batch last once per
    solve, not once per update and evaluation as when only the update and the evaluation are
    `batch_last` functions inside a vmapped loop (XLA does not hoist those transposes out of
    the loop). Each chunk stops when its own scenarios are done; the results are the same sums
    as the one-scenario code (to rounding). `unrolled=True`: the fixed-length, differentiable
    form of the one-scenario loop.
    """
    def driver(evaluate, update):
        def iterations(U0, x0, chiefs, dyn, dt, r_k, target, limits):
            return iterate(U0, lambda U: evaluate(U, x0, chiefs, dyn, dt),
                           lambda U, states, dY: update(U, states, x0, dY, chiefs, dyn, dt,
                                                        r_k, limits),
                           target, dt, options, unrolled=unrolled)

        return iterations

    single = driver(single_evaluate, single_update)
    if not batched:
        return single
    return batch_last(single, driver(chunk_evaluate, chunk_update))


def batched_linear_feedback_rollout(fmap: DiscreteMap, batched: bool = True):
    """`rollout(K, ref, x0, chiefs, dyn, dt) -> U` (N, m): the controls of the closed loop
    U_k = −K·h(X_k) + ref_k, X_{k+1} = F_k(X_k, U_k) through the discrete map (h the model's
    Hill output; `K` (m, 6), `ref` (N, m)), one scan; batch last (chunked) when vmapped
    (`batched=False`: the one-scenario scan alone, which reverse mode can differentiate)."""
    single = _closed_loop(fmap, fmap.model.to_hill, jnp.matmul)
    if not batched:
        return single
    chunk = _closed_loop(map_last(fmap),
                         jax.vmap(fmap.model.to_hill, in_axes=-1, out_axes=-1),
                         lambda K, X: (K * X[None]).sum(axis=1))
    return batch_last(single, chunk)


def _closed_loop(fmap: DiscreteMap, to_hill, matvec):
    """The scan of `batched_linear_feedback_rollout` for one layout (one scenario, or batch
    last with `map_last`, the vmapped Hill output and a broadcast matrix-vector product)."""
    def rollout(K, ref, x0, chiefs, dyn, dt):
        def step(x, chief_ref):
            chief, r = chief_ref
            u = r - matvec(K, to_hill(x, dyn))
            return fmap.step(chief, x, u, dyn, dt), u

        return jax.lax.scan(step, x0, (chiefs, ref))[1]

    return rollout


def _hill(fmap: DiscreteMap) -> bool:
    return fmap.model.second_order and fmap.scheme in HILL_SCHEMES
