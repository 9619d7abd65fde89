"""Check the memory estimates the CLI refuses runs with against what XLA allocates.

    python benchmarks/check_memory_estimates.py [--n 100,200] [--batch 1,8,64]

For every jitted method, model and MPSP scheme, compiles the program at each N and batch
(batch 1 is the one-scenario program; larger batches the vmapped one a sweep runs) and prints
XLA's figure (arguments + outputs + temporaries) beside the estimate
`sff_jax._runtime.resources.BYTES_PER_STEP` gives, per step and scenario. Exits with status 1 if any
estimate is below XLA's figure. Not a test (it compiles ~200 programs); the suite checks the
largest coefficients.
"""

import argparse
import itertools
import sys

import jax

import sff_jax as sj
from sff_jax._batch.memory import compiled_bytes
from sff_jax._runtime.resources import BYTES_PER_STEP
from sff_jax._solve.timed import METHODS


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", default="100,200", help="comma-separated step counts")
    parser.add_argument("--batch", default="1,8,64", help="comma-separated batch sizes")
    parser.add_argument("--methods", default=",".join(m for m, s in METHODS.items()
                                                      if s.jitted))
    args = parser.parse_args()
    ns = [int(v) for v in args.n.split(",")]
    batches = [int(v) for v in args.batch.split(",")]
    print(f"device {jax.devices()[0].device_kind} ({jax.default_backend()}), jax "
          f"{jax.__version__}")
    print(f"{'method':<7} {'scheme':<6} {'model':<7} {'N':>5} {'batch':>5} "
          f"{'XLA B/step/scn':>15} {'estimate':>9} {'ratio':>6}")
    worst = 0.0
    base = sj.get_scenario("thesis-mpsp-ecc")
    for method in args.methods.split(","):
        schemes = ("rk4", "euler") if method == "mpsp" else (None,)
        for scheme, model, n, batch in itertools.product(schemes, sj.MODELS, ns, batches):
            options = {"model": model, **({"scheme": scheme} if scheme else {})}
            scenario = base.replace(tf_s=float(n), dt_s=1.0)
            xla = compiled_bytes(method, scenario, None if batch == 1 else batch, **options)
            one, per_scenario = BYTES_PER_STEP[method]
            estimate = one if batch == 1 else per_scenario
            per_step = xla / (n * batch)
            worst = max(worst, per_step / estimate)
            print(f"{method:<7} {scheme or '':<6} {model:<7} {n:>5} {batch:>5} "
                  f"{per_step:>15.0f} {estimate:>9} {estimate / per_step:>6.2f}", flush=True)
    print(f"largest XLA figure / estimate: {worst:.2f} ({'ok' if worst <= 1 else 'TOO LOW'})")
    return 0 if worst <= 1 else 1


if __name__ == "__main__":
    sys.exit(main())
