"""What XLA reports for a compiled solve or sweep chunk: the measurement that the memory bounds
of `sff_jax._runtime.resources` (`BYTES_PER_STEP`) are checked against.

It compiles the very programs a solve and a sweep run (the batched one from
`sff_jax._batch.sweep`), so it stands above both; `resources` itself, which every command
consults before anything compiles, imports nothing of the solvers.
"""

import jax

from sff_jax._batch.sweep import batch_solver, stack_params
from sff_jax._solve.solvers import solve
from sff_jax._solve.timed import default_model, method_solver


def compiled_bytes(method: str, scenario, batch: int | None = None, **options) -> int:
    """What XLA reports for the compiled program of `method` on `scenario` (one solve, or a
    vmapped batch of `batch` copies): argument + output + temporary bytes. It compiles the
    program; this is the measurement the `BYTES_PER_STEP` bounds are checked against
    (`tests/test_bad_inputs.py`, `benchmarks/check_memory_estimates.py`)."""
    if batch is None:
        solver, model, guess = method_solver(method, **options)
        model = model or default_model(method, scenario)
        compiled = jax.jit(lambda p: solve(p, solver, model=model, guess=guess)).lower(
            scenario.params()).compile()
    else:
        solver, _ = batch_solver(method, scenario, **options)
        compiled = solver.lower(stack_params([scenario] * batch)).compile()
    m = compiled.memory_analysis()
    return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes)
