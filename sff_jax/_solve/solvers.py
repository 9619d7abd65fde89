"""Solvers as objects and the one entry point `solve(params, solver, ...)`.

A solver is an `equinox.Module` whose fields are its options (all static): `MPSP(scheme=...)`,
`GMPSP(...)`, `LQR()`, `SDRE(sdc=..., design=...)`, `FiniteSDRE(sdc=...)`, `LQRNN(...)` and the
CasADi peers `IPOPT()` and `FATROP()`. `solve` runs one on a problem and returns a `Solution` (a
pytree): it works under `jax.jit`, `jax.vmap` and `jax.grad` (all but the CasADi peers, which run
on the host). How an iterative solve is differentiated is its `adjoint=`: the implicit KKT
derivative (default) or reverse mode through K unrolled updates (`sff_jax._autodiff.implicit`).
The closed-loop methods are differentiated by reverse mode through their simulation.

The model is an object too (`Model`): one of the built-in ones by name or instance, or any
subclass a user writes, with parameters of its own as array fields; the batch-last kernels
serve the built-in models and a user model takes the generic, vmapped path.
"""

import math
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._autodiff.fuel import fuel_solution
from sff_jax._autodiff.implicit import AbstractAdjoint, ImplicitAdjoint, differentiable_run
from sff_jax._common.status import Status
from sff_jax._control.closed_loop import (
    FSDRE_TERMINAL_TOL_KM,
    solve_fsdre,
    solve_lqr,
    solve_sdre,
)
from sff_jax._control.finite_sdre import finite_sdre
from sff_jax._control.lqr import lqr_tracker
from sff_jax._control.lqr_nn.controller import LQRNNSettings, solve_lqr_nn
from sff_jax._control.sdc import sdc_form
from sff_jax._control.sdre import DESIGNS, SDRETracker, sdre_tracker
from sff_jax._dynamics.discrete import SCHEMES, DiscreteMap
from sff_jax._dynamics.model import Model, default_plant, get_model, is_builtin
from sff_jax._scenario.params import ObjectiveParams, ScenarioParams
from sff_jax._scenario.relative_orbit import initial_state
from sff_jax._scenario.scenario import Scenario
from sff_jax._scoring.solution import Solution, score
from sff_jax._static_programming.gmpsp import (
    ADJOINT,
    FORWARD,
    _stage_chiefs,
    check_integrations,
    fixed_step_rollout,
    gmpsp_run,
)
from sff_jax._static_programming.iteration import IterationOptions
from sff_jax._static_programming.mpsp import GUESSES, mpsp_run, mpsp_sensitivities

DEFAULT_ADJOINT = ImplicitAdjoint()


def _check_positive(name: str, value, allow_inf: bool = False) -> None:
    """Refuse an option that is not a real number > 0 (finite unless `allow_inf`)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{name} = {value!r}: must be a number > 0")
    if not (value > 0 and (math.isfinite(value) or (allow_inf and value == math.inf))):
        rule = "> 0 (inf drops the rule)" if allow_inf else "finite and > 0"
        raise ValueError(f"{name} = {value!r}: must be {rule}")


def _check_bool(name: str, value) -> None:
    if not isinstance(value, bool):
        raise TypeError(f"{name} = {value!r}: must be True or False")


class AbstractSolver(eqx.Module):
    """A transfer method; its fields are its options. `solve(params, solver)` runs it."""

    method: ClassVar[str]
    """The name `Solution.method` and the CLI's `--method` give it."""
    iterative: ClassVar[bool] = False
    """Whether the method iterates (MPSP, G-MPSP): only then do `solve`'s `guess` and `adjoint`
    apply, and the solver has `max_iter` and the stopping tolerances."""

    def solve(self, params: ScenarioParams, model: Model, *, guess, adjoint: AbstractAdjoint,
              verify: bool) -> Solution:
        raise NotImplementedError

    def feedback(self, params: ScenarioParams):
        """(controller, its initial state) of a feedback method, `controller(t, X, c) ->
        (U, c)` as `simulate_controller` takes it: what a guided flight flies on the
        estimated state (`sff_jax.fly`)."""
        raise ValueError(f"{self.method} is not a feedback controller: fly it with "
                         "sff_jax.fly, which re-plans it")


