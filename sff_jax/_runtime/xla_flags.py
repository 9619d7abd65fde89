"""XLA:CPU settings this package asks for before JAX starts its backend.

**Small loops.** The MPSP rollouts, the backward recursions and the per-interval integrations
are `while` loops whose bodies are small (one discrete-map step of a 6-state model). XLA:CPU's
thunk runtime runs each fusion of such a body as a separate kernel, so a single RK4 step costs
tens of kernel launches; loops whose memory traffic is below
`xla_cpu_small_while_loop_byte_threshold` (1 kB by default) are instead compiled into one
function. Raising the threshold makes every loop of ours one compiled function: on a 2-core CPU
an N = 2000 RK4 rollout drops from 2.6 ms to 0.2 ms and an MPSP-RK4 iteration from 6.3 ms to
2.5 ms.

**Vector width.** XLA:CPU asks LLVM for 256-bit vectors by default, even on CPUs with AVX-512
(a guard against the clock drop of early AVX-512 parts). The batch-last kernels are long
elementwise loops over the scenarios of a chunk, and on a CPU with AVX-512 (the 2-core AMD EPYC
this was measured on) 512-bit vectors make them markedly faster: per MPSP iteration per
scenario, batch 64, one device, Euler 0.28 → 0.18 ms, RK4 1.13 → 0.92–1.10 ms, G-MPSP
1.75 → 1.42 ms. Where the CPU has no 512-bit vectors the preference is capped at what it has
(it is a preference, not a requirement).

Both change only how the same arithmetic is compiled (results agree to rounding: reductions
may be vectorised in another order). They only take effect if they are in `XLA_FLAGS` before
the backend starts, so they are added when `sff_jax` is imported, each unless `XLA_FLAGS`
already sets it (`xla_backend_extra_options`, `xla_cpu_prefer_vector_width`: yours wins), and
neither with `SFF_JAX_KEEP_XLA_FLAGS=1`. Imported after JAX has already run something, this
does nothing (and the solvers are slower, not wrong).
"""

import os

SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold=1000000000"
VECTOR_WIDTH_FLAG = "--xla_cpu_prefer_vector_width=512"


def configure_xla_flags(environ=os.environ) -> bool:
    """Add the small-loop option and the vector-width preference to `environ["XLA_FLAGS"]`
    where the user has not set them; True if anything was added."""
    flags = environ.get("XLA_FLAGS", "")
    if environ.get("SFF_JAX_KEEP_XLA_FLAGS") == "1":
        return False
    added = []
    if "xla_backend_extra_options" not in flags:
        added.append(f"--xla_backend_extra_options={SMALL_LOOP_OPTION}")
    if "xla_cpu_prefer_vector_width" not in flags:
        added.append(VECTOR_WIDTH_FLAG)
    if added:
        environ["XLA_FLAGS"] = " ".join([flags, *added]).strip()
    return bool(added)
