"""The compiled programs of an eager solve: the solver's, and the truth re-simulation's that
every MPSP and G-MPSP solve of a process shares.

`sff_jax.solve` called outside `jit`/`vmap`/`grad`, and the CLI's timed solves, run through
here. Each program is a `StoredJit` (`sff_jax._runtime.program_store`): compiled once per
process and kept whole in the compilation cache, so a second process loads it without tracing.
For MPSP and G-MPSP the re-simulation on the truth plant is a program of its own, a function of
the controls, the target and the status alone (`resimulated_fields`): one compile serves every
method of the process, and it compiles side by side with the solver's program (`compile_all`).
"""

import jax
import jax.numpy as jnp

from sff_jax._dynamics.model import default_plant
from sff_jax._runtime.program_store import Pending, Program, StoredJit, compile_all
from sff_jax._scoring.solution import Solution, resimulated_fields, with_truth_fields

_SOLVERS: dict[str, StoredJit] = {}


def solver_program(body, method: str) -> StoredJit:
    """The stored program of `method`'s solves, `body(params, solver, model, guess, adjoint,
    verify)` (`sff_jax._solve.solvers`; named `solve_<method>` in XLA's logs)."""
    if method not in _SOLVERS:
        _SOLVERS[method] = StoredJit(body, f"solve_{method.replace('-', '_')}")
    return _SOLVERS[method]


VERIFY = StoredJit(resimulated_fields, "verify")
"""The truth re-simulation of MPSP/G-MPSP solves: (controls, target, status, params, plant)."""


def verifies_apart(solver) -> bool:
    """Whether a solve by `solver` runs the truth re-simulation as a program of its own
    (`VERIFY`): MPSP and G-MPSP, whose solver programs are the large ones."""
    return solver.iterative


class PreparedSolve:
    """An eager solve's programs, traced and lowered (or found) but perhaps not compiled:
    `compile()` compiles what is missing, all at once; `run()` solves."""

    def __init__(self, body, params, solver, model, guess, adjoint, verify: bool):
        self.params, self.solver, self.model = params, solver, model
        apart = verify and verifies_apart(solver)
        self.args = (params, solver, model, guess, adjoint, verify and not apart)
        self.program = solver_program(body, solver.method)
        self.parts: list[Program | Pending] = [self.program.prepare(*self.args)]
        self.plant = default_plant(model) if apart else None
        if apart:
            self.parts.append(VERIFY.prepare(*self._verify_args()))

    @property
    def compiled(self) -> bool:
        """Whether every program is ready (found in this process or the store)."""
        return all(isinstance(p, Program) for p in self.parts)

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
            self.program.forget(*self.args)
            if self.plant is not None:
                VERIFY.forget(*self._verify_args())
            self.parts = [self.program.prepare(*self.args)] + (
                [VERIFY.prepare(*self._verify_args())] if self.plant is not None else [])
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
        solution = self.parts[0].run(self.args)
        if self.plant is not None:
            fields = self.parts[1].run(self._verify_args(solution))
            solution = with_truth_fields(solution, fields)
        return solution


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