class AbstractIterativeSolver(AbstractSolver):
    """MPSP and G-MPSP: the iteration's stopping rules (all must hold; see
    `IterationOptions`) and whether a vmapped solve uses the batch-last kernels."""

    max_iter: int = eqx.field(static=True, default=30)
    """Update budget; a solve that meets no stopping rule within it ends `max_iterations`."""
    pos_tol_km: float = eqx.field(static=True, default=1e-9)
    """Position part of the terminal miss on the method's model, km."""
    vel_tol_km_s: float = eqx.field(static=True, default=1e-12)
    """Velocity part of the terminal miss, km/s."""
    rho_tol_pct: float = eqx.field(static=True, default=1e-6)
    """|%ρ_e| (dropped for a rendezvous target, ρ_d = 0)."""
    du_tol: float = eqx.field(static=True, default=1e-8)
    """Relative max-norm change of the controls in the last update."""
    batch_last: bool = eqx.field(static=True, default=True)
    """Under `vmap`, run the batch-last kernels (built-in models); False: plain vmap."""
    objective: str | None = eqx.field(static=True, default=None)
    """What to minimise: "energy" (½Σ r·Δt|U_k|², the thesis' cost) or "fuel" (the Δv
    Σ Δt|U_k|_n, docs/fuel.md); None: the scenario's `[objective]` (energy by default)."""
    norm: str | None = eqx.field(static=True, default=None)
    """The fuel cost's norm, "ball" (|U|₂) or "box" (|U|₁); None: the scenario's, else the
    `[limits]` norm, else "ball"."""
    stop_early: bool = eqx.field(static=True, default=True)
    """False: run all `max_iter` updates whatever the stopping rules (the solve then ends
    `max_iterations` unless it fails; how `sff-jax bench` times one update)."""
    iterative: ClassVar[bool] = True

    def __check_init__(self):
        if not (isinstance(self.max_iter, int) and not isinstance(self.max_iter, bool)
                and 0 <= self.max_iter <= 10_000):
            raise ValueError(f"max_iter = {self.max_iter!r}: need an integer in [0, 10000]")
        for name in ("pos_tol_km", "vel_tol_km_s", "rho_tol_pct", "du_tol"):
            _check_positive(name, getattr(self, name), allow_inf=True)
        _check_bool("batch_last", self.batch_last)
        _check_bool("stop_early", self.stop_early)
        if self.objective not in (None, "energy", "fuel"):
            raise ValueError(f"objective = {self.objective!r}: 'energy' or 'fuel'")
        if self.norm not in (None, "ball", "box"):
            raise ValueError(f"norm = {self.norm!r}: 'ball' or 'box'")

    def with_objective(self, params: ScenarioParams) -> ScenarioParams:
        """`params` with this solver's objective in place of the scenario's (where given)."""
        if self.objective is None and self.norm is None:
            return params
        cost = params.objective.cost if self.objective is None else self.objective
        if self.norm is not None:
            norm = self.norm
        elif self.objective is not None and params.objective.cost != "fuel":
            norm = "ball" if params.limits is None else params.limits.norm
        else:
            norm = params.objective.norm
        if cost == "fuel" and params.limits is not None and norm != params.limits.norm:
            raise ValueError(f"objective.norm = {norm!r} with limits.norm = "
                             f"{params.limits.norm!r}: the fuel cost and the thrust limit "
                             "describe the same thrusters, so they take the same norm")
        return eqx.tree_at(lambda p: p.objective, params, ObjectiveParams(cost, norm))

    @property
    def options(self) -> IterationOptions:
        if not self.stop_early:  # tolerances no miss can meet
            return IterationOptions(max_iter=self.max_iter, pos_tol_km=-1.0,
                                    vel_tol_km_s=-1.0, rho_tol_pct=-1.0, du_tol=-1.0)
        return IterationOptions(max_iter=self.max_iter, pos_tol_km=self.pos_tol_km,
                                vel_tol_km_s=self.vel_tol_km_s, rho_tol_pct=self.rho_tol_pct,
                                du_tol=self.du_tol)

    # What the adjoints need from an iterative solver (`sff_jax._autodiff.implicit`).
    def run(self, params, model, *, guess="lqr", controls0=None, unrolled=False):
        """The iteration (an `sff_jax._static_programming.mpsp.Run`)."""
        raise NotImplementedError

    def map_chiefs(self, params: ScenarioParams, model: Model):
        """The chief's quantities at every (sub-)step of the forward map (independent of U)."""
        raise NotImplementedError

    def forward_states(self, params: ScenarioParams, model: Model, U, chiefs=None):
        """Model states X_0…X_N (N+1, n) under U on the map the solve converges on."""
        raise NotImplementedError

    def jacobian(self, params: ScenarioParams, model: Model, U, chiefs):
        """J = ∂Y_N/∂U (6, N·3) on that map: 6 reverse passes unless overridden."""
        return jax.jacrev(lambda u: model.to_hill(
            self.forward_states(params, model, u, chiefs)[-1], params.dynamics))(U).reshape(
                6, -1)

    def solve(self, params, model, *, guess, adjoint, verify):
        params = self.with_objective(params)
        controls0 = None
        if not isinstance(guess, str):
            controls0 = jnp.asarray(guess, dtype=jnp.float64)
            if controls0.shape != (params.n_steps, 3):
                raise ValueError(f"guess has shape {controls0.shape}: need (N, 3) = "
                                 f"({params.n_steps}, 3)")
            guess = "lqr"
        elif guess not in GUESSES:
            raise ValueError(f"unknown guess {guess!r}: choose one of {', '.join(GUESSES)}, "
                             "or pass an (N, 3) control history")
        if params.objective.fuel:
            return fuel_solution(self, guess, adjoint, model, params, controls0, verify)
        U, states, status, iterations, history = differentiable_run(
            self, guess, adjoint, model, params, controls0)
        hill = jax.vmap(model.to_hill, in_axes=(0, None))(states, params.dynamics)
        return score(self.label, params, U, hill, status, iterations, history=history,
                     verify=verify, plant=default_plant(model))

    @property
    def label(self) -> str:
        return self.method

    guess_scheme: ClassVar[str] = "rk4"
    """The discrete map the LQR guess is flown through (`sff_jax._static_programming.mpsp.
    lqr_guess`)."""


