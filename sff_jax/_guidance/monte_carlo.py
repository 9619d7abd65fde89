"""Monte Carlo of guided flights: batches of runs to a Parquet dataset, and its statistics
(docs/guidance.md, command line).

Run r of a Monte Carlo seeded with s draws its errors from `run_key(s, r)`, whatever batch,
process or method it is flown in: methods compared in one Monte Carlo see the same draws
(common random numbers), and a resumed Monte Carlo recomputes exactly the rows it lacks. The
directory is a sweep's (`sff_jax._batch.sweep_dir`): `pd.read_parquet(DIR)` reads the rows;
`_metadata.json` records what was flown; a resume is refused unless it continues the same
Monte Carlo; one writer at a time.
"""

import contextlib
import dataclasses
import json
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._batch.sweep import _over_devices, _undo_start, write_parquet
from sff_jax._batch.sweep_dir import (
    METADATA,
    DirectoryLock,
    SweepError,
    check_chunk,
    chunk_files,
    chunk_path,
    identity_digest,
    partial_path,
    prepare_directory,
    sweep_identity,
    warn,
)
from sff_jax._common.status import Status
from sff_jax._guidance.draws import run_key
from sff_jax._guidance.flight import Flight, Guidance, fly
from sff_jax._guidance.names import GUIDE_METHODS, GUIDED
from sff_jax._runtime.environment import environment
from sff_jax._runtime.progress import progress_bar
from sff_jax._scenario.scenario import Errors, Scenario

TERMINAL_COLUMNS = ("dx_km", "dxdot_km_s", "dy_km", "dydot_km_s", "dz_km", "dzdot_km_s")
"""The six components of a run's terminal error on the truth plant, Hill order."""
FLIGHT_COLUMNS = ("miss_km", "miss_v_km_s", "delta_v", "effort", "replans", "plan_status",
                  "plan_iterations", "replan_status", "replan_iterations", "updates", "success",
                  *TERMINAL_COLUMNS, "compute_s")
"""The result columns of every Monte-Carlo row (besides `method` and `run`)."""
UNITS = {"method": "", "run": "", "miss_km": "km", "miss_v_km_s": "km/s", "delta_v": "km/s",
         "effort": "km2/s3", "replans": "", "plan_status": "", "plan_iterations": "",
         "replan_status": "", "replan_iterations": "", "updates": "", "success": "",
         "compute_s": "s",
         **{c: "km/s" if c.endswith("km_s") else "km" for c in TERMINAL_COLUMNS}}
"""The unit of every Monte-Carlo column ("" dimensionless), written as Parquet field
metadata."""


def guide_solver(method: str, *, max_iter: int | None = None):
    """(solver, open_loop) for a `GUIDE_METHODS` name."""
    from sff_jax._solve.timed import METHODS

    if method not in GUIDE_METHODS:
        raise SweepError(f"--method {method}: choose from {', '.join(GUIDE_METHODS)}")
    base = method.removesuffix("-open")
    spec = METHODS[base]
    solver = spec.make(max_iter=max_iter if base in GUIDED else None)
    return solver, method.endswith("-open")


BUNDLE_POINTS = 200
"""About how many points of each run's true trajectory a Monte Carlo keeps for its figures
(the first chunk's runs of each method, `trajectory_path`)."""


def trajectory_path(out_dir: str, method: str) -> str:
    """The true Hill trajectories (R, ~`BUNDLE_POINTS`, 6) of the first chunk of `method`'s
    runs, kept beside the rows for the trajectory bundle (NumPy `.npy`)."""
    return os.path.join(out_dir, f"_trajectories-{method}.npy")


