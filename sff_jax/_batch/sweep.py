"""Batch sweeps: a table of scenarios (grid or Monte Carlo over scenario axes) solved chunk by
chunk with one compiled, vmapped call per chunk, written to disk as it goes.

Output (a directory): `_metadata.json` (versions, device, dtype, command line, seed, axes,
base scenario, chunk size, and the sweep's identity) and one Parquet file per chunk,
`chunk-00000.parquet`, …, each written to a hidden temporary name and renamed, so a killed
sweep loses at most the chunk in flight and `resume=True` solves only the missing chunks.
Parquet because it is columnar, typed and compressed, keeps float64 exactly, and the directory
reads as one dataset: `pd.read_parquet(DIR)`, `pyarrow.dataset.dataset(DIR)`,
`pl.read_parquet(f"{DIR}/*.parquet")` (every other file's name starts with `_` or `.`). Each
chunk's schema carries the unit of every column (field metadata `unit`), the sweep's identity
digest and the sff_jax version.
`read_sweep` returns the rows as one pandas DataFrame sorted by scenario index, or a grid
sweep as an `xarray.Dataset` with its axes as dimensions.

Set-up has no Python per row: the table is built with array operations, every row is
validated at once (`check_table`: the rows an array test marks are checked by the one-row
reference `row_scenario`, which names the first refused one), and each chunk's params are
built from row 0's scenario and the table's columns (`table_params`, equal bit for bit to one
`Scenario` per row). The next chunk's solve is dispatched before the last chunk's results are
converted and written, so host work overlaps the solve, and at most two chunks are held.

Chunks have a fixed size: the last one is padded with copies of its last scenario (the padded
rows are dropped), so every chunk runs the same compiled function. With several devices each
chunk is laid out over a 1-D mesh of all of this process's devices (`NamedSharding`, batch
axis split) and the chunk size is rounded up to a multiple of the device count. A chunk is
never larger than the sweep (a `--chunk` beyond the row count is cut to it, rounded up to the
device count). Several processes (`--distributed`) each solve their own chunks on their own
devices and write their own files: nothing crosses between processes until the end.

The output directory's rules (identity checked on resume, no reuse of another sweep's files, one
writer, damaged chunks recomputed) are `sff_jax._batch.sweep_dir`'s.
"""

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._batch.axes import (  # noqa: F401  (AxisSpec re-exported)
    _DIST,
    _GRID,
    _VALUE,
    AXES,
    AXIS_ALIASES,
    J2_COLUMN,
    AxisSpec,
    axis_key,
    canonical_identity,
)
from sff_jax._batch.sweep_dir import (
    IDENTITY_KEY,
    LEGACY_METADATA,
    METADATA,
    DirectoryLock,
    SweepError,
    check_chunk,
    chunk_files,
    chunk_path,
    identity_digest,
    metadata_path,
    partial_path,
    prepare_directory,
    read_metadata,
    remove_directories,
    sweep_identity,
    warn,
)
from sff_jax._common.constants import J2_EARTH, R_EARTH_KM
from sff_jax._common.status import Status
from sff_jax._runtime.distributed import barrier
from sff_jax._runtime.environment import environment
from sff_jax._runtime.progress import progress_bar
from sff_jax._runtime.resources import HOST_BYTES_PER_ROW, check_fits, solve_bytes
from sff_jax._scenario.keys import key_setter
from sff_jax._scenario.params import ScenarioParams
from sff_jax._scenario.scenario import Limits, PlantOverride, Scenario, ScenarioError
from sff_jax._scoring.solution import Solution
from sff_jax._solve.solvers import solve
from sff_jax._solve.timed import METHODS, default_model, method_solver
from sff_jax._static_programming.iteration import IterationOptions

J2_CHOICES = ("on", "off", "both")