class MPSP(AbstractIterativeSolver):
    """Model Predictive Static Programming (thesis ch. 6) on the model discretised by `scheme`:
    "rk4" (default; classical RK4, control held over the step) or "euler" (the thesis' map,
    eq. Euler_EQN3). Sensitivities by the backward recursion of eq. b_coeff, update eq.
    MPSP_CNTRL."""

    scheme: str = eqx.field(static=True, default="rk4")
    """The discrete map: "rk4" (default; classical RK4, the control held over the step: MPSP then
    reaches the target on the truth plant to round-off) or "euler" (the thesis' map, eq. Euler_EQN3,
    whose discretisation error is left as a terminal miss)."""
    method: ClassVar[str] = "mpsp"
    """The CLI's `--method` name."""

    def __check_init__(self):
        if self.scheme not in SCHEMES:
            raise ValueError(f"unknown scheme {self.scheme!r}: choose one of "
                             f"{', '.join(SCHEMES)}")

    @property
    def label(self) -> str:
        return f"mpsp-{self.scheme}"

    @property
    def guess_scheme(self) -> str:
        return self.scheme

    def run(self, params, model, *, guess="lqr", controls0=None, unrolled=False):
        return mpsp_run(params, model, scheme=self.scheme, guess=guess, controls0=controls0,
                        options=self.options, batch_last=self.batch_last, unrolled=unrolled)

    def map_chiefs(self, params, model):
        return DiscreteMap(model, self.scheme).chiefs(params.n_steps, params.dynamics,
                                                      params.dt)

    def forward_states(self, params, model, U, chiefs=None):
        dyn = params.dynamics
        x0 = model.initial_state(initial_state(params), dyn)
        return DiscreteMap(model, self.scheme).rollout(x0, U, dyn, params.dt, chiefs)

    def jacobian(self, params, model, U, chiefs):
        """The solver's own B_k (eq. b_coeff) at U, as (6, N·3)."""
        fmap = DiscreteMap(model, self.scheme)
        states = self.forward_states(params, model, U, chiefs)
        B = mpsp_sensitivities(fmap, params.dynamics, params.dt, U, states, chiefs)
        return jnp.moveaxis(B, 1, 0).reshape(6, -1)