def flight_arrays(flight: Flight) -> dict:
    """The per-run result arrays of a batched `Flight` (traceable, computed in the compiled
    call), with `trajectory`, its true Hill states at about `BUNDLE_POINTS` grid times."""
    err = flight.terminal_error
    n = flight.states.shape[-2] - 1
    keep = np.unique(np.append(np.arange(0, n + 1, max(1, n // BUNDLE_POINTS)), n))
    return {"trajectory": flight.states[..., keep, :], "miss_km": flight.miss_km,
            "miss_v_km_s": flight.miss_v_km_s,
            "delta_v": flight.delta_v, "effort": flight.effort, "replans": flight.replans,
            "plan_status": flight.plan_status, "plan_iterations": flight.plan_iterations,
            "replan_status": flight.replan_status,
            "replan_iterations": flight.replan_iterations, "updates": flight.updates,
            "success": flight.success,
            **{c: err[..., i] for i, c in enumerate(TERMINAL_COLUMNS)}}


_LABELS = np.array([Status(code).label for code in range(max(Status) + 1)])
NO_PLAN = "none"
"""The status label of a plan that was not made: a feedback controller's, or the re-plans
of a flight that made none (open loop)."""


def status_labels(method: str, columns: dict) -> dict:
    """`plan_status` and `replan_status` as labels (`Status` names, or `NO_PLAN`)."""
    plan = _LABELS[columns["plan_status"]]
    replan = _LABELS[columns["replan_status"]]
    if method.removesuffix("-open") not in GUIDED:
        plan = np.full(plan.shape, NO_PLAN, dtype=object)
    replan = np.where(columns["replans"] == 0, NO_PLAN, replan).astype(object)
    return {"plan_status": plan.astype(object), "replan_status": replan}


def first_flights(method: str, scenario: Scenario, guidance: Guidance, runs: int, **kwargs):
    """The full batched `Flight` of runs 0 … runs − 1 (`batch_flights` with `columns=False`,
    the batch padded to a multiple of the local devices)."""
    n_dev = len(jax.local_devices())
    fly = batch_flights(method, scenario, guidance, columns=False, **kwargs)
    flights = fly(jnp.arange(-(-runs // n_dev) * n_dev))
    return jax.tree.map(lambda a: a[:runs], flights)


def batch_flights(method: str, scenario: Scenario, guidance: Guidance, *,
                  model: str | None = None, max_iter: int | None = None, seed: int = 0,
                  columns: bool = True):
    """`jit(vmap(fly))` of `method` over run indices (int array (R,)): the runs' result arrays
    (`flight_arrays`), or with `columns=False` the batched `Flight`, over every local
    device."""
    solver, open_loop = guide_solver(method, max_iter=max_iter)
    if open_loop:
        guidance = dataclasses.replace(guidance, open_loop=True)
    params = scenario.params()
    errors = (scenario.errors or Errors()).params()
    guidance.schedule(scenario.n_steps, scenario.dt_s)  # refuse a bad schedule now

    def one(run):
        flight = fly(params, solver, key=run_key(seed, run), errors=errors,
                     guidance=guidance, model=model)
        return flight_arrays(flight) if columns else flight

    return jax.jit(_over_devices(jax.vmap(one)))


def guide_identity(scenario: Scenario, methods, guidance: Guidance, runs: int, seed: int,
                   chunk: int, model: str | None, max_iter: int | None) -> dict:
    """Everything that changes a row of a Monte Carlo (`sweep_identity`'s form)."""
    options = {"methods": list(methods), "guidance": guidance,
               "errors": dataclasses.asdict(scenario.errors or Errors()), "model": model,
               "max_iter": max_iter,
               # rows agree to rounding across machines, not bit for bit: a resume continues
               # on the kind and count of devices the Monte Carlo started on
               "devices": f"{jax.default_backend()} x{len(jax.local_devices())}"}
    return sweep_identity(scenario, "guide", options, f"runs={runs},seed={seed}", chunk,
                          {"runs": runs, "seed": seed})


def _guidance_record(guidance: Guidance) -> dict:
    return {f: getattr(guidance, f) for f in ("every_s", "min_horizon_s", "replan_iterations",
                                              "open_loop", "dt_s")}


def run_guide(scenario: Scenario, out_dir: str, *, methods=("mpsp",), runs: int = 100,
              seed: int = 0, guidance: Guidance | None = None, model: str | None = None,
              max_iter: int | None = None, chunk: int = 64, resume: bool = False,
              progress: bool = True, metadata: dict | None = None) -> dict:
    """Fly `runs` runs of each of `methods` (`GUIDE_METHODS`) on `scenario` under its
    `[errors]` and write one row per (method, run) to `out_dir` (`FLIGHT_COLUMNS`; statuses
    as labels). Returns the metadata record (`_metadata.json`).

    Chunks of `chunk` runs of one method are flown as one compiled call each (padded to the
    chunk size; every local device takes a slice) and written as they finish, so a killed
    Monte Carlo is continued by `resume=True`, which flies only the missing or damaged
    chunks. `compute_s` is each chunk's wall time (compile excluded) divided by the runs it
    flew, padding included.
    """
    guidance = Guidance() if guidance is None else guidance
    methods = tuple(methods)
    if not methods:
        raise SweepError("--method: name at least one method")
    for m in methods:
        guide_solver(m)
    if len(set(methods)) != len(methods):
        raise SweepError(f"--method {','.join(methods)}: a method is named twice")
    if isinstance(runs, bool) or not isinstance(runs, int | np.integer) or runs < 1:
        raise SweepError(f"--runs {runs}: must be an integer >= 1")
    if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or chunk < 1:
        raise SweepError(f"--chunk {chunk}: must be an integer >= 1")
    try:
        guidance.schedule(scenario.n_steps, scenario.dt_s)
    except ValueError as err:
        raise SweepError(str(err).replace("every_s", "--every-s")) from None
    n_dev = len(jax.local_devices())
    chunk = -(-min(int(chunk), runs) // n_dev) * n_dev
    per_method = -(-runs // chunk)
    identity = guide_identity(scenario, methods, _guidance_record(guidance), runs, seed, chunk,
                              model, max_iter)
    tag = identity_digest(identity)
    created = prepare_directory(out_dir, identity, resume=resume)
    lock = DirectoryLock(out_dir).acquire()
    record = {**(metadata or {}), "methods": list(methods), "runs": runs, "seed": seed,
              "chunk": chunk, "chunks": per_method * len(methods),
              "guidance": _guidance_record(guidance), "scenario": scenario.summary(),
              "identity": identity, **environment()}
    meta_path = os.path.join(out_dir, METADATA)
    written = 0
    try:
        if not (resume and os.path.exists(meta_path)):
            with open(partial_path(meta_path), "w", encoding="utf-8") as f:
                json.dump(record, f, indent=2)
            os.replace(partial_path(meta_path), meta_path)
        present = chunk_files(out_dir)
        todo = []
        for mi, method in enumerate(methods):
            for ci in range(per_method):
                i = mi * per_method + ci
                rows = np.arange(ci * chunk, min((ci + 1) * chunk, runs))
                path = chunk_path(out_dir, i)
                with contextlib.suppress(FileNotFoundError):
                    os.remove(partial_path(path))
                if i in present:
                    expected = {"method": np.array([method] * rows.size, dtype=object),
                                "run": rows}
                    problem = check_chunk(path, expected, FLIGHT_COLUMNS, tag)
                    if problem is None:
                        continue
                    warn(f"{path} is damaged ({problem}): recomputing it")
                    os.remove(path)
                todo.append((i, method, rows))
        left = sum(rows.size for _, _, rows in todo)
        bar = progress_bar(runs * len(methods), initial=runs * len(methods) - left, unit="runs",
                           enabled=progress)
        flights = {}
        for i, method, rows in todo:
            padded = jnp.asarray(np.concatenate([rows, np.full(chunk - rows.size, rows[-1])]))
            if method not in flights:  # compiled ahead, so that compute_s is the flights'
                flights[method] = batch_flights(method, scenario, guidance, model=model,
                                                max_iter=max_iter, seed=seed).lower(
                                                    padded).compile()
            t0 = time.perf_counter()
            out = jax.block_until_ready(flights[method](padded))
            wall = time.perf_counter() - t0
            columns = {"method": np.array([method] * rows.size, dtype=object), "run": rows}
            trajectories = np.asarray(out.pop("trajectory"))[:rows.size]
            for key, value in out.items():
                columns[key] = np.asarray(value)[:rows.size]
            columns.update(status_labels(method, columns))
            columns["compute_s"] = np.full(rows.size, wall / chunk)
            write_parquet(chunk_path(out_dir, i), columns, tag, UNITS.get)
            if rows[0] == 0:  # the first chunk's trajectories, for the bundle figure
                path = trajectory_path(out_dir, method)
                with open(partial_path(path), "wb") as f:
                    np.save(f, trajectories)
                os.replace(partial_path(path), path)
            written += 1
            bar.update(rows.size)
        bar.close()
    except BaseException:
        if created and written == 0 and not chunk_files(out_dir):
            lock.release()
            _undo_start(out_dir, created)
        raise
    finally:
        lock.release()
    return record


def read_guide(out_dir: str):
    """The rows of a Monte-Carlo directory as a pandas DataFrame, sorted by method (in the
    order flown) and run. A missing chunk is refused, naming it."""
    import pandas as pd

    from sff_jax._batch.sweep_dir import read_metadata

    if not os.path.isdir(out_dir):
        raise SweepError(f"{out_dir}: no such directory")
    meta = read_metadata(out_dir)
    files = chunk_files(out_dir)
    missing = [i for i in range(int(meta.get("chunks", 0))) if i not in files]
    if missing:
        raise SweepError(f"{out_dir}: chunk {chunk_path(out_dir, missing[0])} is missing "
                         f"({len(missing)} of {meta['chunks']}); rerun with --resume")
    df = pd.read_parquet(out_dir)
    order = {m: i for i, m in enumerate(meta.get("methods", []))}
    df["_order"] = df["method"].map(order)
    return df.sort_values(["_order", "run"]).drop(columns="_order").reset_index(drop=True)


def _binomial_cdf(k: np.ndarray, n: int, q: float) -> np.ndarray:
    """P(X ≤ k) for X ~ Binomial(n, q), from log-pmfs (no SciPy at run time)."""
    j = np.arange(n + 1)
    logpmf = (np.vectorize(math.lgamma)(n + 1.0) - np.vectorize(math.lgamma)(j + 1.0)
              - np.vectorize(math.lgamma)(n - j + 1.0) + j * math.log(q)
              + (n - j) * math.log1p(-q))
    cdf = np.cumsum(np.exp(logpmf - logpmf.max()))
    cdf /= cdf[-1]
    return cdf[np.clip(k, 0, n)]


def quantile_ci(values, q: float, level: float = 0.95) -> tuple[float, float, float]:
    """(estimate, lower, upper) of the q-quantile of `values`: the sample quantile, and the
    distribution-free confidence interval between two order statistics X_(l) ≤ x_q ≤ X_(u)
    with P ≥ `level` under Binomial(n, q) (NaN bounds where the sample is too small to give
    one)."""
    x = np.sort(np.asarray(values, dtype=float))
    n = x.size
    if n == 0:
        return (math.nan,) * 3
    estimate = float(np.quantile(x, q))
    cdf = _binomial_cdf(np.arange(n + 1), n, q)
    alpha = (1.0 - level) / 2.0
    lo = int(np.searchsorted(cdf, alpha, side="left"))  # P(X <= lo) >= alpha
    hi = int(np.searchsorted(cdf, 1.0 - alpha, side="left")) + 1
    lower = float(x[lo - 1]) if lo >= 1 else math.nan
    upper = float(x[hi - 1]) if hi <= n else math.nan
    return estimate, lower, upper


PERCENTILES = (50, 95, 99)


def guide_summary(df) -> dict:
    """Per method: run count, and for `miss_km`, `miss_v_km_s`, `delta_v` the 50/95/99th
    percentiles with their 95 % confidence intervals (`quantile_ci`) and the mean with its
    normal-theory 95 % interval; the re-plans' worst status counts."""
    out = {}
    for method, rows in df.groupby("method", sort=False):
        entry = {"runs": int(len(rows))}
        for col in ("miss_km", "miss_v_km_s", "delta_v"):
            v = rows[col].to_numpy(dtype=float)
            stats = {}
            for p in PERCENTILES:
                est, lo, hi = quantile_ci(v, p / 100.0)
                stats[f"p{p}"] = est
                stats[f"p{p}_ci"] = [lo, hi]
            mean, half = float(np.mean(v)), 1.96 * float(np.std(v, ddof=1)) / math.sqrt(
                max(v.size, 1)) if v.size > 1 else math.nan
            stats["mean"] = mean
            stats["mean_ci"] = [mean - half, mean + half]
            entry[col] = stats
        entry["replan_status"] = {str(k): int(c) for k, c in
                                  rows["replan_status"].value_counts().items()}
        entry["plan_status"] = {str(k): int(c) for k, c in
                                rows["plan_status"].value_counts().items()}
        out[str(method)] = entry
    return out
