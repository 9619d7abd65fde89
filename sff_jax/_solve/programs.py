"""The compiled programs of an eager solve: the solver's, and for MPSP and G-MPSP the LQR
guess's and the truth re-simulation's, which the methods of a process share.

`sff_jax.solve` called outside `jit`/`vmap`/`grad`, and the CLI's timed solves, run through
here. Each program is a `StoredJit` (`sff_jax._runtime.program_store`): compiled once per
process and kept whole in the compilation cache, so a second process loads it without tracing.
For MPSP and G-MPSP the LQR guess (`lqr_controls`) and the re-simulation on the truth plant (a
function of the controls, the target and the status alone, `resimulated_fields`) are programs
of their own: one compile of each serves every method of the process, and they compile side by
side with the solver's program (`PreparedSolve`).
"""

import jax
import jax.numpy as jnp

from sff_jax._dynamics.model import default_plant
from sff_jax._runtime.program_store import Pending, Program, StoredJit, compile_all
from sff_jax._scoring.solution import Solution, resimulated_fields, with_truth_fields

EAGER_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
"""XLA options of an eager solve's programs: XLA:CPU's older loop emitters for fused kernels,
which cut a first eager solve by 9–35 % and run later ones as fast (docs/performance.md, a
first solve's compile). The batched and traced solves keep XLA's defaults: their kernels run
faster with the newer emitters."""

_SOLVERS: dict[str, StoredJit] = {}


DEFAULT_EMITTER_SOLVERS = ("mpsp-euler",)
"""Solvers whose eager programs keep XLA's default options: MPSP-Euler's runs much slower with
the older emitters (docs/performance.md, a first solve's compile)."""


def solver_program(body, solver) -> StoredJit:
    """The stored program of `solver`'s eager solves, `body(params, solver, model, guess,
    adjoint, verify)` (`sff_jax._solve.solvers`; named `solve_<label>` in XLA's logs)."""
    label = getattr(solver, "label", solver.method)
    if label not in _SOLVERS:
        options = None if label in DEFAULT_EMITTER_SOLVERS else EAGER_COMPILER_OPTIONS
        _SOLVERS[label] = StoredJit(body, f"solve_{label.replace('-', '_')}", options)
    return _SOLVERS[label]


VERIFY = StoredJit(resimulated_fields, "verify", EAGER_COMPILER_OPTIONS)
"""The truth re-simulation of MPSP/G-MPSP solves: (controls, target, status, params, plant)."""


def lqr_controls(params, model, scheme: str):
    """The LQR guess (N, 3) of an MPSP/G-MPSP solve (`lqr_guess` through `model` discretised
    by `scheme`), as an eager solve's program of its own (`GUESS`)."""
    from sff_jax._dynamics.discrete import DiscreteMap
    from sff_jax._static_programming.mpsp import lqr_guess

    return lqr_guess(DiscreteMap(model, scheme), params)


GUESS = StoredJit(lqr_controls, "lqr_guess", EAGER_COMPILER_OPTIONS)
"""The LQR guess of MPSP/G-MPSP solves: (params, model, scheme); MPSP-RK4 and G-MPSP share it."""


def guesses_apart(params, solver, guess) -> bool:
    """Whether a solve by `solver` from `guess` computes its LQR guess as a program of its own
    (`GUESS`): MPSP and G-MPSP from "lqr" on the energy cost (the fuel cost's homotopy starts
    from its own energy solve)."""
    return (solver.iterative and isinstance(guess, str) and guess == "lqr"
            and not solver.with_objective(params).objective.fuel)


class PreparedSolve:
    """An eager solve's programs, traced and lowered (or found) but perhaps not compiled:
    `compile()` compiles what is missing, all at once; `run()` solves.

    An MPSP or G-MPSP solve is up to three programs, each a few seconds of XLA's time cold:
    the LQR guess, the iteration (started from the guess as from a given control history) and
    the truth re-simulation. Each starts compiling as soon as it is traced, so they compile
    side by side on the machine's cores while the next is traced, and the guess and the
    re-simulation are shared by the methods of a process (`compare`)."""

    def __init__(self, body, params, solver, model, guess, adjoint, verify: bool):
        self.params = params
        apart = verify and solver.iterative  # the re-simulation a program apart (`VERIFY`)
        self.guess_args = (params, model, solver.guess_scheme) \
            if guesses_apart(params, solver, guess) else None
        if self.guess_args is not None:
            guess = jax.ShapeDtypeStruct((params.n_steps, 3), jnp.float64)
        self.args = (params, solver, model, guess, adjoint, verify and not apart)
        self.program = solver_program(body, solver)
        self.plant = default_plant(model) if apart else None
        self.parts: list[Program | Pending] = self._prepare()

    def _prepare(self) -> list[Program | Pending]:
        """Each program found or traced, its compile started at once (`Pending.start`)."""
        parts = []
        if self.guess_args is not None:
            parts.append(_started(GUESS.prepare(*self.guess_args)))
        parts.append(_started(self.program.prepare(*self.args)))
        if self.plant is not None:
            parts.append(_started(VERIFY.prepare(*self._verify_args())))
        return parts

    def compile(self) -> "PreparedSolve":
        self.parts = compile_all(self.parts)
        return self

    def run(self) -> Solution:
        self.compile()
        try:
            return self._run()
        except jax.errors.JaxRuntimeError as error:
            if " not found" not in str(error):
                raise
            # a stored program that does not run (`program_store.Pending.compile`): drop the
            # stored programs and compile afresh, once
            if self.guess_args is not None:
                GUESS.forget(*self.guess_args)
            self.program.forget(*self.args)
            if self.plant is not None:
                VERIFY.forget(*self._verify_args())
            self.parts = self._prepare()
            self.compile()
            return self._run()

    def _verify_args(self, solution=None):
        if solution is None:
            f64 = jnp.float64
            n = self.params.n_steps
            return (jax.ShapeDtypeStruct((n, 3), f64), jax.ShapeDtypeStruct((6,), f64),
                    jax.ShapeDtypeStruct((), jnp.int32), self.params, self.plant)
        return (solution.controls, solution.target, solution.status, self.params, self.plant)

    def _run(self) -> Solution:
        parts = iter(self.parts)
        args = self.args
        if self.guess_args is not None:
            controls0 = next(parts).run(self.guess_args)
            args = (*args[:3], controls0, *args[4:])
        solution = next(parts).run(args)
        if self.plant is not None:
            fields = next(parts).run(self._verify_args(solution))
            solution = with_truth_fields(solution, fields)
        return solution


def _started(part: Program | Pending) -> Program | Pending:
    return part.start() if isinstance(part, Pending) else part


def eager_solve(body, params, solver, model, guess, adjoint, verify: bool) -> Solution:
    """`body(params, solver, …)` of concrete `params` through the stored programs (module
    docstring)."""
    return PreparedSolve(body, params, solver, model, guess, adjoint, verify).run()


def precompile(prepared: list[PreparedSolve]) -> None:
    """Compile the programs of several prepared solves side by side (`compile_all`)."""
    parts = [part for p in prepared for part in p.parts]
    done = iter(compile_all(parts))
    for p in prepared:
        p.parts = [next(done) for _ in p.parts]