class GMPSP(AbstractIterativeSolver):
    """Generalized MPSP (thesis ch. 7): the plant integrated over each control interval
    (`forward`, default one Dopri8 step), sensitivities from the backward adjoint
    (`backward`, default one Bosh3 step); "adaptive" for either uses diffrax's adaptive Dopri8
    with `rtol`/`atol` (the implicit adjoint needs a fixed-step `forward`)."""

    forward: str = eqx.field(static=True, default=FORWARD)
    """Integration of the plant over each control interval: one step of a fixed tableau ("dopri8",
    default; "dopri5", "tsit5", "bosh3") or "adaptive" (diffrax's adaptive Dopri8 with
    `rtol`/`atol`; `ImplicitAdjoint` needs a fixed tableau)."""
    backward: str = eqx.field(static=True, default=ADJOINT)
    """Integration of the backward adjoint (the sensitivities) over each interval: a tableau
    ("bosh3", default) or "adaptive"."""
    rtol: float = eqx.field(static=True, default=1e-12)
    """Relative tolerance of an "adaptive" integration (unused by the fixed tableaux)."""
    atol: float = eqx.field(static=True, default=1e-12)
    """Absolute tolerance of an "adaptive" integration, in state units (km, km/s)."""
    method: ClassVar[str] = "gmpsp"
    """The CLI's `--method` name."""

    def __check_init__(self):
        check_integrations(self.forward, self.backward)
        for name in ("rtol", "atol"):
            _check_positive(name, getattr(self, name))

    def run(self, params, model, *, guess="lqr", controls0=None, unrolled=False):
        return gmpsp_run(params, model, guess=guess, controls0=controls0,
                         options=self.options, forward=self.forward, backward=self.backward,
                         rtol=self.rtol, atol=self.atol, batch_last=self.batch_last,
                         unrolled=unrolled)

    def _fixed_forward(self):
        if self.forward == "adaptive":
            raise ValueError("GMPSP(forward='adaptive') has no fixed forward map to "
                             "differentiate implicitly: use a tableau, or UnrolledAdjoint")
        return self.forward

    def map_chiefs(self, params, model):
        return _stage_chiefs(model, params.dynamics, params.n_steps, params.dt,
                             self._fixed_forward(), False)

    def forward_states(self, params, model, U, chiefs=None):
        dyn = params.dynamics
        forward = self._fixed_forward()
        if chiefs is None:
            chiefs = self.map_chiefs(params, model)
        x0 = model.initial_state(initial_state(params), dyn)
        return fixed_step_rollout(model, dyn, x0, U, params.dt, forward, chiefs)


class LQR(AbstractSolver):
    """Infinite-time LQR tracking (thesis ch. 4), designed on HCW about the design chief, flown
    closed loop on the model."""

    method: ClassVar[str] = "lqr"
    """The CLI's `--method` name."""

    def solve(self, params, model, *, guess, adjoint, verify):
        return solve_lqr(params, model=model)

    def feedback(self, params):
        return lqr_tracker(params)[0], None


class SDRE(AbstractSolver):
    """Infinite-time SDRE tracking (thesis ch. 5.1), the CARE re-solved every step.

    `sdc`: the SDC factorisation, one of `SDC_FORMS` ("1", "1-j2", "2", "2-thesis"; thesis
    Method I, Method I with the J2 SDC model, Method II on a circular chief, Method II as
    printed; 1 and 2 are accepted); `design`: "nominal" (the design chief) or "plant" (the real
    plant's chief); `integral`: integral action on the position error (thesis eq. 27), with
    weight `integral_weight` (default q·√(q/r), see `sdre_tracker`); `feedforward=False`: no
    cancellation of the SDC model's known term (thesis eq. 26 as printed)."""

    sdc: str = eqx.field(static=True, default="1", converter=sdc_form)
    """The SDC factorisation, one of `SDC_FORMS` ("1", "1-j2", "2", "2-thesis"); the integers 1 and
    2 are accepted."""
    design: str = eqx.field(static=True, default="nominal")
    """Which chief the SDC model knows: "nominal" (the scenario's design chief) or "plant" (the real
    plant's chief and J2: full model knowledge, the chapter-8 comparison)."""
    integral: bool = eqx.field(static=True, default=False)
    """Integral action on the position error (thesis eq. 27): the SDC model is augmented with ∫(r −
    r_d) dt, km·s."""
    integral_weight: float | None = eqx.field(static=True, default=None)
    """Weight w of the integral states, Q_I = w·I₃ (> 0, q's units per s²); None: q·√(q/r)
    (`sdre_tracker`)."""
    feedforward: bool = eqx.field(static=True, default=True)
    """Cancel the SDC model's known term in the command (default); False flies the thesis' eq. 26 as
    printed, without it."""
    method: ClassVar[str] = "sdre"
    """The CLI's `--method` name."""

    def __check_init__(self):
        if self.design not in DESIGNS:
            raise ValueError(f"design {self.design!r}: choose one of {', '.join(DESIGNS)}")
        for name in ("integral", "feedforward"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} = {getattr(self, name)!r}: must be True or False")
        w = self.integral_weight
        if w is not None and not (isinstance(w, int | float) and math.isfinite(w) and w > 0):
            raise ValueError(f"integral_weight = {w!r}: must be a finite number > 0")

    def solve(self, params, model, *, guess, adjoint, verify):
        return solve_sdre(params, model=model, sdc=self.sdc, design=self.design,
                          integral=self.integral, integral_weight=self.integral_weight,
                          feedforward=self.feedforward)

    def feedback(self, params):
        controller = sdre_tracker(params, sdc=self.sdc, feedforward=self.feedforward,
                                  design=self.design, integral=self.integral,
                                  integral_weight=self.integral_weight)
        return controller, SDRETracker.initial_state()


