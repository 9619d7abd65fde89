"""MPSP-RK4's Jacobian phase laid out other ways: what each costs against the shipped kernel.

The phase is the backward recursion of the batch-last update (`sff_jax._static_programming.
batch_last.chunk_update`): per step, the 6×9 Jacobian of the RK4 step by nine forward-mode
tangents, then W_k = W_{k+1}∂F_k/∂X_k and B_k = W_{k+1}∂F_k/∂U_k (thesis eq. b_coeff). The
shipped kernel computes the tangents inside the reverse scan, one step at a time, on a chunk of
G scenarios (`shipped` here is that recursion, written out as `chunk_update` has it). The
variants, each checked against it (largest relative difference printed), are timed as
multiples of the median of the shipped kernel's runs:

- `blocked T`: the Jacobians of T consecutive steps formed at once, vectorised over T × G
  (outside an inner scan of T steps that keeps only the products with W); T = N is "all the
  steps at once, outside the sequential scan";
- `unroll K`: the shipped scan unrolled K steps per trip;
- `reverse`: W_{k+1}·[∂F_k/∂X_k, ∂F_k/∂U_k] as six VJPs of the step (one per row of W: fewer
  flops on paper, six cotangents instead of nine tangents and no products with W);
- `--chunks`: the shipped kernel at other chunk sizes G (timed only).

    python benchmarks/jacobian_layouts.py [--N 2000] [--chunk 64] [--repeats 9]

One device (one core), thesis-mpsp-ecc with t_f = N s on the Kepler model as `sff-jax bench`;
ms per scenario (median of repeats, compile apart). Not a test: no thresholds.
"""

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
from roofline import _cpu_model  # benchmarks/ is the script's directory: on sys.path

from sff_jax._batch.bench import bench_scenarios
from sff_jax._batch.sweep import stack_params
from sff_jax._dynamics.discrete import DiscreteMap
from sff_jax._dynamics.model import get_model
from sff_jax._scenario.relative_orbit import initial_state
from sff_jax._static_programming import batch_last as bl
from sff_jax._static_programming.mpsp import initial_guess

MODEL = get_model("kepler")
FMAP = DiscreteMap(MODEL, "rk4")
STEP = bl.map_last(FMAP).step
N_X, N_U = 6, 3


def chunk_inputs(N: int, G: int):
    """(U (N, 3, G), states (N+1, 6, G), chiefs leaves (N, G), dyn leaves (G,), dt (G,)): the
    LQR guess of G bench scenarios and its RK4 rollout, batch last."""
    batch = stack_params(bench_scenarios(N, G))

    def one(q):
        dyn = q.dynamics
        chiefs = FMAP.chiefs(q.n_steps, dyn, q.dt)
        return (MODEL.initial_state(initial_state(q), dyn), chiefs, dyn, q.dt,
                initial_guess(FMAP, q, "lqr", None, chiefs, False))

    x0, chiefs, dyn, dt, U = (jax.tree.map(lambda a: jnp.moveaxis(a, 0, -1), v)
                              for v in jax.vmap(one)(batch))
    states = jax.jit(lambda U, x0, c, d, dt: bl.map_last(FMAP).rollout(x0, U, d, dt, c))(
        U, x0, chiefs, dyn, dt)
    return U, states, chiefs, dyn, dt


def _terminal_sensitivity(states, d):
    return jax.vmap(jax.jacfwd(MODEL.to_hill), in_axes=-1, out_axes=-1)(states[-1], d)


def _columns(chief, x, u, d, dt):
    """The 6×9 step Jacobian of every scenario (6, 9, ...) by nine JVPs."""
    basis = jnp.eye(N_X + N_U)
    shape = x.shape[1:]
    tx = jnp.broadcast_to(basis[:, :N_X].reshape((9, N_X) + (1,) * len(shape)), (9, N_X) + shape)
    tu = jnp.broadcast_to(basis[:, N_X:].reshape((9, N_U) + (1,) * len(shape)), (9, N_U) + shape)

    def column(a, b):
        return jax.jvp(lambda xx, uu: STEP(chief, xx, uu, d, dt), (x, u), (a, b))[1]

    return jnp.moveaxis(jax.vmap(column)(tx, tu), 0, 1)


def shipped(unroll: int = 1):
    """The shipped recursion (tangents inside the reverse scan), unrolled `unroll` steps."""
    def fn(U, states, c, d, dt):
        def back(W, xs):
            chief, x, u = xs
            cols = _columns(chief, x, u, d, dt)
            return bl.matmul_last(W, cols[:, :N_X]), bl.matmul_last(W, cols[:, N_X:])

        return jax.lax.scan(back, _terminal_sensitivity(states, d), (c, states[:-1], U),
                            reverse=True, unroll=unroll)[1]

    return fn


