"""Bounded transfers against IPOPT: the control-limit acceptance matrix. Not a test.

For thesis-mpsp-ecc, thesis-mpsp-100km and an e = 0.3 case (a = 12000 km, ρ_f = 50 km), box
and ball limits:

1. the unbounded MPSP-RK4 optimum's peak |u| (per axis for the box, magnitude for the ball);
2. the minimum feasible u_max, by a batched bisection: every scenario × norm is one row of a
   vmapped bounded solve per round (one compiled program per norm), `converged` moving the
   upper end down and any other status the lower end up (so the upper end is always a
   solved u_max), 16 rounds from [0.05, 1] × peak;
3. at u_max = 80 % of the peak and 1.2 × the minimum feasible: bounded MPSP-RK4's effort
   against IPOPT's optimum of the same bounded RK4 problem, max |u| / u_max, the truth-plant
   terminal error of the controls, and the status just below the minimum (0.9 ×) for
   MPSP-RK4, MPSP-Euler, G-MPSP and IPOPT.

    python benchmarks/limits_acceptance.py [--rounds 16]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import sff_jax as sj


def scenarios():
    base = sj.get_scenario("thesis-mpsp-ecc")
    own = base.replace(name="own-e030-rho50", chief=sj.ChiefElements(12000.0, 0.3, 0.0, 0.0,
                                                                     0.0, 10.0),
                       final=sj.RelativeOrbit(50.0, 60.0, 0.0, 0.0, 1.5, 0.0))
    return [base, sj.get_scenario("thesis-mpsp-100km"), own]


def peak(U, norm):
    U = np.asarray(U)
    return float(np.abs(U).max() if norm == "box" else np.linalg.norm(U, axis=-1).max())


SOLVE_MANY = jax.jit(jax.vmap(lambda q: sj.solve(q, sj.MPSP(), model="kepler", verify=False)))
"""One vmapped bounded MPSP-RK4 solve (kepler model, no truth re-simulation), compiled once
per norm and batch size."""


def solve_batch(rows):
    return SOLVE_MANY(jax.tree.map(lambda *v: jnp.stack(v), *[s.params() for s in rows]))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=16)
    args = parser.parse_args()
    print(sj.environment())
    cases = scenarios()
    free = {s.name: sj.solve(s.params(), sj.MPSP(), model="kepler") for s in cases}
    for norm in ("box", "ball"):
        peaks = [peak(free[s.name].controls, norm) for s in cases]
        lo, hi = np.array([0.05] * len(cases)) * peaks, np.array(peaks, dtype=float)
        t0 = time.perf_counter()
        for _ in range(args.rounds):
            mid = 0.5 * (lo + hi)
            sols = solve_batch([s.replace(limits=sj.Limits(float(m), norm))
                                for s, m in zip(cases, mid, strict=True)])
            status = np.asarray(sols.status)
            # Only a converged solve moves the upper end: `hi` is always a u_max at which the
            # bounded transfer was solved, an upper bound on the true minimum.
            ok = status == sj.Status.CONVERGED
            lo, hi = np.where(ok, lo, mid), np.where(ok, mid, hi)
            if np.any(~ok & (status != sj.Status.INFEASIBLE)):
                print("  (a bisection solve ended", [sj.Status(int(c)).label for c in status],
                      ")")
        print(f"\n[{norm}] bisection: {args.rounds} rounds, {time.perf_counter() - t0:.1f} s")
        header = (f"{'scenario':<20} {'u_max/peak':>10} {'u_max [km/s2]':>13} {'status':>10} "
                  f"{'it':>3} {'effort rel. IPOPT':>17} {'max|u|/u_max-1':>14} "
                  f"{'truth err [km]':>14} {'active %':>8}")
        for s, pk, u_min in zip(cases, peaks, hi, strict=True):
            print(f"{s.name}: unbounded peak {pk:.6e}, minimum feasible u_max {u_min:.6e} "
                  f"({u_min / pk:.4f} of the peak)")
            print(header)
            for label, u in (("0.8 peak", 0.8 * pk), ("1.2 min", 1.2 * u_min),
                             ("0.9 min", 0.9 * u_min)):
                sc = s.replace(limits=sj.Limits(float(u), norm))
                sol = sj.solve(sc.params(), sj.MPSP(), model="kepler")
                st = sj.Status(int(sol.status))
                U = np.asarray(sol.controls)
                size = np.abs(U) if norm == "box" else np.linalg.norm(U, axis=1)
                rel = float("nan")
                if st == sj.Status.CONVERGED:
                    ref = sj.solve(sc, sj.IPOPT(), model="kepler")
                    rel = (float(sol.effort) - float(ref.effort)) / float(ref.effort)
                print(f"{label:<20} {u / pk:>10.4f} {u:>13.4e} {st.label:>10} "
                      f"{int(sol.iterations):>3} {rel:>17.2e} {size.max() / u - 1:>14.2e} "
                      f"{float(sol.terminal_position_error):>14.2e} "
                      f"{100 * np.mean(size >= u * (1 - 1e-9)):>8.1f}")
                if label == "0.9 min":
                    others = {name: sj.solve(sc.params() if name != "ipopt" else sc, solver,
                                             model="kepler", verify=False).status
                              for name, solver in (("mpsp-euler", sj.MPSP(scheme="euler")),
                                                   ("gmpsp", sj.GMPSP()),
                                                   ("ipopt", sj.IPOPT()))}
                    print(" " * 20, "other methods at 0.9 min:",
                          ", ".join(f"{k} {sj.Status(int(v)).label}" for k, v in
                                    others.items()))


if __name__ == "__main__":
    main()
