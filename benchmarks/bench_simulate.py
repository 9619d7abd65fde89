"""Plant-simulation timings: ZOH control history over N steps, every model, single and batched.

    python benchmarks/bench_simulate.py [--n 2000] [--batch 1,64] [--repeats 5]

Compile time (first call) is reported apart from the median of the timed repeats; the device,
dtype and versions are printed. Not a test: no thresholds.
"""

import argparse
import os

import jax
import jax.numpy as jnp
from _timing import time_call

import sff_jax as sj


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000, help="control steps N (dt = 1 s)")
    parser.add_argument("--batch", default="1,64", help="comma-separated batch sizes")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    batches = [int(b) for b in args.batch.split(",")]

    print(f"device {jax.devices()[0].device_kind} ({jax.default_backend()}), "
          f"dtype {jnp.zeros(()).dtype}, jax {jax.__version__}, cores {os.cpu_count()}")
    base = sj.get_scenario("thesis-mpsp-j2").replace(tf_s=float(args.n))
    controls = 1e-7 * jnp.ones((args.n, 3))
    print(f"{'model':>7} {'batch':>6} {'compile [s]':>12} {'median [s]':>11} "
          f"{'min':>8} {'max':>8} {'per scenario-step [us]':>23}")
    for name, model in sj.MODELS.items():
        for batch in batches:
            eccs = jnp.linspace(0.0, 0.3, batch)
            params = [base.replace(chief=sj.ChiefElements(10000.0, float(e), 60.0)).params()
                      for e in eccs]
            stacked = jax.tree.map(lambda *v: jnp.stack(v), *params)

            def run(p, m=model):
                return sj.simulate(m, p.dynamics, sj.initial_state(p), controls, p.dt).states

            fn = jax.jit(jax.vmap(run))
            compile_s, med, lo, hi = time_call(fn, stacked, repeats=args.repeats)
            per = med / (batch * args.n) * 1e6
            print(f"{name:>7} {batch:>6} {compile_s:>12.2f} {med:>11.4f} {lo:>8.4f} {hi:>8.4f} "
                  f"{per:>23.2f}")


if __name__ == "__main__":
    main()
