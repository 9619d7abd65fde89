"""A sweep's output directory: what it holds, who writes it, and whether a resume may add to it.

A sweep directory is trusted only as far as it can be checked:

- **Readable as a dataset.** Only the chunk files are Parquet and only their names start
  with a letter: the metadata (`_metadata.json`), the `--csv` and `--plot` outputs (`_…`), the
  locks and a chunk being written (`.…`) are named so that `pd.read_parquet(DIR)`,
  `pyarrow.dataset.dataset(DIR)` and `pl.read_parquet(f"{DIR}/*.parquet")` read the rows alone
  (they skip names starting with `_` or `.`). A directory written by an older sff_jax
  (`metadata.json`, `results.csv`) is still resumed; its metadata moves to the new name.
- **Identity.** `_metadata.json` records everything that changes a row (`sweep_identity`): the
  base scenario (every field), the method and every solver option, the input table's digest
  (axes, seed, samples, J2 choice), the chunk size and the sff_jax and JAX versions. A resume
  whose identity differs in any of these is refused, naming the first difference.
- **No stale rows.** A new sweep (no resume) into a directory that holds chunk files or
  metadata is refused: it would otherwise mix its rows with an earlier sweep's.
- **One writer.** Each process of a sweep holds an advisory lock (`fcntl.flock`) on
  `.lock-<process index>` for the whole run. The kernel drops the lock when the holder dies, so
  a lock file left by a killed process is recognised as stale (and reported) rather than
  blocking the directory forever.
- **Damaged files.** A chunk that does not read back as the rows it should hold (truncated,
  random bytes, empty, other inputs) is reported by name and recomputed; damaged metadata is
  refused with a one-line message naming the file.
"""

import dataclasses
import json
import os
import socket
import sys
import time
from importlib.metadata import PackageNotFoundError, version

import numpy as np

METADATA = "_metadata.json"
LEGACY_METADATA = "metadata.json"
"""The metadata's name before sff_jax 0.2 (read and moved on resume)."""
CHUNK_PREFIX = "chunk-"
CHUNK_SUFFIX = ".parquet"


class SweepError(ValueError):
    """A bad sweep specification (axis, distribution, output directory): raised before any
    compute."""


def chunk_path(out_dir: str, index: int) -> str:
    """The file of chunk `index` (0-based) in `out_dir`."""
    return os.path.join(out_dir, f"{CHUNK_PREFIX}{index:05d}{CHUNK_SUFFIX}")


def partial_path(path: str) -> str:
    """Where the file `path` is written before it is renamed into place: a hidden name
    (`.chunk-00000.parquet.tmp`) that dataset readers skip."""
    head, tail = os.path.split(path)
    return os.path.join(head, f".{tail}.tmp")


def metadata_path(out_dir: str) -> str:
    """The metadata file of `out_dir`: `_metadata.json`, or the legacy `metadata.json` of a
    directory written by an older sff_jax when only that exists."""
    path = os.path.join(out_dir, METADATA)
    legacy = os.path.join(out_dir, LEGACY_METADATA)
    return legacy if not os.path.exists(path) and os.path.exists(legacy) else path


def chunk_files(out_dir: str) -> dict[int, str]:
    """The chunk files present in `out_dir`, by chunk index."""
    out = {}
    for name in os.listdir(out_dir):
        if name.startswith(CHUNK_PREFIX) and name.endswith(CHUNK_SUFFIX):
            stem = name[len(CHUNK_PREFIX):-len(CHUNK_SUFFIX)]
            if stem.isdigit():
                out[int(stem)] = os.path.join(out_dir, name)
    return out


def _package_version(name: str) -> str | None:
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def sweep_identity(base, method: str, options: dict, table_digest: str, chunk: int,
                   inputs: dict | None = None) -> dict:
    """Everything that changes a row of a sweep, as a JSON-ready dict.

    `base`: the base `Scenario` (every field but its name and notes); `options`: the solver
    options as recorded; `inputs`: how the table was made (axes, seed, samples, J2), where known,
    for clearer messages (the table digest covers them anyway)."""
    scenario = dataclasses.asdict(base)
    scenario.pop("name", None)
    scenario.pop("notes", None)
    return {"sff_jax": _package_version("sff_jax"), "jax": _package_version("jax"),
            "jaxlib": _package_version("jaxlib"), "method": method, "options": options,
            "base_scenario": scenario, "inputs": inputs or {}, "table_digest": table_digest,
            "chunk": chunk}


CSV_FILE = "_results.csv"
MAPS_FILE = "_sweep_maps.png"
HISTOGRAMS_FILE = "_sweep_histograms.png"
OUTPUT_FILES = (CSV_FILE, MAPS_FILE, HISTOGRAMS_FILE,
                "results.csv", "sweep_maps.png", "sweep_histograms.png")
