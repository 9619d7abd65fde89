"""MPSP (Euler, RK4) and G-MPSP per-iteration and per-solve times, and IPOPT on the same problem.

    python benchmarks/bench_mpsp.py [--n 2000] [--batch 1,64,1024] [--repeats 3] [--model kepler]

Per-iteration time is the slope between runs of exactly k1 and k2 iterations (tolerances set so
the loop never stops early), so guess and scoring are excluded; per-solve time is a converged
solve from the LQR guess without the truth-plant re-simulation (`verify=False`, as IPOPT's
time has none); the truth errors printed come from a separate verified solve. Compile time is
reported apart; medians of `--repeats`. IPOPT is timed as a re-solve of the parametric problem
(symbolic set-up excluded). Device, dtype, versions and core count are printed. Not a test: no
thresholds.
"""

import argparse
import json
import os
import statistics
import time

import jax
import jax.numpy as jnp
from _timing import time_call

import sff_jax as sj
from sff_jax._gmpsp import solve_gmpsp
from sff_jax._mpsp import solve_mpsp
from sff_jax._static_programming import IterationOptions

NEVER = dict(pos_tol_km=-1.0, vel_tol_km_s=-1.0, rho_tol_pct=-1.0, du_tol=-1.0)


def _batch(scenario, size):
    eccs = jnp.linspace(0.05, 0.3, size)
    params = [scenario.replace(chief=sj.ChiefElements(12000.0, float(e), 0.0, 0.0, 0.0, 10.0))
              .params() for e in eccs]
    return jax.tree.map(lambda *v: jnp.stack(v), *params)


def _solver(method, model, options, verify=False):
    if method == "gmpsp":
        return lambda p: solve_gmpsp(p, model=model, options=options, verify=verify)
    scheme = method.split("-")[1]
    return lambda p: solve_mpsp(p, model=model, scheme=scheme, options=options, verify=verify)


def _median_time(fn, arg, repeats):
    return time_call(fn, arg, repeats=repeats, compile_first=False)[1:]


def bench(method, model, params, batch, repeats, k1=2, k2=12):
    vm = (lambda f: f) if batch == 1 else jax.vmap
    timings = {}
    for k in (k1, k2):
        fn = jax.jit(vm(_solver(method, model, IterationOptions(max_iter=k, **NEVER))))
        t0 = time.perf_counter()
        jax.block_until_ready(fn(params))
        compile_s = time.perf_counter() - t0
        timings[k] = _median_time(fn, params, repeats)[0]
    per_iter = (timings[k2] - timings[k1]) / (k2 - k1)
    solve = jax.jit(vm(_solver(method, model, IterationOptions())))
    t0 = time.perf_counter()
    jax.block_until_ready(solve(params))
    first_call = time.perf_counter() - t0
    med, lo, hi = _median_time(solve, params, repeats)
    verified = jax.jit(vm(_solver(method, model, IterationOptions(), verify=True)))
    sol = jax.block_until_ready(verified(params))
    return {
        "method": method, "model": model, "batch": batch, "compile_s": first_call,
        "compile_fixed_iter_s": compile_s, "iteration_s_median": per_iter,
        "solve_s_median": med, "solve_s_min": lo, "solve_s_max": hi,
        "iterations": int(jnp.max(sol.iterations)),
        "effort": float(jnp.mean(sol.effort)),
        "terminal_error_max": float(jnp.max(jnp.linalg.norm(sol.terminal_error[..., 0::2],
                                                            axis=-1))),
        "converged": int(jnp.sum(sol.status == sj.Status.CONVERGED)),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--batch", default="1,64,1024")
    parser.add_argument("--methods", default="mpsp-euler,mpsp-rk4,gmpsp")
    parser.add_argument("--model", default="kepler")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ipopt", action="store_true", help="also time IPOPT re-solves")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    scenario = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=float(args.n))
    header = {"device": f"{jax.devices()[0].device_kind} ({jax.default_backend()})",
              "dtype": str(jnp.zeros(()).dtype), "versions": {"jax": jax.__version__},
              "cores": os.cpu_count(), "n": args.n, "model": args.model}
    print(json.dumps(header))
    rows = []
    for method in args.methods.split(","):
        for batch in [int(b) for b in args.batch.split(",")]:
            if method == "gmpsp" and batch > 64:
                continue  # minutes per call on a 2-core CPU; run it explicitly if wanted
            params = scenario.params() if batch == 1 else _batch(scenario, batch)
            row = bench(method, args.model, params, batch, args.repeats)
            rows.append(row)
            print(json.dumps(row) if args.json else
                  f"{method:>10} batch {batch:>5}: {row['iteration_s_median'] * 1e3:9.3f} ms/iter "
                  f"({row['iteration_s_median'] / batch * 1e3:8.4f} ms/iter/scenario), solve "
                  f"{row['solve_s_median']:8.3f} s ({row['iterations']} it, "
                  f"{row['converged']}/{batch} converged), first call {row['compile_s']:.1f} s, "
                  f"max truth error {row['terminal_error_max']:.2e} km")
    if args.ipopt:
        from sff_jax._ipopt import IpoptTransfer

        problem = IpoptTransfer(args.model, scenario.n_steps, scenario.dt_s,
                                scenario.mu_km3_s2, 0.0)
        problem.solve(scenario)  # warm (CasADi builds its function objects on first use)
        solves = [problem.solve(scenario.replace(
            chief=sj.ChiefElements(12000.0, 0.05 + 0.05 * k, 0.0, 0.0, 0.0, 10.0)))
            for k in range(args.repeats)]
        med = statistics.median(s.solve_s for s in solves)
        print(f"     ipopt batch     1: re-solve {med:.3f} s median ({solves[0].iterations} it), "
              f"build {problem.build_s:.2f} s, effort {solves[0].effort:.10e}")


if __name__ == "__main__":
    main()