class FiniteSDRE(AbstractSolver):
    """Finite-time SDRE with the hard terminal constraint (thesis ch. 5.2), Q = 0; `sdc` as
    for `SDRE`. With `[limits]` the commands are clipped, and a solve the limit kept from the
    target ends `infeasible` (docs/methods/fsdre.md, control limits)."""

    sdc: str = eqx.field(static=True, default="1", converter=sdc_form)
    """The SDC factorisation, one of `SDC_FORMS`, as for `SDRE`."""
    terminal_tol_km: float = eqx.field(static=True, default=FSDRE_TERMINAL_TOL_KM)
    """With `[limits]`: a solve with a clipped command whose terminal position error on the
    model exceeds this (km) ends `infeasible`, its hard terminal constraint not met."""
    method: ClassVar[str] = "fsdre"
    """The CLI's `--method` name."""

    def __check_init__(self):
        _check_positive("terminal_tol_km", self.terminal_tol_km)

    def solve(self, params, model, *, guess, adjoint, verify):
        return solve_fsdre(params, model=model, sdc=self.sdc,
                           terminal_tol_km=self.terminal_tol_km)

    def feedback(self, params):
        controller = finite_sdre(params, sdc=self.sdc)
        return controller, controller.initial_plan()


class LQRNN(AbstractSolver):
    """Nominal LQR with the online NN identifier and costate networks (thesis ch. 8).
    `posing`: NN1's costate posing, "cancel" or "thesis"; `settings`: every hyper-parameter
    (default `default_lqr_nn_settings(params, posing=posing)`)."""

    posing: str = eqx.field(static=True, default="cancel")
    """The posing of NN1's costate target: "cancel" (default; the control cost counted from the
    control that cancels the identified disturbance) or "thesis" (the chapter as printed)
    (docs/methods/lqr-nn.md, two corrections to the chapter as printed)."""
    settings: LQRNNSettings | None = None
    """Every hyper-parameter of the controller (gains, network sizes, learning rates; arrays, so
    vmappable); None: `default_lqr_nn_settings(params, posing=posing)`."""
    method: ClassVar[str] = "lqr-nn"
    """The CLI's `--method` name."""

    def solve(self, params, model, *, guess, adjoint, verify):
        return solve_lqr_nn(params, model=model, settings=self.settings, posing=self.posing)


class IPOPT(AbstractSolver):
    """The reference peer: CasADi + IPOPT on the RK4-discretised problem (multiple shooting,
    exact Hessian), on the host; needs the `Scenario` (not traced parameters) and one of the
    Hill models "hcw", "kepler", "j2". Not jittable or differentiable."""

    method: ClassVar[str] = "ipopt"
    """The CLI's `--method` name."""


class FATROP(IPOPT):
    """The structure-exploiting peer: CasADi + fatrop on the same RK4-discretised problem,
    declared stage by stage so fatrop's Riccati-based solver sees the optimal-control
    structure (`sff_jax._solve.ipopt.FatropTransfer`); on the host, as `IPOPT()`. With
    `[limits]` its controls are admissible and its `infeasible` is IPOPT's verdict; ball limits
    end `failed` (fatrop does not converge on them: docs/methods/mpsp.md)."""

    method: ClassVar[str] = "fatrop"
    """The CLI's `--method` name."""


PEER_STATUS = {"Solve_Succeeded": Status.CONVERGED,
               "Infeasible_Problem_Detected": Status.INFEASIBLE}
