"""XLA:CPU settings this package asks for before JAX starts its backend.

The MPSP rollouts, the backward recursions and the per-interval integrations are `while` loops
whose bodies are small (one discrete-map step of a 6-state model). XLA:CPU's thunk runtime runs
each fusion of such a body as a separate kernel, so a single RK4 step costs tens of kernel
launches; loops whose memory traffic is below `xla_cpu_small_while_loop_byte_threshold` (1 kB
by default) are instead compiled into one function. Raising the threshold makes every loop of
ours one compiled function: on a 2-core CPU an N = 2000 RK4 rollout drops from 2.6 ms to 0.2 ms
and an MPSP-RK4 iteration from 6.3 ms to 2.5 ms. Results are unchanged (same arithmetic).

The setting only takes effect if it is in `XLA_FLAGS` before the backend starts, so it is added
when `sff_jax` is imported, unless `XLA_FLAGS` already sets `xla_backend_extra_options` (yours
wins) or `SFF_JAX_KEEP_XLA_FLAGS=1` is set. Imported after JAX has already run something, it
does nothing (and the solvers are slower, not wrong).
"""

import os

SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold=1000000000"


def configure_xla_flags(environ=os.environ) -> bool:
    """Add the small-loop option to `environ["XLA_FLAGS"]`; True if it was added."""
    flags = environ.get("XLA_FLAGS", "")
    if environ.get("SFF_JAX_KEEP_XLA_FLAGS") == "1" or "xla_backend_extra_options" in flags:
        return False
    environ["XLA_FLAGS"] = f"{flags} --xla_backend_extra_options={SMALL_LOOP_OPTION}".strip()
    return True
