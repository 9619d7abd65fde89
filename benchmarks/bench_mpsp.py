"""The issue-4 benchmark: MPSP (Euler, RK4), G-MPSP and IPOPT at N = 2000 on the nonlinear
eccentric model, single scenario and batches of 64 and 1024 (IPOPT as a parametric re-solve,
batch 1). The same as

    sff-jax bench --methods mpsp-euler,mpsp,gmpsp,ipopt --batch 1,64,1024 --N 2000

with the timing rules of `sff_jax._batch.bench`. Not a test: no thresholds.

    python benchmarks/bench_mpsp.py [--batch 1,64,1024] [--N 2000] [--repeats 3] [--json]
"""

import argparse
import json
import sys

from sff_jax._batch.bench import format_bench, run_bench


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="mpsp-euler,mpsp,gmpsp,ipopt")
    parser.add_argument("--batch", default="1,64,1024")
    parser.add_argument("--N", default="2000")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    report = run_bench(args.methods.split(","), [int(b) for b in args.batch.split(",")],
                       [int(n) for n in args.N.split(",")], repeats=args.repeats,
                       progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(json.dumps(report, indent=2) if args.json else format_bench(report))


if __name__ == "__main__":
    main()
