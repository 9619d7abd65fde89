"""Minimum-fuel transfers (docs/fuel.md) on the thesis presets at full size: the fuel MPSP-RK4
optimum's Δv against IPOPT's on the same RK4 problem (slack reformulation, started from its
energy optimum), both norms, with u_max at 80 % of the energy optimum's peak and without a
limit; the fuel G-MPSP optimum beside them; terminal errors on the model and the truth plant.
IPOPT takes minutes per case at N = 2000, so this is a benchmark, not a test (tests/test_fuel.py
checks the same agreements on shortened cases).

    python benchmarks/fuel_acceptance.py [--presets thesis-mpsp-ecc,thesis-mpsp-circ]
"""

import argparse
import time

import numpy as np
from roofline import _cpu_model

import sff_jax as sj
from sff_jax._solve.ipopt import IpoptTransfer


def fuel_of(U, dt, norm):
    U = np.asarray(U)
    return dt * (np.abs(U).sum() if norm == "box" else np.linalg.norm(U, axis=1).sum())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="thesis-mpsp-ecc,thesis-mpsp-circ")
    ap.add_argument("--model", default="kepler")
    args = ap.parse_args()
    print(f"cpu {_cpu_model()}, float64, model {args.model}")
    print(f"{'preset':<18} {'norm':<5} {'limit':<6} {'mpsp dv [km/s]':>16} {'gmpsp rel':>10} "
          f"{'ipopt rel':>10} {'ipopt it':>8} {'ipopt [s]':>9} {'mpsp [s]':>8} "
          f"{'model err':>10} {'truth err':>10} {'saving':>7}")
    for name in args.presets.split(","):
        base = sj.get_scenario(name)
        energy = sj.solve(base.params(), sj.MPSP(), model=args.model)
        U_e = np.asarray(energy.controls)
        for norm in ("ball", "box"):
            peak = np.abs(U_e).max() if norm == "box" else np.linalg.norm(U_e, axis=1).max()
            for fraction in (None, 0.8):
                s = base.replace(objective=sj.Objective("fuel", norm),
                                 limits=None if fraction is None else sj.Limits(
                                     fraction * peak, norm))
                t0 = time.perf_counter()
                m = sj.solve(s.params(), sj.MPSP(), model=args.model)
                t_m = time.perf_counter() - t0
                g = sj.solve(s.params(), sj.GMPSP(), model=args.model)
                r = IpoptTransfer.for_scenario(s, args.model).solve(s, controls0=U_e)
                dv = float(m.info["fuel_km_s"])
                print(f"{name:<18} {norm:<5} {'none' if fraction is None else '0.8':<6} "
                      f"{dv:>16.10e} {(float(g.info['fuel_km_s']) - dv) / dv:>10.1e} "
                      f"{(r.delta_v - dv) / dv:>10.1e} {r.iterations:>8d} {r.solve_s:>9.1f} "
                      f"{t_m:>8.1f} {float(m.predicted_terminal_position_error):>10.1e} "
                      f"{float(m.terminal_position_error):>10.1e} "
                      f"{1 - dv / fuel_of(U_e, s.dt_s, norm):>7.1%}  {r.status}",
                      flush=True)


if __name__ == "__main__":
    main()
