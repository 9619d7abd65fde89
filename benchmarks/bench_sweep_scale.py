"""A sweep of up to 10⁶ scenarios: how much of its wall time is spent outside compiled solves, and
whether its memory stays bounded by the chunk size.

    python benchmarks/bench_sweep_scale.py [--rows 1000000] [--small 125000] [--N 20]
                                           [--chunk 512] [--scheme euler]

Two sweeps of the same kind of grid (chief e × final ρ × final θ, MPSP on the Kepler model,
thesis-mpsp-ecc with t_f = N s, Δt = 1 s, truth-plant verification on), the small one first,
each through `sff_jax.run_sweep` into a fresh directory: the table, the vectorised validation
and batched params, one compiled call per chunk, Parquet written while the next chunk solves.
The sweep's program is compiled beforehand into a fresh compilation cache (the sweep's wall
time holds its trace and the cache read, not its compile). The host's work is timed as it
happens: building the table, validating it, building each chunk's params, converting each
chunk's results (once they are ready: waiting for the device is not counted) and writing
them. Printed per sweep:
wall time, host time and the host share = host / wall (an upper bound of the time spent
outside compiled solves: host work that overlaps a solve is counted too), and the
process's peak resident memory after it (`ru_maxrss`; the large sweep's peak equal to the
small one's means memory does not grow with the row count). Not a test: no thresholds.
"""

import argparse
import os
import resource
import shutil
import tempfile
import time

import jax
import jax.numpy as jnp

import sff_jax as sj
import sff_jax._batch.sweep as sweep
from sff_jax._batch.sweep import _device_layout, batch_solver, check_table, table_params
from sff_jax._runtime.environment import cpu_model

HOST = {}
"""Seconds of host work per step, and of waiting for the device ("wait")."""


def _timed(name, fn, wait=False):
    """`fn` with its time added to HOST[name] (counted once the device result it takes is
    ready; the wait goes to HOST["wait"])."""
    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        if wait:
            jax.block_until_ready(args[0])
        t1 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            HOST["wait"] = HOST.get("wait", 0.0) + t1 - t0
            HOST[name] = HOST.get(name, 0.0) + time.perf_counter() - t1
    return timed


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def _grid(rows: int) -> dict[str, str]:
    side = round(rows ** (1 / 3))
    if side ** 3 != rows:
        raise SystemExit(f"{rows} rows: need a cube (e.g. 1000000 = 100³)")
    return {"chief.e": f"0:0.3:{side}", "deputy.final.rho_km": f"2:20:{side}",
            "deputy.final.theta_deg": f"0:350:{side}"}


def _compile_s(base, table, scheme, chunk) -> float:
    """The sweep program's compile time (a cold call minus a warm one, on one chunk), stored
    in the compilation cache, where the sweep that follows finds it."""
    solver, _ = batch_solver("mpsp", base, scheme=scheme, columns=True)
    params = _device_layout(jax.device_put(
        table_params(check_table(base, table), table, slice(0, chunk), chunk)))
    t0 = time.perf_counter()
    jax.block_until_ready(solver(params))
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(solver(params))
    return cold - (time.perf_counter() - t0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=1_000_000, help="rows of the large sweep")
    parser.add_argument("--small", type=int, default=125_000, help="rows of the small sweep")
    parser.add_argument("--N", type=int, default=20, help="control steps (Δt = 1 s)")
    parser.add_argument("--chunk", type=int, default=512)
    parser.add_argument("--scheme", default="euler", help="MPSP's map: euler or rk4")
    args = parser.parse_args()
    print(f"device {jax.devices()[0].device_kind} ({jax.default_backend()}) x{jax.device_count()}"
          f", {cpu_model()}, {os.cpu_count()} cores, dtype {jnp.zeros(()).dtype}, "
          f"jax {jax.__version__}, sff_jax {sj.__version__}")
    print(f"MPSP-{args.scheme}, N = {args.N}, chunk {args.chunk}", flush=True)
    base = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=float(args.N))
    for name, wait in (("check_table", False), ("table_params", False),
                       ("solution_columns", True), ("write_parquet", False)):
        setattr(sweep, name, _timed(name, getattr(sweep, name), wait))
    root = tempfile.mkdtemp(prefix="sff_jax_sweep_scale_")
    sj.enable_compilation_cache(os.path.join(root, "xla"))  # the sweep finds the program
    try:
        for rows in (args.small, args.rows):
            chunk = min(args.chunk, rows)  # as run_sweep cuts it (one device)
            t0 = time.perf_counter()
            table = sj.sweep_table(_grid(rows))
            t_table = time.perf_counter() - t0
            compile_s = _compile_s(base, {k: v[:chunk] for k, v in table.items()},
                                   args.scheme, chunk)
            HOST.clear()
            HOST["sweep_table"] = t_table
            t0 = time.perf_counter()
            sj.run_sweep(base, table, os.path.join(root, f"rows{rows}"), method="mpsp",
                         scheme=args.scheme, chunk=chunk, progress=False)
            wall = time.perf_counter() - t0 + t_table
            wait = HOST.pop("wait")
            host, peak = sum(HOST.values()), _peak_mib()
            df = sj.read_sweep(os.path.join(root, f"rows{rows}"))
            print(f"{rows:>8} rows: wall {wall:7.1f} s (compiled beforehand in {compile_s:.1f} s)"
                  f", host {host:6.1f} s: host share {100 * host / wall:.1f} %, "
                  f"{rows / wall:.0f} "
                  f"scenarios/s; peak RSS {peak:.0f} MiB; {int(df['converged'].sum())} "
                  f"converged, max truth error {df['terminal_position_error'].max():.2e} km; "
                  f"host parts [s] {({k: round(v, 2) for k, v in HOST.items()})}, waiting for "
                  f"the device {wait:.1f} s", flush=True)
            del df, table
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
