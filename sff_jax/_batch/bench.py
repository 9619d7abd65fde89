"""`sff-jax bench`: per-iteration and per-solve times of the methods, at equal accuracy.

For each (method, batch, N): the scenario is thesis-mpsp-ecc with t_f = N s (Δt = 1 s), and a
batch varies the chief's eccentricity over [0.05, 0.3] (a = 12000 km). Times are medians of
`repeats` calls of the whole batch (one jitted, vmapped call), each blocked until ready; the
trace + XLA compile of the converged solve (ahead of time, `jit(...).lower(...).compile()`)
is reported apart as `compile_s`, and `first_call_s` adds the first run. Per-iteration time of
MPSP/G-MPSP is the slope between runs of exactly k1 and k2 iterations (tolerances that never
stop the loop), so guess and set-up cancel. Per-solve time is a converged solve from the LQR
guess without the truth-plant re-simulation (`verify=False`); effort and truth error come from
a separate verified solve, so speed is compared at the accuracy it buys. The CasADi peers,
IPOPT and fatrop, are timed as re-solves of their parametric problems (symbolic set-up
excluded), one scenario at a time: for a batch, `solve_s_median` is the sum over its
scenarios (run for batches of up to `PEER_MAX_BATCH`, else skipped; one process, so one
core). `peer_ratios` sets each peer's time per scenario beside each JAX method's, per
scenario and per core (a row's `devices` are the cores it ran on). Where JAX sees several devices
(on a CPU, one per core with `XLA_FLAGS=--xla_force_host_platform_device_count=K`), a batch
that divides evenly is split over them with `shard_map`, as `sff-jax sweep` does.
"""

import json
import math
import statistics
import time

import jax
import numpy as np

from sff_jax._batch.sweep import _device_layout, _over_devices, stack_params
from sff_jax._common.status import Status
from sff_jax._runtime.compile_cache import compilation_cache_off
from sff_jax._runtime.environment import environment
from sff_jax._scenario.presets import get_scenario
from sff_jax._scenario.scenario import ChiefElements, Limits, Objective, Scenario
from sff_jax._solve.solvers import solve
from sff_jax._solve.timed import METHODS, PEERS

BENCH_METHODS = ("mpsp", "mpsp-euler", "gmpsp", "ipopt", "fatrop", "lqr", "sdre", "fsdre")
"""`mpsp` is MPSP with the RK4 map; `mpsp-euler` the thesis' Euler map."""
NEVER_STOP = dict(stop_early=False)
PEER_MAX_BATCH = 64


def bench_scenarios(n_steps: int, batch: int, limits: str | None = None,
                    limit_fraction: float = 0.8, objective: Objective | None = None
                    ) -> list[Scenario]:
    """The benchmark batch: thesis-mpsp-ecc, t_f = N s, e spread over [0.05, 0.3]. With
    `limits` ("box" or "ball"), each scenario gets a `[limits]` section with u_max at
    `limit_fraction` of its unbounded MPSP-RK4 energy optimum's peak (in that norm), so the
    bound is active on every scenario. `objective`: each scenario's `[objective]` (default
    energy)."""
    base = get_scenario("thesis-mpsp-ecc").replace(tf_s=float(n_steps), dt_s=1.0)
    eccs = np.linspace(0.05, 0.3, batch) if batch > 1 else [base.chief.e]
    out = [base.replace(chief=ChiefElements(12000.0, float(e), 0.0, 0.0, 0.0, 10.0))
           for e in eccs]
    if limits is not None:
        out = _limited(out, n_steps, batch, limits, limit_fraction)
    if objective is not None:
        out = [s.replace(objective=objective) for s in out]
    return out


def _limited(out, n_steps, batch, limits, limit_fraction):
    params, wrap = _batch_call(out)
    free = jax.jit(wrap(_function("mpsp", "kepler")))(params)
    U = np.asarray(free.controls).reshape(batch, n_steps, 3)
    peaks = (np.abs(U).max(axis=(1, 2)) if limits == "box"
             else np.linalg.norm(U, axis=2).max(axis=1))
    return [s.replace(limits=Limits(float(limit_fraction * pk), limits))
            for s, pk in zip(out, peaks, strict=True)]


def _function(method: str, model: str, options: dict | None = None, verify: bool = False):
    """`p -> sff_jax.solve(p, solver, model=model)` for a bench method name; `options`: the
    iterative solvers' stopping-rule fields. Only MPSP/G-MPSP skip the truth re-simulation
    when `verify` is False (the baselines' closed loop runs on the model either way)."""
    name, _, scheme = method.partition("-")
    fields = dict(options or {})
    if name == "mpsp":
        fields["scheme"] = scheme or "rk4"
    solver = METHODS[name].make(**fields)
    check = verify or not solver.iterative
    return lambda p: solve(p, solver, model=model, verify=check)


