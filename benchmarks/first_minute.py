"""A user's first minute: how long the first solve, the README's main job and every `--help`
take in a fresh process, and where a cold first solve's compile goes (docs/performance.md,
"A first solve's compile").

    python benchmarks/first_minute.py times [--repeats 3] [--tree DIR ...]
    python benchmarks/first_minute.py account [--method mpsp|gmpsp] [--scenario NAME]

`times` runs each case in fresh processes, medians of `--repeats`:
- the first `sff_jax.solve(thesis-mpsp-ecc, MPSP())` in Python, compilation cache off
  (`SFF_JAX_CACHE_DIR=off`): the whole process and the solve call alone;
- the README's main job (`sff-jax compare --scenario thesis-mpsp-ecc --methods mpsp,gmpsp`),
  cache off;
- the same first solve in a second process that finds the first one's cache (warm);
- `sff-jax SUBCOMMAND --help` for every subcommand.
With several `--tree` checkouts (each run with `PYTHONPATH=DIR` so its `sff_jax` is imported),
the cases alternate between trees, so old and new are measured in one session, side by side.

`account` compiles a cold first solve in this process and lists every program JAX traced,
lowered and compiled for it, with the time of each phase (JAX's compile events).
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

FIRST_SOLVE = """
import time
t0 = time.perf_counter()
import sff_jax as sj
scenario = sj.get_scenario("thesis-mpsp-ecc")
t1 = time.perf_counter()
solution = sj.solve(scenario, sj.MPSP())
t2 = time.perf_counter()
assert int(solution.status) == 0, int(solution.status)
print(f"{t2 - t1:.3f} {t2 - t0:.3f} {sj.__file__}")
"""

MAIN_JOB = ["compare", "--scenario", "thesis-mpsp-ecc", "--methods", "mpsp,gmpsp"]
SUBCOMMANDS = ["", "scenarios", "simulate", "solve", "compare", "sweep", "guide", "bench", "grad"]


def environment_line() -> str:
    import jax

    from sff_jax._runtime.environment import cpu_model
    return (f"{cpu_model()}, {os.cpu_count()} cores, jax {jax.__version__}, float64, "
            f"{time.strftime('%Y-%m-%d %H:%M %Z')}")


def run(cmd, tree, extra_env=None) -> tuple[float, str]:
    """(wall s, stdout) of `cmd` in a fresh process importing `sff_jax` from `tree`."""
    env = dict(os.environ, **(extra_env or {}))
    if tree:
        env["PYTHONPATH"] = os.path.abspath(tree)
    t0 = time.perf_counter()
    # from a neutral directory: `python -c` and `-m` put the working directory first on
    # sys.path, which would import the checkout we were started in instead of `tree`
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False,
                          cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {done.returncode}:\n{done.stderr[-2000:]}")
    return wall, done.stdout


def times(trees, repeats: int) -> None:
    print(environment_line())
    py = sys.executable
    cli = [py, "-m", "sff_jax"]
    cases = {}  # (tree, case) -> list of seconds

    def add(tree, case, seconds):
        cases.setdefault((tree, case), []).append(seconds)

    for _ in range(repeats):
        for tree in trees:
            wall, out = run([py, "-c", FIRST_SOLVE], tree, {"SFF_JAX_CACHE_DIR": "off"})
            solve_s, process_s, where = out.split()
            solve_s, process_s = float(solve_s), float(process_s)
            assert where.startswith(os.path.abspath(tree or "/")) or not tree, where
            add(tree, "first solve, cold: solve call", solve_s)
            add(tree, "first solve, cold: whole process", wall)
            wall, _ = run(cli + MAIN_JOB, tree, {"SFF_JAX_CACHE_DIR": "off"})
            add(tree, "main job, cold", wall)
            with tempfile.TemporaryDirectory() as cache:
                env = {"SFF_JAX_CACHE_DIR": cache, "JAX_COMPILATION_CACHE_DIR": ""}
                run([py, "-c", FIRST_SOLVE], tree, env)  # fills the cache (if the tree has one)
                wall, _ = run([py, "-c", FIRST_SOLVE], tree, env)
                add(tree, "first solve, second process (warm cache)", wall)
                run(cli + MAIN_JOB, tree, env)
                wall, _ = run(cli + MAIN_JOB, tree, env)
                add(tree, "main job, second process (warm cache)", wall)
            for sub in SUBCOMMANDS:
                wall, _ = run(cli + ([sub] if sub else []) + ["--help"], tree)
                add(tree, f"sff-jax {sub + ' ' if sub else ''}--help", wall)
    names = list(dict.fromkeys(case for _, case in cases))
    width = max(map(len, names))
    print(f"medians of {repeats} fresh processes [s]")
    print(f"{'case':<{width}}  " + "  ".join(f"{t or 'installed':>12}"[-12:] for t in trees))
    for name in names:
        print(f"{name:<{width}}  " + "  ".join(
            f"{statistics.median(cases[(t, name)]):12.2f}" for t in trees))


def account(method: str, scenario_name: str) -> None:
    import jax
    from jax._src import monitoring

    import sff_jax as sj
    print(environment_line())
    jax.config.update("jax_enable_compilation_cache", False)
    phases = {"/jax/core/compile/jaxpr_trace_duration": "trace",
              "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
              "/jax/core/compile/backend_compile_duration": "compile"}
    rows: dict[str, dict[str, float]] = {}

    def listen(event, duration, **kwargs):
        if event in phases:
            row = rows.setdefault(kwargs.get("fun_name", "?"), {})
            row[phases[event]] = row.get(phases[event], 0.0) + duration
            row["count_" + phases[event]] = row.get("count_" + phases[event], 0) + 1

    monitoring.register_event_duration_secs_listener(listen)
    t0 = time.perf_counter()
    if method == "main-job":
        from sff_jax._cli.main import main as cli_main
        cli_main(MAIN_JOB)
        what = "the main job (compare), after the import"
    else:
        solver = {"mpsp": sj.MPSP(), "gmpsp": sj.GMPSP()}[method]
        solution = jax.block_until_ready(sj.solve(sj.get_scenario(scenario_name), solver))
        what = f"{method} on {scenario_name}, first solve (status {int(solution.status)})"
    print(f"{what}: {time.perf_counter() - t0:.2f} s")
    print(f"{'program':<44} {'trace':>7} {'lower':>7} {'compile':>8}  compiles")
    ordered = sorted(rows.items(), key=lambda kv: -sum(kv[1].get(p, 0) for p in phases.values()))
    sums = dict.fromkeys(phases.values(), 0.0)
    for name, row in ordered:
        for p in sums:
            sums[p] += row.get(p, 0.0)
        if sum(row.get(p, 0.0) for p in sums) < 0.05:
            continue
        print(f"{name[:44]:<44} {row.get('trace', 0):7.2f} {row.get('lower', 0):7.2f} "
              f"{row.get('compile', 0):8.2f}  {row.get('count_compile', 0):8d}")
    print(f"{'all ' + str(len(rows)) + ' programs':<44} {sums['trace']:7.2f} "
          f"{sums['lower']:7.2f} {sums['compile']:8.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    t = sub.add_parser("times")
    t.add_argument("--repeats", type=int, default=3)
    t.add_argument("--tree", action="append", default=None,
                   help="a checkout to import sff_jax from (repeatable); default: installed")
    a = sub.add_parser("account")
    a.add_argument("--method", choices=("mpsp", "gmpsp", "main-job"), default="mpsp")
    a.add_argument("--scenario", default="thesis-mpsp-ecc")
    args = parser.parse_args()
    if args.what == "times":
        times(args.tree or [""], args.repeats)
    else:
        account(args.method, args.scenario)


if __name__ == "__main__":
    main()
