"""A sweep of up to 10⁶ scenarios: how much of its wall time is spent outside compiled solves, and
whether its memory stays bounded by the chunk size.

    python benchmarks/bench_sweep_scale.py [--rows 1000000] [--N 200] [--chunk 16384]
                                           [--method mpsp-euler] [--small 100000]

Two sweeps of the same grid (chief e × final ρ × final θ, thesis-mpsp-ecc with t_f = N s, Δt
= 1 s), the small one first, each through `sff_jax.run_sweep` into a fresh directory: table,
vectorised validation and batched params, one compiled call per chunk, Parquet written while
the next chunk solves. Then the large sweep's chunks are solved again with nothing else
(params built and put on the device outside the timed calls): that is the time the sweep spends
in compiled solves. Printed per sweep: wall time, compile time (the first chunk's call minus
a warm one), solve time, the host share = (wall − compile − solve) / (wall − compile), and the
process's peak resident memory after it (`ru_maxrss`: the large sweep's peak equal to the small
one's means memory does not grow with the row count). Not a test: no thresholds.
"""

import argparse
import os
import platform
import resource
import shutil
import tempfile
import time

import jax
import jax.numpy as jnp

import sff_jax as sj
from sff_jax._batch.sweep import _device_layout, batch_solver, check_table, table_params


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def _grid(rows: int) -> dict[str, str]:
    side = round(rows ** (1 / 3))
    if side ** 3 != rows:
        raise SystemExit(f"--rows {rows}: need a cube (e.g. 1000000 = 100³)")
    return {"chief.e": f"0:0.3:{side}", "deputy.final.rho_km": f"2:20:{side}",
            "deputy.final.theta_deg": f"0:350:{side}"}


def _solve_only(base, table, method, chunk) -> tuple[float, float]:
    """(compile s, solve s): every chunk of `table` through the sweep's compiled call, params
    prepared outside the timed calls."""
    solver, _ = batch_solver(method, base)
    template = check_table(base, table)
    n = table["scenario"].size
    chunks = [slice(i, min(i + chunk, n)) for i in range(0, n, chunk)]
    first = _device_layout(jax.device_put(table_params(template, table, chunks[0], chunk)))
    t0 = time.perf_counter()
    jax.block_until_ready(solver(first))
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(solver(first))
    warm = time.perf_counter() - t0
    total = 0.0
    for rows in chunks:
        params = jax.block_until_ready(
            _device_layout(jax.device_put(table_params(template, table, rows, chunk))))
        t0 = time.perf_counter()
        jax.block_until_ready(solver(params))
        total += time.perf_counter() - t0
    return cold - warm, total


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=1_000_000, help="rows of the large sweep")
    parser.add_argument("--small", type=int, default=100_000, help="rows of the small sweep")
    parser.add_argument("--N", type=int, default=200, help="control steps (Δt = 1 s)")
    parser.add_argument("--chunk", type=int, default=16384)
    parser.add_argument("--method", default="mpsp-euler")
    args = parser.parse_args()
    print(f"device {jax.devices()[0].device_kind} ({jax.default_backend()}) x{jax.device_count()}"
          f", {_cpu_model()}, {os.cpu_count()} cores, dtype {jnp.zeros(()).dtype}, "
          f"jax {jax.__version__}, sff_jax {sj.__version__}")
    print(f"method {args.method}, N = {args.N}, chunk {args.chunk}")
    base = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=float(args.N))
    root = tempfile.mkdtemp(prefix="sff_jax_sweep_scale_")
    try:
        results = {}
        for rows in (args.small, args.rows):
            t0 = time.perf_counter()
            table = sj.sweep_table(_grid(rows))
            t_table = time.perf_counter() - t0
            compile_s, _ = _solve_only(base, {k: v[:args.chunk] for k, v in table.items()},
                                       args.method, args.chunk)
            t0 = time.perf_counter()
            sj.run_sweep(base, table, os.path.join(root, f"rows{rows}"), method=args.method,
                         chunk=args.chunk, progress=False)
            wall = time.perf_counter() - t0 + t_table
            results[rows] = (table, wall, compile_s, _peak_mib())
            df = sj.read_sweep(os.path.join(root, f"rows{rows}"))
            print(f"{rows:>8} rows: wall {wall:8.1f} s (table {t_table:.2f} s, compile "
                  f"~{compile_s:.1f} s), peak RSS {results[rows][3]:7.0f} MiB, "
                  f"{int(df['converged'].sum())} converged, "
                  f"max truth error {df['terminal_position_error'].max():.2e} km")
            del df
        table, wall, compile_s, _ = results[args.rows]
        _, solve_s = _solve_only(base, table, args.method, args.chunk)
        host = (wall - compile_s - solve_s) / (wall - compile_s)
        print(f"{args.rows:>8} rows: solves alone {solve_s:.1f} s, sweep {wall - compile_s:.1f} s "
              f"without compile: host share {100 * host:.1f} %")
        print(f"peak RSS {results[args.small][3]:.0f} MiB after {args.small} rows, "
              f"{results[args.rows][3]:.0f} MiB after {args.rows} rows")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