def _timed(fn, arg, repeats: int):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(arg))
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arg))
        runs.append(time.perf_counter() - t0)
    return out, first, runs


def _spread(runs):
    return {"median": statistics.median(runs), "min": min(runs), "max": max(runs)}


def bench_one(method: str, batch: int, n_steps: int, *, repeats: int = 3, model: str = "kepler",
              k1: int = 2, k2: int = 12, limits: str | None = None,
              limit_fraction: float = 0.8, objective: Objective | None = None) -> dict | None:
    """One result row (see the module docstring); None where the method is skipped.
    `limits`, `limit_fraction`, `objective`: see `bench_scenarios`."""
    scenarios = bench_scenarios(n_steps, batch, limits, limit_fraction, objective)
    cost = "energy" if objective is None else objective.cost
    row = {"method": method, "batch": batch, "N": n_steps, "model": model, "limits": limits,
           "limit_fraction": limit_fraction if limits else None, "objective": cost}
    if method in PEERS:
        return _bench_peer(row, scenarios, repeats, model)
    params, wrap = _batch_call(scenarios)
    devices = len(jax.devices())
    row["devices"] = devices if batch > 1 and batch % devices == 0 else 1
    iterative = method.split("-")[0] in ("mpsp", "gmpsp")
    if iterative:
        per_k = {}
        for k in (k1, k2):
            fixed = jax.jit(wrap(_function(method, model, dict(max_iter=k, **NEVER_STOP))))
            per_k[k] = _timed(fixed, params, repeats)[2]
        slope = (statistics.median(per_k[k2]) - statistics.median(per_k[k1])) / (k2 - k1)
        # Below the timing noise (tiny N, a loaded machine) the slope can come out <= 0:
        # reported as missing rather than as a meaningless number.
        row["iteration_s_median"] = slope if slope > 0 else None
    else:
        row["iteration_s_median"] = None
    t0 = time.perf_counter()
    solve = jax.jit(wrap(_function(method, model))).lower(params).compile()
    compile_s = time.perf_counter() - t0
    _, first_run, runs = _timed(solve, params, repeats)
    spread = _spread(runs)
    row.update(compile_s=compile_s, first_call_s=compile_s + first_run,
               solve_s_median=spread["median"], solve_s_min=spread["min"],
               solve_s_max=spread["max"])
    sol = jax.block_until_ready(jax.jit(wrap(_function(method, model, verify=True)))(params))
    err = np.asarray(sol.terminal_error).reshape(batch, -1)
    if cost == "fuel":
        row["fuel_delta_v"] = float(np.mean(np.asarray(sol.info["fuel_km_s"])))
    row.update(iterations=int(np.max(np.asarray(sol.iterations))),
               effort=float(np.mean(np.asarray(sol.effort))),
               terminal_position_error_max=float(np.max(np.linalg.norm(err[:, 0::2], axis=1))),
               converged=int(np.sum(np.asarray(sol.status).reshape(-1) == Status.CONVERGED)))
    return row


def _batch_call(scenarios):
    """The parameters and the wrapper for one call over `scenarios`: one scenario as is; a
    batch vmapped and, where JAX sees several devices (e.g. one per core with
    `XLA_FLAGS=--xla_force_host_platform_device_count=2`) and the batch divides evenly, laid
    over them and run with `shard_map` as `sff-jax sweep` does."""
    if len(scenarios) == 1:
        return scenarios[0].params(), lambda f: f
    params = stack_params(scenarios)
    if len(scenarios) % len(jax.devices()):
        return params, jax.vmap
    return _device_layout(params), lambda f: _over_devices(jax.vmap(f))


def _bench_peer(row, scenarios, repeats, model):
    try:
        import casadi  # noqa: F401
    except ImportError:
        return None
    from sff_jax._solve.ipopt import IPOPT_MODELS, FatropTransfer, IpoptTransfer

    if len(scenarios) > PEER_MAX_BATCH:
        return None
    transfer = FatropTransfer if row["method"] == "fatrop" else IpoptTransfer
    s0 = scenarios[0]
    ipopt_model = model if model in IPOPT_MODELS else "kepler"
    if row["objective"] == "fuel" and transfer is FatropTransfer:
        return None
    starts = [None] * len(scenarios)
    if row["objective"] == "fuel":
        # Each fuel solve starts from IPOPT's energy optimum (not timed: generous to IPOPT).
        energy = [s.replace(objective=Objective()) for s in scenarios]
        energy_problem = IpoptTransfer.for_scenario(energy[0], ipopt_model)
        starts = [energy_problem.solve(s).controls for s in energy]
    t0 = time.perf_counter()
    problem = transfer.for_scenario(s0, ipopt_model)
    problem.solve(s0, starts[0])  # CasADi builds its function objects on first use
    first = time.perf_counter() - t0
    totals, results = [], []
    for _ in range(max(repeats, 1)):
        results = [problem.solve(s, u0) for s, u0 in zip(scenarios, starts, strict=True)]
        totals.append(sum(r.solve_s for r in results))
    spread = _spread(totals)
    row.update(model=ipopt_model, devices=1, iteration_s_median=None, compile_s=first,
               first_call_s=first, solve_s_median=spread["median"], solve_s_min=spread["min"],
               solve_s_max=spread["max"], iterations=max(r.iterations for r in results),
               effort=float(np.mean([r.effort for r in results])), terminal_position_error_max=None,
               converged=sum(r.status == "Solve_Succeeded" for r in results))
    if row["objective"] == "fuel":
        row["fuel_delta_v"] = float(np.mean([r.delta_v for r in results]))
    return row