"""The peers' return statuses that map to a `Status` other than `failed` (IPOPT's; fatrop's
success is reported as IPOPT's `Solve_Succeeded`, a bounded problem IPOPT then proves
infeasible as `Infeasible_Problem_Detected` (`solve_fatrop`), any other end as `failed`)."""


def _peer_solution(scenario: Scenario, model: Model, peer: IPOPT) -> Solution:
    from sff_jax._solve.ipopt import IPOPT_MODELS, solve_fatrop, solve_ipopt

    if not (is_builtin(model) and model.name in IPOPT_MODELS):
        raise ValueError(f"the {peer.method} peer writes its own symbolic models: choose one "
                         f"of {', '.join(IPOPT_MODELS)}, not {model.name!r}")
    run = solve_fatrop if isinstance(peer, FATROP) else solve_ipopt
    result = run(scenario, model.name)
    status = PEER_STATUS.get(result.status, Status.FAILED)
    return score(peer.method, scenario.params(), jnp.asarray(result.controls),
                 jnp.asarray(result.states), jnp.asarray(status, dtype=jnp.int32),
                 result.iterations, info={f"{peer.method}_solve_s": result.solve_s})


def default_model_name(solver: AbstractSolver, params) -> str:
    """The model a solver runs on when none is given: the inertial truth, except for the IPOPT
    peer (its symbolic models are the Hill ones: "j2" with J2 on, else "kepler")."""
    if isinstance(solver, IPOPT):
        j2 = params.j2 if isinstance(params, Scenario) else float(params.dynamics.j2) != 0
        return "j2" if j2 else "kepler"
    return "truth"