"""What a sweep writes besides its chunks and metadata (`--csv`, `--plot`), and the names an
older sff_jax gave them."""

IDENTITY_KEY = "sff_jax.sweep_identity"
"""The Parquet schema-metadata key under which each chunk carries its sweep's identity digest."""


def identity_digest(identity: dict) -> str:
    """A digest of a sweep identity (canonical JSON, SHA-256)."""
    import hashlib

    text = json.dumps(identity, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _flatten(tree, prefix: str = "") -> dict:
    if isinstance(tree, dict):
        out = {}
        for key, value in tree.items():
            out.update(_flatten(value, f"{prefix}.{key}" if prefix else str(key)))
        return out or {prefix: {}}
    return {prefix: tree}


_SECTION_KEYS = {"initial": "deputy.initial", "final": "deputy.final", "q_weight": "weights.q",
                 "r_weight": "weights.r", "mu_km3_s2": "model.mu_km3_s2", "j2": "model.j2",
                 "tf_s": "transfer.tf_s", "dt_s": "transfer.dt_s",
                 "allow_subsurface_perigee": "chief.allow_subsurface_perigee"}


def _scenario_key(path: str) -> str:
    """A flattened `Scenario` field path as its scenario-file key (final.rho_km ->
    deputy.final.rho_km)."""
    head, _, rest = path.partition(".")
    head = _SECTION_KEYS.get(head, head)
    return f"{head}.{rest}" if rest else head


def identity_difference(old: dict, new: dict) -> str | None:
    """The first difference between two sweep identities, in words; None if they agree."""
    flat_old, flat_new = _flatten(old), _flatten(new)
    for key in list(flat_new) + [k for k in flat_old if k not in flat_new]:
        a, b = flat_old.get(key, "(absent)"), flat_new.get(key, "(absent)")
        if a != b:
            label = key
            if key.startswith("base_scenario."):
                label = "base scenario " + _scenario_key(key.removeprefix("base_scenario."))
            return f"{label}: {a!r} there, {b!r} here"
    return None


def read_metadata(out_dir: str) -> dict:
    """The metadata of `out_dir` (`metadata_path`); a damaged file is a `SweepError` naming
    it."""
    path = metadata_path(out_dir)
    try:
        with open(path, encoding="utf-8") as f:
            record = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SweepError(f"{path} is damaged ({type(err).__name__}: {err}): cannot tell which "
                         "sweep the directory holds; remove it or choose another --out") from None
    if not isinstance(record, dict):
        raise SweepError(f"{path} is damaged (not a JSON object): remove it or choose another "
                         "--out")
    return record


def missing_directories(path: str) -> list[str]:
    """`path` and those of its parents that do not exist, innermost first: what
    `os.makedirs(path)` creates, and what a failed start removes again."""
    missing, path = [], os.path.abspath(path)
    while not os.path.exists(path):
        missing.append(path)
        parent = os.path.dirname(path)
        if parent == path:
            break
        path = parent
    return missing


def remove_directories(created: list[str]) -> None:
    """Remove the directories of `missing_directories`, innermost first, each only if it is
    empty (what is left in one keeps it and its parents)."""
    for path in created:
        try:
            os.rmdir(path)
        except OSError:
            return


def prepare_directory(out_dir: str, identity: dict, *, resume: bool,
                      canonical=None) -> list[str]:
    """Check that `out_dir` may receive this sweep and create it if needed.

    **Returns:** the directories created here, `out_dir` and any missing parents, innermost
    first (empty, so false, when it existed), so that a sweep that fails before writing any
    chunk can remove them (`remove_directories`). Raises `SweepError` for an unusable path, a
    new sweep into a directory that holds one, a resume into a directory that does not exist,
    or a resume into a directory of another sweep. `canonical(identity)`, where given, puts
    the recorded identity in the form `identity` is in before they are compared (the sweeps
    resolve how the axes were spelled)."""
    if not str(out_dir).strip():
        raise SweepError("--out is empty (an unset shell variable?): give a directory")
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise SweepError(f"--out {out_dir}: exists and is not a directory")
    if resume and not os.path.isdir(out_dir):
        raise SweepError(f"--resume: {out_dir} does not exist, so there is nothing to resume "
                         "(check the path, or start the sweep without --resume)")
    created = missing_directories(out_dir)
    if created:
        try:
            os.makedirs(out_dir)
        except OSError as err:
            remove_directories(created)
            raise SweepError(f"--out {out_dir}: cannot create the directory "
                             f"({err.strerror})") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise SweepError(f"--out {out_dir}: the directory is not writable")
    has_meta = os.path.exists(metadata_path(out_dir))
    chunks = chunk_files(out_dir)
    if not resume:
        if has_meta:
            raise SweepError(f"--out {out_dir} already holds a sweep: pass --resume to continue "
                             "the same sweep, or choose another directory")
        if chunks:
            raise SweepError(f"--out {out_dir} holds {len(chunks)} chunk file(s) of an earlier "
                             f"sweep and no {METADATA}: remove them or choose another directory")
        leftovers = sorted(n for n in os.listdir(out_dir) if n in OUTPUT_FILES)
        if leftovers:
            raise SweepError(f"--out {out_dir} holds {leftovers[0]} of an earlier sweep: remove "
                             "it or choose another directory")
        return created
    if not has_meta:
        if chunks:
            raise SweepError(f"--resume: {out_dir} holds chunk files but no {METADATA}: cannot "
                             "tell which sweep they belong to; remove them or choose another "
                             "--out")
        return created  # nothing to resume: a fresh start
    old = read_metadata(out_dir)
    if "identity" not in old:
        raise SweepError(f"--resume: {metadata_path(out_dir)} records no sweep "
                         "identity (written by an older sff_jax): start a new sweep")
    recorded = old["identity"] if canonical is None else canonical(old["identity"])
    diff = identity_difference(recorded, identity)
    if diff is not None:
        raise SweepError(f"--resume: {out_dir} holds a different sweep ({diff})")
    return created


def check_chunk(path: str, expected: dict[str, np.ndarray], result_columns,
                identity: str) -> str | None:
    """Why the chunk file at `path` does not hold the rows `expected` (its input columns) of the
    sweep with identity digest `identity`, or None when it does. `result_columns`: the result
    columns it must also have."""
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as err:  # pyarrow raises several types for a damaged file
        return f"unreadable: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
    tag = (table.schema.metadata or {}).get(IDENTITY_KEY.encode(), b"").decode(errors="replace")
    if tag != identity:
        return "written by another sweep (its identity tag differs)"
    n = next(iter(expected.values())).size
    if table.num_rows != n:
        return f"{table.num_rows} rows, expected {n}"
    missing = [c for c in (*expected, *result_columns) if c not in table.column_names]
    if missing:
        return f"missing column {missing[0]!r}"
    for column, values in expected.items():
        if not np.array_equal(table.column(column).to_numpy(zero_copy_only=False), values):
            return f"column {column!r} holds other inputs than this sweep's"
    return None


def warn(message: str) -> None:
    """A one-line warning on stderr."""
    print(f"sff-jax: warning: {message}", file=sys.stderr, flush=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class DirectoryLock:
    """An exclusive advisory lock on `out_dir/.lock-<index>` for the life of a sweep.

    `acquire()` raises `SweepError` when another live process holds it (naming its pid, host and
    start time) and warns when it finds a lock file left by a process that has died. `release()`
    removes the file. Use as a context manager."""

    def __init__(self, out_dir: str, index: int = 0):
        self.path = os.path.join(out_dir, f".lock-{index}")
        self.fd = None

    def acquire(self) -> "DirectoryLock":
        import fcntl

        for _ in range(10):  # retried when the file was replaced between open and lock
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as err:
                raise SweepError(f"--out {os.path.dirname(self.path)}: cannot write the lock "
                                 f"file ({err.strerror})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = self._holder(fd)
                os.close(fd)
                raise SweepError(f"--out {os.path.dirname(self.path)} is being written by "
                                 f"another sweep ({holder}); wait for it, or choose another "
                                 "directory") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the previous holder removed the file as we opened it: try again
                os.close(fd)
                continue
            previous = self._record(fd)
            if previous:
                pid = previous.get("pid")
                host = previous.get("host")
                state = ("no longer running" if host == socket.gethostname() and
                         isinstance(pid, int) and not _alive(pid) else "its lock is released")
                warn(f"{self.path}: stale lock of process {pid} on {host} ({state}, killed?); "
                     "taking it over")
            os.ftruncate(fd, 0)
            os.write(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                     "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}).encode())
            os.fsync(fd)
            self.fd = fd
            return self
        raise SweepError(f"{self.path}: could not take the lock (the file keeps changing)")

    @staticmethod
    def _record(fd) -> dict:
        try:
            os.lseek(fd, 0, os.SEEK_SET)
            data = os.read(fd, 4096)
            record = json.loads(data.decode()) if data else {}
            return record if isinstance(record, dict) else {"pid": "?"}
        except (OSError, ValueError):
            return {"pid": "?", "host": "?"}

    def _holder(self, fd) -> str:
        r = self._record(fd)
        return (f"process {r.get('pid', '?')} on {r.get('host', '?')}, started "
                f"{r.get('started', '?')}; lock file {self.path}")

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
        os.close(self.fd)  # closing drops the flock
        self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False
