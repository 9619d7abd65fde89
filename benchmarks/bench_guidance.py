"""Guidance under errors (docs/guidance.md): what a flight costs against the open-loop updates
it makes, and what one re-plan costs onboard.

On issue 41's case (thesis-mpsp-ecc, N = 2000, re-plans every 100 s, the acceptance errors),
for each re-plan budget given:

1. a batched closed-loop MPSP flight (`--batch` runs as one compiled call, over every local
   device) against the same number of open-loop MPSP updates: the updates of `--batch`
   open-loop solves of the same scenario, timed as one compiled call too, scaled to the
   flights' update count. Medians of `--repeats`, compile apart;
2. one re-plan at batch 1 on one device (the onboard cost), beside the guidance interval:
   the real-time factor is the interval over the re-plan's wall time;
3. the misses those flights reach (median and 99th percentile over the batch).

    XLA_FLAGS=--xla_force_host_platform_device_count=2 python benchmarks/bench_guidance.py
"""

import argparse
import os
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np
from _timing import time_compiled
from roofline import _cpu_model

import sff_jax as sj
from sff_jax._batch.sweep import _over_devices
from sff_jax._guidance.replan import Planner, Start
from sff_jax._static_programming.iteration import IterationOptions

ERRORS = sj.Errors(nav_r_km=1e-3, nav_v_km_s=1e-6, thrust_scale=0.01, thrust_pointing_deg=1.0,
                   initial_r_km=0.01)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--budgets", default="1,2,3", help="re-plan budgets to time")
    parser.add_argument("--every-s", type=float, default=100.0)
    parser.add_argument("--model", default="truth")
    args = parser.parse_args()
    print(f"device {jax.devices()[0].device_kind} ({jax.default_backend()}) x"
          f"{jax.device_count()}, {_cpu_model()}, {os.cpu_count()} cores, dtype "
          f"{jnp.zeros(()).dtype}, jax {jax.__version__}, sff_jax {sj.__version__}")
    scenario = sj.get_scenario("thesis-mpsp-ecc").replace(errors=ERRORS)
    params, errors = scenario.params(), ERRORS.params()
    B = args.batch
    print(f"thesis-mpsp-ecc, N = {scenario.n_steps}, MPSP-RK4 on {args.model}, batch {B}, "
          f"re-plans every {args.every_s:g} s; medians of {args.repeats}")

    batch = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), params)
    solve = jax.jit(_over_devices(jax.vmap(lambda p: (lambda s: s.iterations)(
        sj.solve(p, sj.MPSP(), model=args.model, verify=False)))))
    compile_s, open_s, lo, hi = time_compiled(solve, batch, repeats=args.repeats)
    iterations = int(np.max(np.asarray(solve(batch))))
    per_update = open_s / (B * iterations)
    print(f"open-loop solve: {iterations} updates, {open_s / B * 1e3:.1f} ms per scenario "
          f"({per_update * 1e3:.2f} ms per update per scenario; compile {compile_s:.1f} s)")

    runs = jnp.arange(B)
    for budget in (int(b) for b in args.budgets.split(",")):
        guidance = sj.Guidance(every_s=args.every_s, replan_iterations=budget)

        def flights(runs, guidance=guidance):
            def one(r):
                f = sj.fly(params, sj.MPSP(), key=sj.run_key(0, r), errors=errors,
                           guidance=guidance, model=args.model)
                return f.miss_km, f.updates, f.replan_status
            return jax.vmap(one)(runs)

        fn = jax.jit(_over_devices(flights))
        compile_s, fly_s, lo, hi = time_compiled(fn, runs, repeats=args.repeats)
        miss, updates, status = (np.asarray(a) for a in fn(runs))
        equal = float(np.mean(updates)) * per_update
        print(f"budget {budget}: flight {fly_s / B * 1e3:.1f} ms per run (min {lo / B * 1e3:.1f}"
              f", max {hi / B * 1e3:.1f}; compile {compile_s:.1f} s), {np.mean(updates):.1f} "
              f"updates per run = {equal * 1e3:.1f} ms of open-loop updates: ratio "
              f"{fly_s / B / equal:.2f}; 1000 runs {1000 * fly_s / B:.0f} s; miss median "
              f"{np.median(miss):.3e} km, p99 {np.percentile(miss, 99):.3e} km; re-plans "
              f"converged in {np.mean(status == 0) * 100:.0f} % of runs")

    # one re-plan, batch 1, one device: the onboard cost
    planner = Planner.build(sj.MPSP(), sj.get_model(args.model), params)
    guess = jax.jit(lambda: sj.solve(params, sj.MPSP(), model=args.model,
                                     verify=False).controls)()
    model = sj.get_model(args.model)
    k = int(round(args.every_s / scenario.dt_s))
    x_k = sj.DiscreteMap(model, "rk4").rollout(
        model.initial_state(sj.initial_state(params), params.dynamics), guess,
        params.dynamics, params.dt)[k]
    X_hat = model.to_hill(x_k, params.dynamics) + jnp.array([1e-3, 1e-6] * 3)
    start = Start(k=jnp.asarray(k), x=model.with_hill(x_k, X_hat, params.dynamics))
    for budget in (int(b) for b in args.budgets.split(",")):
        plan = jax.jit(lambda U, s, budget=budget: planner.plan(
            U, s, IterationOptions(max_iter=budget)).controls)
        compiled = plan.lower(guess, start).compile()
        times = []
        for _ in range(max(args.repeats, 5)):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(guess, start))
            times.append(time.perf_counter() - t0)
        t = statistics.median(times)
        print(f"one re-plan (budget {budget}, batch 1, one device): {t * 1e3:.1f} ms, "
              f"real-time factor {args.every_s / t:.0f} (guidance interval {args.every_s:g} s)")


if __name__ == "__main__":
    main()
