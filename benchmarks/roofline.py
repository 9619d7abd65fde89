"""Roofline account of one MPSP / G-MPSP iteration: flops, bytes and time per phase.

Each phase of the batch-last chunk kernels (`sff_jax._static_programming.batch_last`,
`hill_kernel`, `gmpsp`) is compiled on its own for one chunk of G scenarios (default: the
kernels' chunk, 64) on the benchmark problem (thesis-mpsp-ecc, t_f = N s, Δt = 1 s, e over
[0.05, 0.3], Kepler model as `sff-jax bench`), and timed (median of repeats, compile apart).
Per phase and per scenario it prints:

- `Mflop`: the phase's arithmetic counted from its jaxpr (`count_flops`: scan bodies times
  their lengths, a `dot_general` as 2·M·N·K; XLA's `cost_analysis` counts a loop body once),
  divided by G; `k trans`: its square roots and other transcendental calls (thousands);
- `MB mem`: the arrays that must cross main memory (the (N, ...) histories the phase reads and
  writes; a chunk's history of states or B_k is MBs, far above the L2 cache), per scenario;
- `ms`, `GFLOP/s` and `GB/s` achieved, and which bound the phase is nearer: compute
  (`--peak-gflops`, default 16 GFLOP/s/core, about a third of an AVX2 core's FMA peak: these
  kernels are chains of dependent products over 64-wide vectors) or memory (`--peak-gbs`,
  default 8 GB/s/core). Both ceilings are stated assumptions, not measurements: the table's
  job is to show where each phase stands against the other phases and its own arithmetic.

    python benchmarks/roofline.py [--N 2000] [--chunk 64] [--repeats 5]

Runs on one device (one core); the kernels run chunks independently, so two cores divide the
per-scenario times by about two (`sff-jax bench` measures that). Not a test: no thresholds.
"""

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._batch.bench import bench_scenarios
from sff_jax._batch.sweep import stack_params
from sff_jax._dynamics.discrete import DiscreteMap
from sff_jax._dynamics.model import get_model
from sff_jax._runtime.environment import cpu_model
from sff_jax._scenario.relative_orbit import initial_state, target_state
from sff_jax._static_programming import batch_last as bl
from sff_jax._static_programming import gmpsp as gm
from sff_jax._static_programming import hill_kernel as hk
from sff_jax._static_programming.iteration import closed_form_update_last
from sff_jax._static_programming.mpsp import initial_guess

ARITHMETIC = {"add", "sub", "mul", "div", "neg", "max", "min", "abs", "square", "sign",
              "select_n", "rem", "floor", "ceil", "round", "clamp", "integer_pow"}
TRANSCENDENTAL = {"sqrt", "rsqrt", "cbrt", "exp", "exp2", "log", "log1p", "sin", "cos", "tan",
                  "atan2", "asin", "acos", "atan", "pow", "tanh", "logistic", "erf"}


def count_flops(jaxpr, scale: float = 1.0) -> tuple[float, float]:
    """(arithmetic flops, transcendental calls) of a closed jaxpr, loops counted with their
    trip counts (`scan` lengths; `while` bodies once: the phases here have none), a
    `dot_general` as 2·M·N·K, a reduction as one flop per input element."""
    flops = trans = 0.0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        out = sum(float(np.prod(v.aval.shape)) for v in eqn.outvars if hasattr(v.aval, "shape"))
        if name in ARITHMETIC:
            flops += scale * out
        elif name in TRANSCENDENTAL:
            trans += scale * out
        elif name == "dot_general":
            (contract, _), _ = eqn.params["dimension_numbers"]
            k = float(np.prod([eqn.invars[0].aval.shape[d] for d in contract]))
            flops += scale * 2.0 * out * k
        elif name.startswith("reduce_") or name in ("argmax", "argmin", "cumsum"):
            flops += scale * sum(float(np.prod(v.aval.shape)) for v in eqn.invars)
        inner = scale * (eqn.params["length"] if name == "scan" else 1)
        for param in eqn.params.values():
            for sub in (param if isinstance(param, tuple | list) else (param,)):
                body = getattr(sub, "jaxpr", None)
                if body is not None and hasattr(body, "eqns"):
                    f, t = count_flops(body, inner)
                    flops, trans = flops + f, trans + t
                elif hasattr(sub, "eqns"):
                    f, t = count_flops(sub, inner)
                    flops, trans = flops + f, trans + t
    return flops, trans


