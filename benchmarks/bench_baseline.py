"""Per-solve timings of the baseline controllers (LQR, SDRE, finite-time SDRE) and the CARE.

    python benchmarks/bench_baseline.py [--repeats 5] [--batch 16]

Each solve is a full closed loop on the truth plant (N = t_f/Δt steps) plus its scoring.
Compile time is reported apart from the median of the timed repeats; the device, dtype and
versions are printed. Not a test: no thresholds.
"""


import jax
import jax.numpy as jnp
from _timing import repeats_and_batch, time_compiled

import sff_jax as sj

CASES = [("lqr", "thesis-lqr-ecc", {}), ("sdre", "thesis-sdre-inf", {"sdc": 1}),
         ("fsdre", "thesis-fsdre-e015", {"sdc": 1})]


def main():
    args = repeats_and_batch(__doc__)

    A = sj.hcw_matrix(jnp.sqrt(sj.MU_EARTH_KM3_S2 / 1e12))
    care = jax.jit(lambda r: sj.solve_care(A, sj.HILL_B, jnp.eye(6), r * jnp.eye(3)).P)
    c, med, lo, hi = time_compiled(care, jnp.asarray(1e9), repeats=max(args.repeats, 50))
    print(f"CARE (HCW, R = 1e9): compile {c:.2f} s, median {med * 1e6:.0f} us "
          f"(min {lo * 1e6:.0f}, max {hi * 1e6:.0f})")

    print(f"{'method':>6} {'scenario':>18} {'N':>5} {'batch':>5} {'compile [s]':>12} "
          f"{'median [s]':>11} {'min':>7} {'max':>7} {'per scenario [s]':>17}")
    for method, name, options in CASES:
        solver = {"lqr": sj.LQR, "sdre": sj.SDRE, "fsdre": sj.FiniteSDRE}[method](**options)
        scenario = sj.get_scenario(name)
        params = scenario.params()
        single = jax.jit(lambda p, s=solver: sj.solve(p, s))
        c, med, lo, hi = time_compiled(single, params, repeats=args.repeats)
        print(f"{method:>6} {name:>18} {scenario.n_steps:>5} {1:>5} {c:>12.2f} {med:>11.3f} "
              f"{lo:>7.3f} {hi:>7.3f} {med:>17.4f}")
        eccs = jnp.linspace(0.0, 0.2, args.batch)
        batch = jax.tree.map(lambda *v: jnp.stack(v), *[
            scenario.replace(chief=sj.ChiefElements(10000.0, float(e), 0.0, 0.0, 0.0, 10.0))
            .params() for e in eccs])
        batched = jax.jit(jax.vmap(lambda p, s=solver: sj.solve(p, s)))
        c, med, lo, hi = time_compiled(batched, batch, repeats=max(1, args.repeats // 2))
        print(f"{method:>6} {name:>18} {scenario.n_steps:>5} {args.batch:>5} {c:>12.2f} "
              f"{med:>11.3f} {lo:>7.3f} {hi:>7.3f} {med / args.batch:>17.4f}")


if __name__ == "__main__":
    main()
