"""Timings of the LQR + NN closed loop (thesis chapter 8) beside the LQR and SDRE it is
compared with.

    python benchmarks/bench_lqr_nn.py [--repeats 5] [--batch 16]

Each solve is a full closed loop on the truth plant — plant, virtual plant and NN2 weights
integrated together by diffrax, NN1 trained every step — plus its scoring. Compile time is
reported apart from the median of the timed repeats; a vmapped batch varies the plant's
eccentricity, and a second one varies NN2's learning rate γ (hyper-parameters are arrays: no
recompilation). Device, dtype and versions are printed. Not a test: no thresholds.
"""


import equinox as eqx
import jax
import jax.numpy as jnp
from _timing import repeats_and_batch, time_compiled

import sff_jax as sj


def _row(label, name, n, batch, c, med, lo, hi):
    print(f"{label:>18} {name:>15} {n:>5} {batch:>5} {c:>12.2f} {med:>11.3f} {lo:>7.3f} "
          f"{hi:>7.3f} {med / batch:>17.4f}")


def main():
    args = repeats_and_batch(__doc__)
    print(f"{'method':>18} {'scenario':>15} {'N':>5} {'batch':>5} {'compile [s]':>12} "
          f"{'median [s]':>11} {'min':>7} {'max':>7} {'per scenario [s]':>17}")
    cases = {"lqr": lambda p: sj.solve(p, sj.LQR()), "lqr-nn": lambda p: sj.solve(p, sj.LQRNN()),
             "lqr-nn (thesis)": lambda p: sj.solve(p, sj.LQRNN(posing="thesis")),
             "sdre (plant)": lambda p: sj.solve(p, sj.SDRE(design="plant"))}
    for name in ("thesis-lqrnn", "lqrnn-physical"):
        scenario = sj.get_scenario(name)
        params = scenario.params()
        for label, fn in cases.items():
            _row(label, name, scenario.n_steps, 1,
                 *time_compiled(jax.jit(fn), params, repeats=args.repeats))
    scenario = sj.get_scenario("lqrnn-physical")
    eccs = jnp.linspace(0.0, 0.1, args.batch)
    batch = jax.tree.map(lambda *v: jnp.stack(v), *[
        scenario.replace(plant=sj.PlantOverride(a_km=11114.51658, e=float(e), j2=True)).params()
        for e in eccs])
    for label in ("lqr-nn", "sdre (plant)"):
        _row(label, "plant e 0..0.1", scenario.n_steps, args.batch,
             *time_compiled(jax.jit(jax.vmap(cases[label])), batch,
                            repeats=max(1, args.repeats // 2)))
    params = scenario.params()
    base = sj.default_lqr_nn_settings(params)
    gammas = jnp.geomspace(0.01, 1.0, args.batch)
    settings = jax.vmap(lambda g: eqx.tree_at(lambda s: s.gains.gamma, base,
                                              jnp.full(3, g)))(gammas)
    over_gamma = jax.jit(jax.vmap(lambda st: sj.solve(params, sj.LQRNN(settings=st))))
    _row("lqr-nn over gamma", "lqrnn-physical", scenario.n_steps, args.batch,
         *time_compiled(over_gamma, settings, repeats=max(1, args.repeats // 2)))


if __name__ == "__main__":
    main()