def _traced(tree) -> bool:
    """Whether any leaf of `tree` is a JAX tracer (the call is inside jit, vmap or grad)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(tree))


def _solve_body(params, solver, model, guess, adjoint, verify):
    """The program of a solve, one per (solver, model structure, guess kind, adjoint, verify,
    N): compiled once eagerly (`sff_jax._solve.programs`), inlined under an outer `jit`
    (`_compiled_solve`). A solve on parameters out of range (`ScenarioParams.in_range`) ends
    `failed`."""
    solution = solver.solve(params, model, guess=guess, adjoint=adjoint, verify=verify)
    status = jnp.where(params.in_range(), solution.status, Status.FAILED)
    return eqx.tree_at(lambda s: s.status, solution, status.astype(jnp.int32))


_compiled_solve = eqx.filter_jit(_solve_body)


def _check_params(params) -> None:
    """Refuse what is neither a `Scenario` nor a `ScenarioParams`, saying how to make one."""
    if isinstance(params, Scenario | ScenarioParams):
        return
    if isinstance(params, str):
        raise TypeError(f"params = {params!r} is a name: pass the scenario, "
                        f"sff_jax.get_scenario({params!r}) (a preset), "
                        "sff_jax.load_scenario(path) (a file), or its .params()")
    if isinstance(params, dict):
        raise TypeError("params is a dict: build the scenario from it with "
                        "sff_jax.scenario_from_mapping(doc) (the scenario-file layout) and "
                        "pass that, or its .params()")
    raise TypeError(f"params must be a Scenario (sff_jax.get_scenario, load_scenario, "
                    f"scenario_from_mapping) or its ScenarioParams (.params()), not "
                    f"{type(params).__name__}")


def checked_inputs(params, solver, model, adjoint, verify) -> Model:
    """`solve`'s arguments checked (a clear `TypeError`/`ValueError` for each kind of wrong
    one), and the model they resolve to (`get_model`; None: the solver's default). The CLI's
    timed solves check theirs here too (`sff_jax._solve.timed`)."""
    if not isinstance(solver, AbstractSolver):
        raise TypeError(f"solver must be a solver object such as sff_jax.MPSP(), not "
                        f"{solver!r}")
    _check_params(params)
    if not isinstance(adjoint, AbstractAdjoint):
        raise TypeError(f"adjoint must be ImplicitAdjoint() or UnrolledAdjoint(...), not "
                        f"{adjoint!r}")
    _check_bool("verify", verify)
    model = get_model(default_model_name(solver, params) if model is None else model)
    if not solver.iterative and not isinstance(solver, IPOPT):
        if params.objective.cost == "fuel":
            raise ValueError(f"objective.cost = 'fuel': {solver.method} is a feedback law with "
                             "no objective to choose; MPSP, GMPSP and IPOPT minimise the fuel")
    return model


_THROW_MESSAGES = [f"the solve did not converge: {Status.message(code)} (status "
                   f"{Status(code).label})" for code in Status]
"""The message `throw=True` raises for each status (indexed by its code)."""


def _raise_unless_converged(solution: Solution, method: str) -> Solution:
    """`throw=True`: an `EquinoxRuntimeError` saying which status the solve ended with and
    what it means (`Status.message`; of a batch, the worst), unless every solve converged."""
    msgs = [m.replace("the solve", f"the {method} solve") for m in _THROW_MESSAGES]
    if not _traced(solution.status):  # eager: the plain error, without a callback's frames
        codes = np.asarray(solution.status).reshape(-1)
        bad = codes[codes != Status.CONVERGED]
        if bad.size:
            of = f" ({bad.size} of {codes.size} solves)" if codes.size > 1 else ""
            raise eqx.EquinoxRuntimeError(msgs[min(int(bad.max()), len(msgs) - 1)] + of)
        return solution
    return eqx.branched_error_if(solution, solution.status != Status.CONVERGED,
                                 jnp.clip(solution.status, 0, len(msgs) - 1), msgs)


def solve(params: ScenarioParams | Scenario, solver: AbstractSolver, *,
          model: str | Model | None = None, guess="lqr",
          adjoint: AbstractAdjoint = DEFAULT_ADJOINT, throw: bool = False,
          verify: bool = True) -> Solution:
    """Solve a transfer with `solver` on `model`; the one entry point of every method.

    **Arguments:**
    - `params`: a `Scenario` (`get_scenario(name)`, `load_scenario(path)`,
      `scenario_from_mapping(doc)`; converted with `.params()`) or its `ScenarioParams`
      (arrays: vmap and differentiate through them, e.g. built by `params_with`).
    - `solver`: `MPSP(...)`, `GMPSP(...)`, `LQR()`, `SDRE(...)`, `FiniteSDRE(...)`,
      `LQRNN(...)`, `IPOPT()` or `FATROP()`.
    - `model`: a `Model` instance (built-in or your own) or a built-in name ("hcw", "kepler",
      "j2", "truth"); default the inertial truth ("kepler"/"j2" for the CasADi peers).
    - `guess`: MPSP/G-MPSP's starting controls: "lqr" (the LQR tracker flown through the map,
      default), "zero", or an (N, 3) array (km/s²).
    - `adjoint`: how `jax.grad` sees an iterative solve: `ImplicitAdjoint()` (default) or
      `UnrolledAdjoint(iterations=K)`.
    - `throw`: True raises unless the solve (every solve of a `vmap` batch) converged, with a
      message naming the status and what it means, instead of returning it. Eagerly and under
      `equinox.filter_jit` the error is an `equinox.EquinoxRuntimeError`; under `jax.jit` JAX
      reports it as a `jax.errors.JaxRuntimeError` whose text holds the same message (XLA
      runs the check as a host callback: wrap in `equinox.filter_jit` for the clean error;
      `EQX_ON_ERROR=nan` makes it return NaN instead, `breakpoint` stops in a debugger).
    - `verify`: True re-simulates the controls on the plant (the truth, or a user model
      itself); False leaves the truth fields NaN (for timing the solver alone).

    Parameters out of range (a value `params_with` set under a trace that breaks a scenario
    rule, `ScenarioParams.in_range`) make the status `failed`.

    **Returns:** a `Solution`; under `vmap` every array field gains a leading batch axis.
    """
    model = checked_inputs(params, solver, model, adjoint, verify)
    _check_bool("throw", throw)
    if isinstance(solver, IPOPT):
        if not isinstance(params, Scenario):
            raise TypeError(f"{type(solver).__name__}() runs on the host from the Scenario: "
                            "pass the Scenario, not its traced parameters")
        solution = _peer_solution(params, model, solver)
    else:
        if isinstance(params, Scenario):
            params = params.params()
        if _traced((params, model, guess)):  # jit, vmap, grad: inlined into the caller's
            solution = _compiled_solve(params, solver, model, guess, adjoint, verify)
        else:  # compiled once, kept whole in the cache, the re-simulation a program apart
            from sff_jax._solve.programs import eager_solve

            solution = eager_solve(_solve_body, params, solver, model, guess, adjoint, verify)
    if throw:
        solution = _raise_unless_converged(solution, solver.method)
    return solution