def parse_axis(name: str, spec: str, samples: int | None, rng: np.random.Generator):
    """The values of axis `name` (a scenario key, or a short alias as the CLI flag gave it)
    from `spec`: a grid `START:STOP:COUNT` (inclusive), one value, or (with `samples`)
    `uniform(lo,hi)` / `normal(mean,std)` drawn from `rng`. Errors name the flag as given."""
    flag = f"--{name.replace('_', '-')}" if name in AXIS_ALIASES else f"--axis {name}"
    if m := _GRID.match(spec):
        if samples is not None:
            raise SweepError(f"{flag} {spec}: with --samples give a distribution such as "
                             "uniform(0,0.5) or one value, not a grid")
        start, stop, count = float(m[1]), float(m[2]), int(m[3])
        if not (math.isfinite(start) and math.isfinite(stop)):
            raise SweepError(f"{flag} {spec}: START and STOP must be finite numbers")
        if count < 1:
            raise SweepError(f"{flag} {spec}: COUNT must be >= 1")
        _check_rows(count, f"{flag} {spec}")
        if count == 1 and start != stop:
            raise SweepError(f"{flag} {spec}: one point needs START = STOP")
        return np.linspace(start, stop, count)
    if m := _DIST.match(spec):
        if samples is None:
            raise SweepError(f"{flag} {spec}: a distribution needs --samples S")
        kind, p1, p2 = m[1], float(m[2]), float(m[3])
        if not (math.isfinite(p1) and math.isfinite(p2)):
            raise SweepError(f"{flag} {spec}: the parameters must be finite numbers")
        if kind == "uniform":
            if not p1 < p2:
                raise SweepError(f"{flag} {spec}: uniform(lo,hi) needs lo < hi")
            return rng.uniform(p1, p2, samples)
        if not p2 > 0:
            raise SweepError(f"{flag} {spec}: normal(mean,std) needs std > 0")
        return rng.normal(p1, p2, samples)
    if m := _VALUE.match(spec):
        return np.array([float(m[1])])
    raise SweepError(f"{flag} {spec!r}: expected START:STOP:COUNT (e.g. 0:0.5:11), one value, "
                     "uniform(lo,hi) or normal(mean,std)")


def _check_rows(n_rows: int, what: str) -> None:
    """Raise `ResourceError` when `n_rows` sweep rows cannot fit in host memory."""
    check_fits(f"{what}: {n_rows} rows", n_rows * HOST_BYTES_PER_ROW,
               "fewer rows; a sweep keeps every row on the host", plural=True)


def check_sweep_size(n_rows: int, chunk: int, method: str, n_steps: int) -> None:
    """Raise `ResourceError` when a sweep's rows (host) and chunk (one compiled call) cannot
    fit in memory."""
    check_fits(f"a sweep of {n_rows} rows with --chunk {chunk} at N = {n_steps}",
               n_rows * HOST_BYTES_PER_ROW + solve_bytes(method, n_steps, chunk),
               "use a smaller --chunk, fewer rows or fewer steps")