def scaling_exponents(results: list[dict]) -> list[dict]:
    """Least-squares exponent p of time ∝ N^p per (method, batch) over the N values run."""
    out = []
    keys = sorted({(r["method"], r["batch"]) for r in results})
    for method, batch in keys:
        rows = [r for r in results if r["method"] == method and r["batch"] == batch]
        for quantity in ("iteration_s_median", "solve_s_median"):
            pts = [(r["N"], r[quantity]) for r in rows if r.get(quantity) and r[quantity] > 0]
            if len({n for n, _ in pts}) >= 2:
                x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
                slope = float(np.polyfit(x, y, 1)[0])
                out.append({"method": method, "batch": batch, "quantity": quantity,
                            "exponent": slope, "N": [p[0] for p in pts]})
    return out


def headline_ratios(results: list[dict]) -> list[dict]:
    """G-MPSP / MPSP-RK4 per-iteration time at each (batch, N) where both ran."""
    out = []
    for r in results:
        if r["method"] != "gmpsp" or not r.get("iteration_s_median"):
            continue
        for m in results:
            if (m["method"] == "mpsp" and m["batch"] == r["batch"] and m["N"] == r["N"]
                    and m.get("iteration_s_median")):
                out.append({"batch": r["batch"], "N": r["N"],
                            "gmpsp_over_mpsp_rk4": r["iteration_s_median"]
                            / m["iteration_s_median"]})
    return out


def fuel_over_energy(results: list[dict]) -> list[dict]:
    """A fuel solve's time per scenario over the same method's energy solve, per (method,
    batch, N) where both ran."""
    out = []
    for r in results:
        if r.get("objective") != "fuel":
            continue
        for m in results:
            if (m.get("objective") == "energy" and m["method"] == r["method"]
                    and m["batch"] == r["batch"] and m["N"] == r["N"]):
                out.append({"method": r["method"], "batch": r["batch"], "N": r["N"],
                            "fuel_over_energy": r["solve_s_median"] / m["solve_s_median"],
                            "iterations": (r["iterations"], m["iterations"])})
    return out


def run_bench(methods, batches, ns, *, repeats: int = 3, model: str = "kepler",
              progress=None, limits: str | None = None, limit_fraction: float = 0.8,
              objective: Objective | None = None) -> dict:
    """Every (method, batch, N) row, the headline ratios and the N-scaling exponents. With a
    fuel `objective` every method runs the fuel problem, and MPSP and G-MPSP the energy one
    too (`fuel_over_energy`).

    Runs with JAX's persistent compilation cache off (restored after), so `compile_s` is a
    compile and not a read from the disk cache."""
    for m in methods:
        if m not in BENCH_METHODS:
            raise ValueError(f"unknown method {m!r}: choose from {', '.join(BENCH_METHODS)}")
    results = []
    with compilation_cache_off():
        for method in methods:
            for n in ns:
                for batch in batches:
                    if progress:
                        progress(f"bench {method} batch {batch} N {n} ...")
                    objectives = [objective]
                    if (objective is not None and objective.cost == "fuel"
                            and method not in PEERS):
                        objectives = [None, objective]
                    for obj in objectives:
                        row = bench_one(method, batch, n, repeats=repeats, model=model,
                                        limits=limits, limit_fraction=limit_fraction,
                                        objective=obj)
                        if row is not None:
                            results.append(row)
                            if progress:
                                progress(json.dumps(row))
    fuel = objective is not None and objective.cost == "fuel"
    return {**environment(), "model": model, "repeats": repeats, "limits": limits,
            "limit_fraction": limit_fraction if limits else None,
            "objective": None if objective is None else {"cost": objective.cost,
                                                         "norm": objective.norm},
            "results": results, "gmpsp_over_mpsp": headline_ratios(
                [r for r in results if r.get("objective") == "energy"]),
            "peer_ratios": peer_ratios(results),
            "fuel_over_energy": fuel_over_energy(results) if fuel else [],
            "scaling": scaling_exponents([r for r in results if r.get("objective") == "energy"])}