def _measure(fn, args, repeats):
    compiled = jax.jit(fn).lower(*args).compile()
    flops, trans = count_flops(jax.make_jaxpr(fn)(*args).jaxpr)
    jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs), flops, trans, compiled(*args)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=2000)
    parser.add_argument("--chunk", type=int, default=bl.CHUNK)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--peak-gflops", type=float, default=16.0)
    parser.add_argument("--peak-gbs", type=float, default=8.0)
    args = parser.parse_args()
    N, G = args.N, args.chunk
    print(f"CPU {cpu_model()}, device {jax.devices()[0].device_kind} x1, "
          f"dtype {jnp.zeros(()).dtype}, jax {jax.__version__}, N {N}, chunk {G}, "
          f"medians of {args.repeats}")
    scenarios = bench_scenarios(N, G)
    batch = stack_params(scenarios)
    model = get_model("kepler")
    f8 = 8.0

    def per_scenario_inputs(q, scheme):
        fmap = DiscreteMap(model, scheme)
        dyn = q.dynamics
        x0 = model.initial_state(initial_state(q), dyn)
        chiefs = fmap.chiefs(q.n_steps, dyn, q.dt)
        U0 = initial_guess(fmap, q, "lqr", None, chiefs, False)
        return x0, chiefs, dyn, q.dt, q.dt * q.r_weight, U0, target_state(q)

    rows = []

    def report(method, phase, fn, inputs, mem_arrays):
        t, flops, trans, out = _measure(fn, inputs, args.repeats)
        mem = sum(int(np.prod(s)) for s in mem_arrays) * f8 / G
        rows.append((method, phase, flops / G / 1e6, trans / G / 1e3, mem / 1e6, t / G * 1e3,
                     flops / t / 1e9, mem * G / t / 1e9))
        return out

    # --- MPSP: RK4 on the dense batch-last kernel (`batch_last.chunk_update`), Euler on the
    # acceleration-rows kernel (`hill_kernel.hill_chunk_update`) ------------------------
    def mpsp_phases(scheme):
        fmap = DiscreteMap(model, scheme)
        fl = bl.map_last(fmap)
        x0, chiefs, dyn, dt, r_k, U, target = (
            jax.tree.map(lambda a: jnp.moveaxis(a, 0, -1), v)
            for v in jax.vmap(lambda q: per_scenario_inputs(q, scheme))(batch))
        n, m = x0.shape[0], U.shape[1]
        chief_leaves = sum(int(np.prod(a.shape)) for a in jax.tree.leaves(chiefs))
        name = f"mpsp-{scheme}"
        dY = jnp.zeros((6, G))

        def terminal(U, x0, c, d, dt):
            return bl.chunk_terminal(fmap, U, x0, c, d, dt)

        if scheme == "euler":
            def euler_update(U, x0, dY, c, d, dt, r_k):
                return hk.hill_chunk_update(fmap, U, x0, dY, c, d, dt, r_k)[0]

            report(name, "rollout + adjoint + sums + update", euler_update,
                   (U, x0, dY, chiefs, dyn, dt, r_k),
                   [(N, m, G), (chief_leaves,), (N, n, G), (N, 6, m, G), (N, m, G)])
            report(name, "terminal (X_N only)", terminal, (U, x0, chiefs, dyn, dt),
                   [(N, m, G), (chief_leaves,)])
            return
        # the evaluation of Y_N is this rollout; its states go to the next update
        states = report(name, "evaluation: rollout (states, Y_N)", lambda U, x0, c, d, dt:
                        fl.rollout(x0, U, d, dt, c), (U, x0, chiefs, dyn, dt),
                        [(N, m, G), (chief_leaves,), (N + 1, n, G)])
        basis = jnp.eye(n + m)
        tx = jnp.broadcast_to(basis[:, :n, None], (n + m, n, G))
        tu = jnp.broadcast_to(basis[:, n:, None], (n + m, m, G))

        def back_scan(U, states, c, d, dt):
            W_N = jax.vmap(jax.jacfwd(model.to_hill), in_axes=-1, out_axes=-1)(states[-1], d)

            def back(W, xs):
                chief, x, u = xs

                def column(a, b):
                    return jax.jvp(lambda xx, uu: fl.step(chief, xx, uu, d, dt), (x, u),
                                   (a, b))[1]

                cols = jnp.moveaxis(jax.vmap(column)(tx, tu), 0, 1)
                return bl.matmul_last(W, cols[:, :n]), bl.matmul_last(W, cols[:, n:])

            return jax.lax.scan(back, W_N, (c, states[:-1], U), reverse=True)[1]

        B = report(name, "Jacobians + recursion (B_k)", back_scan,
                   (U, states, chiefs, dyn, dt),
                   [(N + 1, n, G), (N, m, G), (chief_leaves,), (N, 6, m, G)])

        def sums(B, U):
            return ((B[:, :, None] * B[:, None]).sum(axis=(0, 3)),
                    (B * U[:, None]).sum(axis=(0, 2)))

        A_acc, b_acc = report(name, "sums A = ΣBBᵀ, b = ΣBU", sums, (B, U),
                              [(N, 6, m, G), (N, m, G)])
        report(name, "closed-form update", lambda B, dY, r_k, A, b, U:
               closed_form_update_last(B, dY, r_k, A, b, None, U)[0],
               (B, dY, r_k, A_acc, b_acc, U), [(N, 6, m, G), (N, m, G), (N, m, G)])

    mpsp_phases("rk4")
    mpsp_phases("euler")

    # --- G-MPSP: Dopri8 forward, Bosh3 adjoint (hill_gmpsp_chunk_update) ---------------
    def gmpsp_inputs(q):
        dyn, dt, n_steps = q.dynamics, q.dt, q.n_steps
        guess_c, fwd_c, adj_c = gm._solver_chiefs(model, dyn, n_steps, dt, gm.FORWARD,
                                                  gm.ADJOINT)
        U0 = initial_guess(DiscreteMap(model, "rk4"), q, "lqr", None, guess_c, False)
        x0 = model.initial_state(initial_state(q), dyn)
        return x0, fwd_c, adj_c, dyn, dt, dt * q.r_weight, U0

    x0, fwd_c, adj_c, dyn, dt, r_k, U = (jax.tree.map(lambda a: jnp.moveaxis(a, 0, -1), v)
                                         for v in jax.vmap(gmpsp_inputs)(batch))
    n, m = x0.shape[0], U.shape[1]
    fwd_leaves = sum(int(np.prod(a.shape)) for a in jax.tree.leaves(fwd_c))
    adj_leaves = sum(int(np.prod(a.shape)) for a in jax.tree.leaves(adj_c))
    states = report("gmpsp", "forward rollout (Dopri8)", lambda U, x0, c, d, dt:
                    gm.fixed_step_rollout_last(model, U, x0, c, d, dt, gm.FORWARD),
                    (U, x0, fwd_c, dyn, dt), [(N, m, G), (fwd_leaves,), (N + 1, n, G)])
    dY = jnp.zeros((6, G))
    report("gmpsp", "adjoint (Bosh3) + sums + update", lambda U, s, dY, c, d, dt, r_k:
           hk.hill_gmpsp_chunk_update(model, gm.ADJOINT, U, s, dY, c, d, dt, r_k)[0],
           (U, states, dY, adj_c, dyn, dt, r_k),
           [(N, m, G), (N + 1, n, G), (adj_leaves,), (N, 6, m, G), (N, m, G)])

    print(f"{'method':<10} {'phase':<36} {'Mflop':>7} {'k trans':>7} {'MB mem':>7} "
          f"{'ms':>7} {'GFLOP/s':>7} {'GB/s':>5}  bound at {args.peak_gflops:g} GFLOP/s, "
          f"{args.peak_gbs:g} GB/s: floor")
    totals = {}
    for method, phase, mflop, ktrans, mb, ms, gflops, gbs in rows:
        t_compute = mflop / args.peak_gflops  # ms (Mflop / GFLOP/s)
        t_memory = mb / args.peak_gbs  # ms (MB / GB/s)
        bound = "compute" if t_compute >= t_memory else "memory"
        floor = max(t_compute, t_memory)
        print(f"{method:<10} {phase:<36} {mflop:>7.3f} {ktrans:>7.1f} {mb:>7.3f} {ms:>7.4f} "
              f"{gflops:>7.2f} {gbs:>5.2f}  {bound}: {floor:.4f} ms ({ms / floor:.1f}x above)")
        tot = totals.setdefault(method, [0.0, 0.0, 0.0, 0.0])
        for i, v in enumerate((mflop, ktrans, mb, ms)):
            tot[i] += v
    for method, (mflop, ktrans, mb, ms) in totals.items():
        floor = max(mflop / args.peak_gflops, mb / args.peak_gbs)
        print(f"{method:<10} {'one iteration (all phases)':<36} {mflop:>7.3f} {ktrans:>7.1f} "
              f"{mb:>7.3f} {ms:>7.4f} {mflop / ms:>7.2f} {mb / ms:>5.2f}  floor {floor:.4f} ms "
              f"({ms / floor:.1f}x above)")


if __name__ == "__main__":
    main()
