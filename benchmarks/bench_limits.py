"""Bounded against unbounded MPSP-RK4, measured interleaved: the per-iteration cost of control
limits. Not a test: no thresholds.

`sff-jax bench --limits box|ball` times one configuration after another, and on this kind of
machine the per-iteration figure of the same program drifts by up to ~30 % over a few minutes,
so a ratio of two bench rows taken minutes apart is mostly drift. Here the programs of every
configuration (unbounded, box, ball; the bench's scenarios, u_max at `--limit-fraction` of each
scenario's unbounded peak) are compiled first and then timed in turn, round after round: the
per-iteration cost of each round is the bench's slope, (t(k2 iterations) − t(k1)) / (k2 − k1),
with the stopping rules off, and the ratio is taken within the round. Reported: the median over
rounds of the per-iteration time per scenario and of the ratio to unbounded.

    python benchmarks/bench_limits.py [--batch 1024] [--N 2000] [--rounds 5]
"""

import argparse
import statistics
import time

import jax

from sff_jax import environment
from sff_jax._batch.bench import NEVER_STOP, _batch_call, _function, bench_scenarios


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--N", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--limit-fraction", type=float, default=0.8)
    parser.add_argument("--k1", type=int, default=2)
    parser.add_argument("--k2", type=int, default=12)
    args = parser.parse_args()
    print(environment())
    programs = {}
    for limits in (None, "box", "ball"):
        params, wrap = _batch_call(bench_scenarios(args.N, args.batch, limits,
                                                   args.limit_fraction))
        for k in (args.k1, args.k2):
            fn = jax.jit(wrap(_function("mpsp", "kepler", dict(max_iter=k, **NEVER_STOP))))
            jax.block_until_ready(fn(params))  # compile and warm up
            programs[limits, k] = (fn, params)
    per_iter = {limits: [] for limits in (None, "box", "ball")}
    for r in range(args.rounds):
        for limits in per_iter:
            t = {}
            for k in (args.k1, args.k2):
                fn, params = programs[limits, k]
                t0 = time.perf_counter()
                jax.block_until_ready(fn(params))
                t[k] = time.perf_counter() - t0
            per_iter[limits].append((t[args.k2] - t[args.k1]) / (args.k2 - args.k1)
                                    / args.batch)
        print(f"round {r + 1}: " + ", ".join(
            f"{lim or 'unbounded'} {1e3 * v[-1]:.3f} ms" for lim, v in per_iter.items()),
            flush=True)
    print(f"\nMPSP-RK4, batch {args.batch}, N {args.N}, u_max at {args.limit_fraction} of the "
          f"unbounded peak, {args.rounds} interleaved rounds (medians)")
    print(f"{'limits':<10} {'iter/scn [ms]':>13} {'/ unbounded':>11}")
    for limits, values in per_iter.items():
        ratios = [v / u for v, u in zip(values, per_iter[None], strict=True)]
        print(f"{limits or 'none':<10} {1e3 * statistics.median(values):>13.3f} "
              f"{statistics.median(ratios):>11.3f}")


if __name__ == "__main__":
    main()