def peer_ratios(results: list[dict]) -> list[dict]:
    """Each peer's re-solve time per scenario over each JAX method's converged solve time per
    scenario, at the same N and model: `per_scenario`, and `per_core` with each row's time
    multiplied by the cores (`devices`) it ran on (a peer: one). A peer run at several batches
    is taken at its largest (`peer_batch`)."""
    out = []
    largest = {}
    for r in results:
        if r["method"] in PEERS:
            key = (r["method"], r["N"], r["model"])
            if key not in largest or r["batch"] > largest[key]["batch"]:
                largest[key] = r
    for peer in largest.values():
        peer_s = peer["solve_s_median"] / peer["batch"]
        for r in results:
            if (r["method"] in PEERS or r["N"] != peer["N"] or r["model"] != peer["model"]
                    or r.get("objective") != peer.get("objective")):
                continue
            ours = r["solve_s_median"] / r["batch"]
            out.append({"peer": peer["method"], "peer_batch": peer["batch"],
                        "objective": peer.get("objective", "energy"),
                        "method": r["method"], "batch": r["batch"],
                        "N": r["N"], "devices": r.get("devices", 1),
                        "per_scenario": peer_s / ours,
                        "per_core": peer_s / (ours * r.get("devices", 1))})
    return out


def format_bench(report: dict) -> str:
    """The report as a text table."""
    cpu = f"{report['cpu']}, " if report.get("cpu") else ""
    lines = [f"device {report['device']} x{report['devices']}, {report['dtype']}, {cpu}"
             f"{report['cores']} cores, jax {report['versions']['jax']}, model {report['model']}, "
             f"medians of {report['repeats']}"
             + (f", limits {report['limits']} at {report['limit_fraction']:g} of the unbounded "
                "peak" if report.get("limits") else ""),
             f"XLA_FLAGS {report.get('xla_flags') or '(none)'}"]
    if report.get("objective"):
        norm = report["objective"]["norm"] or "the limit's, else ball"
        lines.append(f"objective {report['objective']['cost']}, norm {norm}; fuel rows "
                     "marked *, their last column the fuel delta-v [km/s]")
    lines.append(f"{'method':<11} {'batch':>5} {'N':>6} {'iter [ms]':>10} {'iter/scn [ms]':>13} "
                 f"{'solve [s]':>10} {'scn/s':>9} {'it':>3} {'compile [s]':>11} "
                 f"{'effort':>12} {'truth err [km]':>14}")

    def fmt(v, spec):
        return format(v, spec) if isinstance(v, int | float) and math.isfinite(v) else "-"

    for r in report["results"]:
        it = r.get("iteration_s_median")
        fuel = r.get("objective") == "fuel"
        name = r["method"] + ("*" if fuel else "")
        lines.append(
            f"{name:<11} {r['batch']:>5} {r['N']:>6} "
            f"{fmt(it * 1e3 if it else None, '10.3f'):>10} "
            f"{fmt(it * 1e3 / r['batch'] if it else None, '13.4f'):>13} "
            f"{r['solve_s_median']:>10.4f} {r['batch'] / r['solve_s_median']:>9.1f} "
            f"{r['iterations']:>3} {fmt(r['compile_s'], '11.2f'):>11} {r['effort']:>12.5e} "
            f"{fmt(r['terminal_position_error_max'], '14.2e'):>14}"
            + (f" {r['fuel_delta_v']:.9e}" if fuel else ""))
    for h in report["gmpsp_over_mpsp"]:
        lines.append(f"G-MPSP / MPSP-RK4 per iteration, batch {h['batch']}, N {h['N']}: "
                     f"{h['gmpsp_over_mpsp_rk4']:.2f}x")
    for h in report.get("fuel_over_energy", []):
        lines.append(f"fuel / energy solve, {h['method']} batch {h['batch']}, N {h['N']}: "
                     f"{h['fuel_over_energy']:.2f}x per scenario ({h['iterations'][0]} and "
                     f"{h['iterations'][1]} updates)")
    for h in report.get("peer_ratios", []):
        lines.append(f"{h['peer']}{' fuel' if h.get('objective') == 'fuel' else ''} re-solve / "
                     f"{h['method']} batch {h['batch']} "
                     f"({h['devices']} core{'s' if h['devices'] > 1 else ''}), N {h['N']}: "
                     f"{h['per_scenario']:.1f}x per scenario, {h['per_core']:.1f}x per core")
    for s in report["scaling"]:
        lines.append(f"scaling {s['method']} batch {s['batch']} {s['quantity']}: "
                     f"N^{s['exponent']:.2f} over N = {s['N']}")
    return "\n".join(lines)
