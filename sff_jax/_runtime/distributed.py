"""Starting JAX's multi-controller runtime for a sweep over several processes or hosts.

`jax.distributed.initialize()` reads the coordinator's address from `JAX_COORDINATOR_ADDRESS`
and detects SLURM, Open MPI and other cluster managers on its own; it does not read the process
count and index from the environment. `initialize_from_environment` adds them, so one line
starts a sweep on any cluster (or as several processes of one machine):

    JAX_COORDINATOR_ADDRESS=host0:PORT JAX_NUM_PROCESSES=P JAX_PROCESS_ID=i \\
        sff-jax sweep ... --distributed

It must run before anything initialises JAX's backend (the CLI calls it first).
"""

import os

NUM_PROCESSES = "JAX_NUM_PROCESSES"
PROCESS_ID = "JAX_PROCESS_ID"


def _count(environ, name: str) -> int | None:
    value = environ.get(name)
    if value is None or not value.strip():
        return None
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"{name}={value!r}: must be an integer") from None


def initialize_from_environment(environ=os.environ) -> None:
    """`jax.distributed.initialize` with the process count and index from `JAX_NUM_PROCESSES`
    and `JAX_PROCESS_ID` where they are set (JAX's cluster detection fills in what is not)."""
    import jax

    kwargs = {}
    if (n := _count(environ, NUM_PROCESSES)) is not None:
        kwargs["num_processes"] = n
    if (i := _count(environ, PROCESS_ID)) is not None:
        kwargs["process_id"] = i
    jax.distributed.initialize(**kwargs)


def barrier(name: str) -> None:
    """Wait until every process of a multi-process run reaches `barrier(name)` (no-op in one
    process)."""
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)