def blocked(T: int):
    """The Jacobians of T steps at once (vectorised over T × G), then T products with W."""
    def fn(U, states, c, d, dt):
        N, G = U.shape[0], U.shape[-1]
        K = N // T
        flat = jax.tree.map(lambda a: jnp.broadcast_to(a, (T,) + a.shape).reshape(T * G), d)
        dt_flat = jnp.broadcast_to(dt, (T, G)).reshape(T * G)

        def block(W, blk):
            xb, ub, cb = blk  # (T, 6, G), (T, 3, G), leaves (T, G)
            x = jnp.moveaxis(xb, 1, 0).reshape(N_X, T * G)
            u = jnp.moveaxis(ub, 1, 0).reshape(N_U, T * G)
            cols = _columns(jax.tree.map(lambda a: a.reshape(T * G), cb), x, u, flat, dt_flat)
            J = jnp.moveaxis(cols.reshape(N_X, N_X + N_U, T, G), 2, 0)  # (T, 6, 9, G)

            def back(W, Jk):
                return bl.matmul_last(W, Jk[:, :N_X]), bl.matmul_last(W, Jk[:, N_X:])

            return jax.lax.scan(back, W, J, reverse=True)

        blocks = (states[:-1].reshape(K, T, N_X, G), U.reshape(K, T, N_U, G),
                  jax.tree.map(lambda a: a.reshape((K, T) + a.shape[1:]), c))
        _, B = jax.lax.scan(block, _terminal_sensitivity(states, d), blocks, reverse=True)
        return B.reshape(N, 6, N_U, G)

    return fn


def reverse(U, states, c, d, dt):
    """W_{k+1}·[∂F_k/∂X_k, ∂F_k/∂U_k] as one VJP of the step per row of W."""
    def back(W, xs):
        chief, x, u = xs
        _, vjp = jax.vjp(lambda xx, uu: STEP(chief, xx, uu, d, dt), x, u)
        return jax.vmap(vjp)(W)

    return jax.lax.scan(back, _terminal_sensitivity(states, d), (c, states[:-1], U),
                        reverse=True)[1]


def measure(fn, args, repeats):
    """(ms per scenario, compile s, output) of `fn(*args)`."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs) / args[0].shape[-1] * 1e3, compile_s, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=2000)
    parser.add_argument("--chunk", type=int, default=bl.CHUNK)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--blocks", default="8,40,200,2000", help="block lengths T (divide N)")
    parser.add_argument("--chunks", default="16,32,64,128,256")
    args = parser.parse_args()
    print(f"CPU {_cpu_model()}, device {jax.devices()[0].device_kind} x1, "
          f"dtype {jnp.zeros(()).dtype}, jax {jax.__version__}, N {args.N}, chunk {args.chunk}, "
          f"medians of {args.repeats}, ms per scenario")
    inputs = chunk_inputs(args.N, args.chunk)
    # The shipped kernel runs first, after the variants and in the chunk sweep: the ratios are
    # against the median of those runs (the machine drifts by tens of percent between them).
    shipped_ms, compile_s, ref = measure(shipped(), inputs, args.repeats)
    shipped_runs = [shipped_ms]
    rows = []
    for name, fn in ([(f"blocked T = {T}", blocked(T))
                      for T in (int(v) for v in args.blocks.split(",")) if args.N % T == 0]
                     + [(f"unroll {k}", shipped(k)) for k in (2, 4)]
                     + [("reverse (6 VJPs per step)", reverse)]):
        t, c, out = measure(fn, inputs, args.repeats)
        rows.append((name, t, c, float(jnp.max(jnp.abs(out - ref)) / jnp.max(jnp.abs(ref)))))
    shipped_runs.append(measure(shipped(), inputs, args.repeats)[0])
    chunks = []
    for G in (int(v) for v in args.chunks.split(",")):
        t = measure(shipped(), chunk_inputs(args.N, G), args.repeats)[0]
        chunks.append((G, t))
        if G == args.chunk:
            shipped_runs.append(t)
    base = statistics.median(shipped_runs)
    runs = ", ".join(f"{t:.4f}" for t in shipped_runs)
    print(f"{'shipped (tangents in the scan)':<34} {base:8.4f}  compile {compile_s:4.1f} s  "
          f"(median of its runs {runs})")
    for name, t, c, diff in rows:
        print(f"{name:<34} {t:8.4f}  compile {c:4.1f} s  {t / base:5.2f}x shipped, "
              f"max rel diff {diff:.1e}")
    for G, t in chunks:
        print(f"{f'shipped, chunk {G}':<34} {t:8.4f}")

if __name__ == "__main__":
    main()