def sweep_table(axes: dict[str, str], *, j2: str | None = None, samples: int | None = None,
                seed: int = 0) -> dict[str, np.ndarray]:
    """The sweep's input columns (one row per scenario). Grids combine as a full product, over
    the axes in `AXES` order whatever the order of `axes`, the last of them fastest, and
    `model.j2` (`j2="both"`) faster still; with
    `samples`, distribution axes are drawn together (S rows, axes in `AXES` order, from
    `seed`) and single values are held. `axes` maps scenario keys (or their short aliases) to
    specs; the columns are the keys. `j2`: "on", "off" or "both" (doubles the rows)."""
    keyed, given = {}, {}
    for name, spec in axes.items():
        key = axis_key(name)
        if key in keyed:
            raise SweepError(f"axis {key} given twice")
        keyed[key], given[key] = spec, name
    axes = keyed
    if samples is not None and samples < 1:
        raise SweepError(f"--samples {samples}: must be >= 1")
    if samples is not None:
        _check_rows(samples, f"--samples {samples}")
    if j2 is not None and j2 not in J2_CHOICES:
        raise SweepError(f"--j2 {j2}: choose one of {', '.join(J2_CHOICES)}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise SweepError(f"--seed {seed}: must be an integer >= 0")
    rng = np.random.default_rng(seed)
    values = {name: parse_axis(given[name], axes[name], samples, rng)
              for name in AXES if name in axes}
    names = list(values)
    j2_factor = 2 if j2 == "both" else 1
    _check_rows((samples if samples is not None else math.prod(v.size for v in values.values()))
                * j2_factor, "the sweep table (the product of the grid axes)")
    if samples is not None:
        columns = [np.broadcast_to(values[n], (samples,)) for n in names]
    else:  # the full product over the axes in `AXES` order (not the order given), the last
        # of them fastest (the order of itertools.product); model.j2 (--j2 both) faster still
        columns = [g.ravel() for g in np.meshgrid(*(values[n] for n in names), indexing="ij")]
    n_base = samples if samples is not None else math.prod(c.size for c in values.values())
    j2_values = {"on": [True], "off": [False], "both": [False, True]}.get(j2, [None])
    table = {AXES[n].column: np.repeat(np.asarray(c, dtype=np.float64), len(j2_values))
             for n, c in zip(names, columns, strict=True)}
    if j2 is not None:
        table[J2_COLUMN] = np.tile(np.array(j2_values, dtype=bool), n_base)
    n_rows = n_base * len(j2_values)
    table = {"scenario": np.arange(n_rows, dtype=np.int64), **table}
    return table


def row_scenario(base: Scenario, table: dict[str, np.ndarray], k: int) -> Scenario:
    """The validated scenario of row `k` of `table` (the reference every vectorised path of
    the sweep is tested against); a row the scenario rules refuse raises `SweepError` with its
    index and values."""
    by_column = {a.column: a for a in AXES.values()}
    changes: dict[str, dict] = {}
    for column, values in table.items():
        if column in by_column:
            axis = by_column[column]
            changes.setdefault(axis.section, {})[axis.field] = float(values[k])
    empty = {"plant": PlantOverride(), "limits": Limits(u_max_km_s2=1.0)}
    top = {section: dataclasses.replace(getattr(base, section) or empty[section], **fields)
           for section, fields in changes.items() if section is not None}
    top.update(changes.get(None, {}))
    if J2_COLUMN in table:  # J2 on/off is the world's: the design model's and the plant's
        top["j2"] = bool(table[J2_COLUMN][k])
        if base.plant is not None or "plant" in top:
            top["plant"] = dataclasses.replace(top.get("plant", base.plant),
                                               j2=bool(table[J2_COLUMN][k]))
    try:  # all of a row's changes at once: validated as one scenario
        return base.replace(**top)
    except ScenarioError as err:
        where = ", ".join(f"{c}={table[c][k]:g}" for c in table if c != "scenario")
        raise SweepError(f"scenario {k} ({where}): {err}") from None


def table_scenarios(base: Scenario, table: dict[str, np.ndarray]) -> list[Scenario]:
    """The validated scenario of every row (one Python object per row: for small tables and
    as the reference; `run_sweep` validates and builds its batches vectorised)."""
    return [row_scenario(base, table, k) for k in range(table["scenario"].size)]


def _column(table, key, default) -> np.ndarray:
    return np.asarray(table[key] if key in table else default, dtype=np.float64)


def suspect_rows(template: Scenario, table: dict[str, np.ndarray]) -> np.ndarray:
    """Rows (bool, per row) that may break a scenario rule, found with array operations: a
    non-finite value, a ≤ 0 or e ∉ [0, 1) (chief and plant), ρ < 0, μ ≤ 0, q < 0, r ≤ 0,
    u_max ≤ 0, a perigee below the Earth. `template` is row 0's scenario (the layout every row
    shares). Never misses a row `row_scenario` refuses (tested); the rows it marks are
    checked by `row_scenario`, which names the first bad one."""
    n = table["scenario"].size
    bad = np.zeros(n, dtype=bool)
    for column in table:
        if column in AXES:
            bad |= ~np.isfinite(np.asarray(table[column], dtype=np.float64))
    positive = ["chief.a_km", "plant.a_km", "model.mu_km3_s2", "weights.r",
                "limits.u_max_km_s2"]
    for key in positive:
        if key in table:
            bad |= ~(np.asarray(table[key], dtype=np.float64) > 0)
    for key in ("deputy.initial.rho_km", "deputy.final.rho_km", "weights.q"):
        if key in table:
            bad |= ~(np.asarray(table[key], dtype=np.float64) >= 0)
    a = _column(table, "chief.a_km", template.chief.a_km)
    e = _column(table, "chief.e", template.chief.e)
    plant = template.plant or PlantOverride()
    plant_a = _column(table, "plant.a_km", a if plant.a_km is None else plant.a_km)
    plant_e = _column(table, "plant.e", e if plant.e is None else plant.e)
    for ecc in (e, plant_e):
        bad |= ~((ecc >= 0) & (ecc < 1))
    if not template.allow_subsurface_perigee:
        for sma, ecc in ((a, e), (plant_a, plant_e)):
            bad |= ~(sma * (1.0 - ecc) >= R_EARTH_KM)
    return np.broadcast_to(bad, (n,))


def check_table(base: Scenario, table: dict[str, np.ndarray]) -> Scenario:
    """Validate every row of `table` with array operations (`suspect_rows`, each marked row
    checked by `row_scenario`, the first refused one named in the `SweepError`); returns
    row 0's scenario, the template of `table_params`."""
    template = row_scenario(base, table, 0)
    for k in np.flatnonzero(suspect_rows(template, table)):
        row_scenario(base, table, int(k))
    return template


def _plant_setter(key: str):
    field = {"plant.a_km": "a", "plant.e": "e"}[key]
    return lambda p, v: eqx.tree_at(lambda q: getattr(q.plant, field), p, v)


def _host_params(template: Scenario) -> ScenarioParams:
    """`template.params()` as NumPy scalars: made once per sweep, so that building a chunk's
    params runs no JAX operation (one would wait behind the solve in flight)."""
    return jax.tree.map(lambda leaf: np.asarray(leaf, dtype=np.float64), template.params())


def table_params(template: Scenario, table: dict[str, np.ndarray], rows: slice,
                 size: int | None = None, *, host: ScenarioParams | None = None
                 ) -> ScenarioParams:
    """The `ScenarioParams` of `rows` of `table` as NumPy arrays with a leading batch axis,
    built with array operations from `template` (row 0's scenario, `check_table`) and the
    key setters of `sff_jax.params_with`; equal bit for bit to `stack_params` of the rows'
    scenarios (tested). `size`: pad to this many rows with copies of the last one; `host`:
    `_host_params(template)`, if already made."""
    n = rows.stop - rows.start
    size = n if size is None else size
    take = np.minimum(np.arange(rows.start, rows.start + size), rows.stop - 1)
    host = _host_params(template) if host is None else host
    params = jax.tree.map(lambda leaf: np.full(size, leaf), host)
    for column, values in table.items():
        if column in AXES:
            set_ = (_plant_setter(column) if column.startswith("plant.")
                    else key_setter(template, column))
            params = set_(params, np.asarray(values, dtype=np.float64)[take])
    if J2_COLUMN in table:
        j2 = np.where(np.asarray(table[J2_COLUMN], dtype=bool)[take], J2_EARTH, 0.0)
        params = eqx.tree_at(lambda q: (q.dynamics.j2, q.plant.j2), params, (j2, j2))
    return params


def stack_params(scenarios: list[Scenario]):
    """The scenarios' `ScenarioParams` stacked along a leading batch axis (all must share
    `n_steps`, the static grid size)."""
    steps = {s.n_steps for s in scenarios}
    if len(steps) != 1:
        raise SweepError(f"every scenario of a sweep needs the same number of steps, got "
                         f"{sorted(steps)}")
    params = [s.params() for s in scenarios]
    return jax.tree.map(lambda *v: jnp.asarray(np.stack([np.asarray(x) for x in v])), *params)


def batch_solver(method: str, base: Scenario, *, model: str | None = None,
                 scheme: str | None = None, guess: str | None = None,
                 max_iter: int | None = None, sdc: int | str | None = None,
                 design: str | None = None, posing: str | None = None,
                 columns: bool = False):
    """`jit(vmap(solve))` of `method` with its options: one compiled function for every chunk
    of the sweep (same chunk size and grid). It returns the batched `Solution`, or with
    `columns` only its `result_arrays` (what a sweep writes)."""
    if method not in METHODS or not METHODS[method].jitted:
        jax_methods = [m for m, s in METHODS.items() if s.jitted]
        raise SweepError(f"--method {method}: a sweep runs one of {', '.join(jax_methods)}")
    given = {k: v for k, v in (("scheme", scheme), ("guess", guess), ("sdc", sdc),
                               ("design", design), ("posing", posing)) if v is not None}
    try:
        solver, _, guess = method_solver(method, max_iter=max_iter, **given)
    except ValueError as err:
        raise SweepError(str(err)) from None
    model = model or default_model(method, base)
    options = {"model": model, **given}
    if max_iter is not None:
        options["options"] = IterationOptions(max_iter=int(max_iter))
    batched = jax.vmap(lambda p: solve(p, solver, model=model, guess=guess))

    def batched_columns(p):
        return result_arrays(batched(p))

    return jax.jit(_over_devices(batched_columns if columns else batched)), options


def _mesh() -> jax.sharding.Mesh:
    return jax.sharding.Mesh(np.array(jax.local_devices()), ("batch",))


def _over_devices(batched):
    """With several devices, run `batched` on each device's slice of the batch independently
    (`shard_map` over the 1-D mesh: no cross-device traffic, each device's iteration loops
    stop on their own), rather than leaving the partitioning of the solver to GSPMD.
    `check_vma=False`: the solver has no collectives, and diffrax's loops do not carry the
    varying-axis types."""
    if len(jax.local_devices()) == 1:
        return batched
    spec = jax.sharding.PartitionSpec("batch")
    return jax.shard_map(batched, mesh=_mesh(), in_specs=spec, out_specs=spec, check_vma=False)


RESULT_COLUMNS = ("status", "converged", "iterations", "terminal_position_error",
                  "terminal_velocity_error", "predicted_terminal_position_error",
                  "rho_error_pct", "effort", "delta_v")
"""The result columns every sweep row has (methods add their extras): the names and per-row
shapes of the `Solution` attributes (km, km/s, %, km²/s³, km/s)."""


_STATUS_LABELS = np.array([Status(code).label for code in range(max(Status) + 1)])


def result_arrays(sol: Solution) -> dict[str, jax.Array]:
    """The per-scenario result quantities of a batched `Solution` (`RESULT_COLUMNS`' sources
    and the method's one-value-per-scenario extras). Traceable: the sweep computes them inside
    its compiled call, so a chunk's results come back as plain arrays (no operation runs on
    them after the call, where it would wait behind the next chunk's solve)."""
    return {
        "status": sol.status,
        "iterations": sol.iterations,
        "terminal_position_error": sol.terminal_position_error,
        "terminal_velocity_error": sol.terminal_velocity_error,
        "predicted_terminal_position_error": sol.predicted_terminal_position_error,
        "rho_error_pct": sol.rho_error_pct,
        "effort": sol.effort,
        "delta_v": sol.delta_v,
        # method extras, one value per scenario (CARE residuals, settling time, the LQR + NN
        # identified-disturbance error, ...)
        **{key: v for key, v in sol.info.items() if jnp.ndim(v) == 1},
    }


def solution_columns(results: dict[str, jax.Array]) -> dict[str, np.ndarray]:
    """The per-scenario result columns (NumPy) of a chunk from its `result_arrays`."""
    columns = {key: np.asarray(v) for key, v in results.items()}
    status = columns.pop("status")
    return {"status": _STATUS_LABELS[status], "converged": status == Status.CONVERGED,
            "iterations": columns.pop("iterations").astype(np.int64), **columns}


def _device_layout(tree):
    """Lay the batch axis over all devices (1-D mesh) when there are several."""
    if len(jax.local_devices()) == 1:
        return tree
    sharding = jax.sharding.NamedSharding(_mesh(), jax.sharding.PartitionSpec("batch"))
    return jax.device_put(tree, sharding)


RESULT_UNITS = {"status": "", "converged": "", "iterations": "",
                "terminal_position_error": "km", "terminal_velocity_error": "km/s",
                "predicted_terminal_position_error": "km", "rho_error_pct": "%",
                "effort": "km2/s3", "delta_v": "km/s", "scenario": "", J2_COLUMN: ""}
"""The unit of every column a sweep always writes (`AXES` has the axes'); "" is
dimensionless (a label, a flag, a count or a ratio)."""
VERSION_KEY = "sff_jax.version"
"""The Parquet schema-metadata key of the sff_jax version that wrote a chunk."""


def column_unit(column: str) -> str | None:
    """The unit of a sweep column ("" dimensionless), or None where the method's extra column
    has none recorded."""
    if column in AXES:
        return AXES[column].unit
    return RESULT_UNITS.get(column)


def write_parquet(path: str, columns: dict[str, np.ndarray], identity: str,
                   unit_of=None) -> None:
    """Write a chunk (to a hidden temporary name, then renamed), with each column's unit as
    field metadata (`unit_of(column)`, default `column_unit`) and the sweep's identity digest
    and the sff_jax version as schema metadata."""
    unit_of = column_unit if unit_of is None else unit_of
    import pyarrow as pa
    import pyarrow.parquet as pq

    from sff_jax._version import __version__

    tmp = partial_path(path)
    table = pa.table(columns)
    fields = [field.with_metadata({"unit": unit}) if (unit := unit_of(field.name))
              is not None else field for field in table.schema]
    table = table.cast(pa.schema(fields, metadata={IDENTITY_KEY: identity,
                                                   VERSION_KEY: __version__}))
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def table_digest(table: dict[str, np.ndarray]) -> str:
    """A fingerprint of the input table, so `--resume` refuses a directory of another sweep."""
    h = hashlib.sha256()
    for key in sorted(table):
        h.update(key.encode())
        h.update(np.ascontiguousarray(table[key]).tobytes())
    return h.hexdigest()[:16]


def _options_record(options: dict) -> dict:
    return {k: (v if isinstance(v, str | int | float) else repr(v)) for k, v in options.items()}


def _chunk_rows(i: int, chunk: int, n_rows: int) -> slice:
    return slice(i * chunk, min((i + 1) * chunk, n_rows))


def _undo_start(out_dir: str, created) -> None:
    """Remove what a sweep that failed before writing any chunk wrote (its metadata, and the
    directories it created: `prepare_directory`'s list, innermost first, or True for
    `out_dir` alone), so that it does not block the corrected rerun and leaves no empty
    parents of `--out a/b` behind."""
    meta = os.path.join(out_dir, METADATA)
    for path in (meta, partial_path(meta)):
        with contextlib.suppress(FileNotFoundError):
            os.remove(path)
    if created is True:
        created = [out_dir]
    remove_directories(created or [])  # each only if nothing else is in it


def run_sweep(base: Scenario, table: dict[str, np.ndarray], out_dir: str, *, method: str,
              chunk: int = 256, resume: bool = False, metadata: dict | None = None,
              progress: bool = True, **solver_options) -> dict:
    """Solve every row of `table` (from `sweep_table`) and write the results to `out_dir`.

    Returns the metadata record (also written as `_metadata.json`). Each process of a
    multi-process run (`jax.distributed.initialize`) solves the chunks i with
    i mod process_count = process_index on its own devices and writes their files; process 0
    prepares the directory and writes the metadata while the others wait, then they join it as
    a resume of the same sweep (a different identity is refused). A process that dies leaves
    its missing chunks, which rerunning the same command with `--resume` solves.

    Everything is checked before any compute: every row's scenario, the solver options, the
    memory a chunk needs (`sff_jax._runtime.resources`), and the directory
    (`sff_jax._batch.sweep_dir`: a
    new sweep never reuses files of another, a resume only continues the same sweep, one
    writer per process index, damaged chunks recomputed). A sweep that fails before writing
    any chunk removes the directory it created.
    """
    if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or chunk < 1:
        raise SweepError(f"--chunk {chunk}: must be an integer >= 1")
    n_dev = len(jax.local_devices())
    n_rows = table["scenario"].size
    # No chunk larger than the sweep (it would only solve padding), a multiple of the devices.
    chunk = -(-min(int(chunk), max(n_rows, 1)) // n_dev) * n_dev
    check_sweep_size(n_rows, chunk, method, base.n_steps)
    template = check_table(base, table)  # validates every row before any compute
    solver, options = batch_solver(method, base, columns=True, **solver_options)
    n_chunks = -(-n_rows // chunk)
    digest = table_digest(table)
    options_record = _options_record(options)
    inputs = {k: (metadata or {}).get(k) for k in ("axes", "seed", "samples", "j2")}
    identity = canonical_identity(sweep_identity(base, method, options_record, digest, chunk,
                                                 inputs))
    tag = identity_digest(identity)
    # Several processes: the first prepares the directory and writes the metadata, the others
    # wait for it and then join it as a resume of the same sweep (identity checked).
    first = jax.process_index() == 0
    if not first:
        barrier("sff_jax sweep: directory ready")
    created = prepare_directory(out_dir, identity, resume=resume or not first,
                                canonical=canonical_identity)
    meta_path = os.path.join(out_dir, METADATA)
    fresh = not os.path.exists(metadata_path(out_dir))
    try:
        lock = DirectoryLock(out_dir, jax.process_index()).acquire()
    except SweepError:
        if created:
            _undo_start(out_dir, created)
        raise
    written = 0
    try:
        run = {"command_line": (metadata or {}).get("command_line"),
               "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **environment(),
               "process_count": jax.process_count()}
        if not fresh:  # a resume: the first run's record stays, this run's is added to it
            record = read_metadata(out_dir)
            record["resumes"] = [*record.get("resumes", []), run]
        else:
            record = {
                **(metadata or {}), "started": run["started"], "method": method,
                "options": options_record,
                "base_scenario": base.summary(), "rows": n_rows, "chunk": chunk,
                "chunks": n_chunks, "table_digest": digest, "columns": list(table),
                "identity": identity, **environment(), "process_index": jax.process_index(),
                "process_count": jax.process_count(),
            }
        if jax.process_index() == 0:
            with open(partial_path(meta_path), "w", encoding="utf-8") as f:
                json.dump(record, f, indent=2)
            os.replace(partial_path(meta_path), meta_path)
            with contextlib.suppress(FileNotFoundError):  # an older sff_jax's name, resumed
                os.remove(os.path.join(out_dir, LEGACY_METADATA))
            barrier("sff_jax sweep: directory ready")
        present = chunk_files(out_dir)
        foreign = sorted(i for i in present if i >= n_chunks)
        if foreign:
            raise SweepError(f"--resume: {present[foreign[0]]} is not a chunk of this sweep "
                             f"(it has {n_chunks} chunks); remove it")
        mine = [i for i in range(n_chunks) if i % jax.process_count() == jax.process_index()]
        todo = []
        for i in mine:
            path = chunk_path(out_dir, i)
            for partial in (partial_path(path), path + ".tmp"):  # (and an older sff_jax's)
                with contextlib.suppress(FileNotFoundError):
                    os.remove(partial)  # a write cut short by a kill
            if i not in present:
                todo.append(i)
                continue
            rows = _chunk_rows(i, chunk, n_rows)
            problem = check_chunk(path, {k: v[rows] for k, v in table.items()},
                                  RESULT_COLUMNS, tag)
            if problem is not None:
                warn(f"{path} is damaged ({problem}): recomputing it")
                os.remove(path)
                todo.append(i)
        sizes = {i: _chunk_rows(i, chunk, n_rows).stop - i * chunk for i in mine}
        done = sum(n for i, n in sizes.items() if i not in todo)
        bar = progress_bar(sum(sizes.values()), initial=done, enabled=progress,
                           desc=f"process {jax.process_index()}/{jax.process_count()}"
                           if jax.process_count() > 1 else None)
        # One chunk in flight while the previous one is written: the solve is dispatched
        # (asynchronously) before the host converts and writes the last results, so host
        # work overlaps the device's; at most two chunks are held at a time.
        pending = None

        def write(j, rows_j, results):
            nonlocal written, done
            n = rows_j.stop - rows_j.start  # the padded rows are dropped
            columns = ({k: v[rows_j] for k, v in table.items()}
                       | {k: v[:n] for k, v in solution_columns(results).items()})
            write_parquet(chunk_path(out_dir, j), columns, tag)
            written += 1
            done += n
            bar.update(n)

        host = _host_params(template)
        for i in [*todo, None]:
            launched = None
            if i is not None:
                rows = _chunk_rows(i, chunk, n_rows)
                try:
                    launched = (i, rows, solver(_device_layout(
                        table_params(template, table, rows, chunk, host=host))))
                except BaseException:
                    if pending is not None:  # keep the chunk already solved
                        write(*pending)
                    raise
            if pending is not None:
                write(*pending)
            pending = launched
        bar.close()
    except BaseException:
        if fresh and written == 0 and not chunk_files(out_dir):
            lock.release()
            _undo_start(out_dir, created)
        raise
    finally:
        lock.release()
    return record


SWEEP_FORMS = ("pandas", "xarray")


def read_sweep(out_dir: str, form: str = "pandas"):
    """All chunk files of a sweep as one pandas DataFrame sorted by scenario index, or with
    `form="xarray"` a grid sweep as an `xarray.Dataset` (`grid_dataset`). A chunk that cannot
    be read is a `SweepError` naming the file, and so are missing chunks (of the count its
    `_metadata.json` records): no partial table is returned as if it were the sweep."""
    if form not in SWEEP_FORMS:
        raise ValueError(f"form={form!r}: choose one of {', '.join(SWEEP_FORMS)}")
    df = _read_rows(out_dir)
    return grid_dataset(df) if form == "xarray" else df


def grid_dataset(df):
    """A grid sweep's rows (`read_sweep`) as an `xarray.Dataset`: every axis with more than one
    value (and `model.j2` with `--j2 both`) is a dimension, in table order; an axis held at one
    value is a scalar coordinate; every other column is a data variable over the dimensions,
    with its unit as the `units` attribute. A table that is not a full grid (a Monte-Carlo
    sweep, or missing chunks) is a `SweepError`."""
    try:
        import xarray  # noqa: F401  (pandas' to_xarray needs it)
    except ImportError:
        raise ImportError("read_sweep(form='xarray') needs xarray: pip install xarray") \
            from None
    axes = [c for c in df.columns if c in AXES or c == J2_COLUMN]
    dims = [c for c in axes if df[c].nunique() > 1]
    held = [c for c in axes if c not in dims]
    sizes = [df[c].nunique() for c in dims]
    if math.prod(sizes) != len(df) or df.duplicated(dims).any():
        raise SweepError(f"the sweep's {len(df)} rows are not a full grid over "
                         f"{', '.join(dims) or 'no axis'} ({' x '.join(map(str, sizes))} "
                         "points): a Monte-Carlo sweep, or one with chunks missing, reads as "
                         "a table (form='pandas')")
    ds = df.drop(columns=held).set_index(dims).sort_index().to_xarray()
    ds = ds.assign_coords({c: df[c].iloc[0] for c in held})
    for name in [*ds.data_vars, *ds.coords]:
        if (unit := column_unit(str(name))) is not None:
            ds[name].attrs["units"] = unit
    return ds


def _read_rows(out_dir: str):
    """The chunk files of `out_dir` as one DataFrame sorted by scenario index."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not os.path.isdir(out_dir):
        raise SweepError(f"{out_dir}: no such directory")
    present = chunk_files(out_dir)
    files = [path for _, path in sorted(present.items())]
    if not files:
        raise SweepError(f"{out_dir}: no sweep results (chunk-*.parquet)")
    if os.path.exists(metadata_path(out_dir)):  # how many chunks the sweep has
        missing = [i for i in range(int(read_metadata(out_dir).get("chunks", 0)))
                   if i not in present]
        if missing:
            names = ", ".join(os.path.basename(chunk_path(out_dir, i)) for i in missing[:5])
            more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
            raise SweepError(f"{out_dir}: {len(missing)} of its chunks are missing ({names}"
                             f"{more}); rerun the sweep with --resume to compute them")
    tables = []
    for path in files:
        try:
            tables.append(pq.read_table(path))
        except Exception as err:  # pyarrow raises several types for a damaged file
            raise SweepError(f"{path} is damaged ({type(err).__name__}); rerun the sweep with "
                             "--resume to recompute it") from None
    try:
        df = pa.concat_tables(tables).to_pandas()
    except pa.ArrowInvalid:
        raise SweepError(f"{out_dir}: the chunk files do not share one schema (chunks of "
                         "different sweeps?); rerun the sweep with --resume to check them") \
            from None
    return df.sort_values("scenario").reset_index(drop=True)


QUANTILES = (0.05, 0.5, 0.95)


def summary(df, tolerance_km: float | None = None) -> dict:
    """Success rate and 5/50/95 % quantiles of %ρ_e, effort, Δv and terminal error. With
    `tolerance_km`, success also needs the truth terminal position error ≤ that (for the
    closed-loop controllers, which always "converge"); `within_tolerance` counts those.

    The quantiles are over the converged rows only (a diverged row's numbers describe no
    transfer): `left_out` counts the rows they exclude, and each quantity's `count` the finite
    values they are taken over (%ρ_e is NaN for a rendezvous target)."""
    conv = df["converged"].to_numpy().astype(bool)
    ok = conv
    out = {"scenarios": int(len(df)), "converged": int(conv.sum()),
           "left_out": int((~conv).sum())}
    if tolerance_km is not None:
        ok = conv & (df["terminal_position_error"].to_numpy() <= tolerance_km)
        out["tolerance_km"] = float(tolerance_km)
        out["within_tolerance"] = int(ok.sum())
    out["success_rate"] = float(ok.mean()) if len(df) else float("nan")
    for col in ("rho_error_pct", "effort", "delta_v", "terminal_position_error"):
        values = df[col].to_numpy()[conv]
        values = values[np.isfinite(values)]
        out[col] = {f"q{int(q * 100):02d}": (float(np.quantile(values, q)) if values.size
                                             else float("nan")) for q in QUANTILES}
        out[col]["count"] = int(values.size)
    return out
