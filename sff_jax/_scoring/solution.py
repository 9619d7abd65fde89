"""What every solve returns (docs/conventions.md, what a solve reports), and the truth-plant
re-simulation that scores it."""

from collections import Counter

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._common.custom_types import Array, Float
from sff_jax._common.status import Status
from sff_jax._dynamics.model import MODELS
from sff_jax._dynamics.simulate import simulate
from sff_jax._scenario.params import ScenarioParams
from sff_jax._scenario.relative_orbit import initial_state, separation_error_pct, target_state


class Solution(eqx.Module):
    """A solved transfer. Arrays; under `vmap` every field gains a leading batch axis."""

    method: str = eqx.field(static=True)
    """The method that produced it: the solver's label ("mpsp-rk4", "mpsp-euler", "gmpsp", "lqr",
    "sdre", …); static, not an array."""
    status: Array
    """`Status` code (int32)."""
    iterations: Array
    """Updates taken (int32; 1 for the closed-loop methods)."""
    controls: Float[Array, "N 3"]
    """Control history U_k (km/s², Hill frame), held on [t_k, t_k + Δt)."""
    ts: Float[Array, " N+1"]
    """Grid times t_k = k·Δt, k = 0…N, s."""
    states: Float[Array, "N+1 6"]
    """Trajectory on the model the method used (its prediction), Hill frame."""
    truth_states: Float[Array, "N+1 6"]
    """The controls re-simulated on the truth plant (rtol = atol = 1e-13)."""
    target: Float[Array, "6"]
    """X*(t_f)."""
    terminal_error: Float[Array, "6"]
    """X(t_f) − X*(t_f) on the truth plant (km, km/s)."""
    predicted_terminal_error: Float[Array, "6"]
    """X(t_f) − X*(t_f) on the method's own model."""
    rho_error_pct: Array
    """(ρ_achieved − ρ_desired)/ρ_desired·100, ρ = |(x, y, z)(t_f)| on the truth plant; NaN
    when ρ_desired = 0 (a rendezvous target, where a percentage is undefined)."""
    effort: Array
    """∫|U|² dt (km²/s³)."""
    delta_v: Array
    """∫|U| dt (km/s)."""
    history: dict
    """Per-iteration arrays for iterative methods (empty otherwise)."""
    info: dict
    """Method-specific extras (settling time, CARE residuals, …)."""

    @property
    def converged(self) -> Array:
        """Whether `status` is `Status.CONVERGED` (a bool array; batched under `vmap`)."""
        return self.status == Status.CONVERGED

    def __repr__(self) -> str:
        """The field summary of `equinox.tree_pformat`, the status by its label
        (`status=converged`; a batch's labels, or their counts beyond 8)."""
        if isinstance(self.status, jax.core.Tracer):
            return eqx.tree_pformat(self)
        labelled = eqx.tree_at(lambda s: s.status, self, _Label(status_labels(self.status)))
        return eqx.tree_pformat(labelled)

    @property
    def terminal_position_error(self) -> Array:
        """|position part of `terminal_error`| on the truth plant, km (the sweep column)."""
        return jnp.linalg.norm(self.terminal_error[..., 0::2], axis=-1)

    @property
    def terminal_velocity_error(self) -> Array:
        """|velocity part of `terminal_error`|, km/s."""
        return jnp.linalg.norm(self.terminal_error[..., 1::2], axis=-1)

    @property
    def predicted_terminal_position_error(self) -> Array:
        """|position part of `predicted_terminal_error`| on the method's own model, km."""
        return jnp.linalg.norm(self.predicted_terminal_error[..., 0::2], axis=-1)


class _Label:
    """A status label where `Solution.__repr__` shows the code array."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return self.text


def _label(code: int) -> str:
    try:
        return Status(code).label
    except ValueError:
        return f"unknown status {code}"


def status_labels(status) -> str:
    """`status` (a code array) as text: its label (`converged`), a batch's labels in order
    (`[converged, max_iterations]`), or beyond 8 solves their counts
    (`{converged: 998, failed: 2}`)."""
    codes = np.asarray(status)
    if codes.ndim == 0:
        return _label(int(codes))
    flat = [int(c) for c in codes.reshape(-1)]
    if len(flat) <= 8:
        return "[" + ", ".join(_label(c) for c in flat) + "]"
    counts = Counter(flat)
    return "{" + ", ".join(f"{_label(c)}: {counts[c]}" for c in sorted(counts)) + "}"


def rho_error_pct(final: Float[Array, "6"], target: Float[Array, "6"]) -> Array:
    """%ρ_e (docs/conventions.md, what a solve reports): ρ the separation |(x, y, z)|; NaN for a
    target with ρ_d = 0 (`separation_error_pct`)."""
    return separation_error_pct(final[0::2], target[0::2])


def control_metrics(controls: Float[Array, "N 3"], dt) -> tuple[Array, Array]:
    """(effort ∫|U|²dt, Δv ∫|U|dt) of a zero-order-hold history."""
    return (jnp.sum(controls**2) * dt, jnp.sum(jnp.linalg.norm(controls, axis=1)) * dt)


def score(method: str, params: ScenarioParams, controls, states, status, iterations,
          history: dict | None = None, info: dict | None = None,
          truth_states=None, verify: bool = True, plant=None) -> Solution:
    """Build the `Solution` of a control history: re-simulate it on the truth plant (the real
    plant's chief, `params.plant`) and compute the metrics (docs/conventions.md, what a solve
    reports). `truth_states` skips the re-simulation when the method already ran on the truth
    plant under these controls; `verify=False` skips it altogether (truth states, terminal error
    and %ρ_e are then NaN: for timing the solver alone, or to verify later with
    `verify_solution`). `plant`: the model re-simulated (default the inertial truth;
    `default_plant` of the method's model)."""
    target = target_state(params)
    effort, delta_v = control_metrics(controls, params.dt)
    nan_truth = jnp.full(states.shape[:-1] + (6,), jnp.nan)
    solution = Solution(
        method=method, status=status.astype(jnp.int32), iterations=jnp.asarray(iterations),
        controls=controls, ts=params.times, states=states, truth_states=nan_truth,
        target=target, terminal_error=nan_truth[-1] - target,
        predicted_terminal_error=states[-1] - target,
        rho_error_pct=rho_error_pct(nan_truth[-1], target), effort=effort,
        delta_v=delta_v, history=history or {}, info=info or {})
    if not verify:
        return solution
    if truth_states is None:
        return verify_solution(solution, params, plant)
    return with_truth_states(solution, truth_states)


def truth_fields(target, status, truth_states, success=True) -> tuple:
    """The truth-plant fields of a solution from its re-simulated `truth_states` (N+1, 6):
    (status, truth_states, terminal_error, rho_error_pct), the status `failed` unless the
    simulation succeeded (`success`), `diverged` if its final state is not finite."""
    status = jnp.where(success, status, Status.FAILED)
    status = jnp.where(jnp.all(jnp.isfinite(truth_states[-1])), status, Status.DIVERGED)
    final = truth_states[-1]
    return (status.astype(jnp.int32), truth_states, final - target,
            rho_error_pct(final, target))


def with_truth_fields(solution: Solution, fields: tuple) -> Solution:
    """`solution` with the four truth-plant fields of `truth_fields` in place."""
    return eqx.tree_at(
        lambda s: (s.status, s.truth_states, s.terminal_error, s.rho_error_pct), solution,
        fields)


def with_truth_states(solution: Solution, truth_states, success=True) -> Solution:
    """`solution` with its truth-plant fields from `truth_states` (N+1, 6) (`truth_fields`)."""
    return with_truth_fields(solution, truth_fields(solution.target, solution.status,
                                                    truth_states, success))


def resimulated_fields(controls, target, status, params: ScenarioParams, plant) -> tuple:
    """Re-simulate `controls` (N, 3) on `plant` from the scenario's initial state with the real
    plant's chief (`params.plant`): the truth fields of a solution with this `target` and
    solver `status` (`truth_fields`). A function of arrays and the plant alone, so one compiled
    program serves every method of a process (`sff_jax._solve.programs`)."""
    truth = simulate(plant, params.plant, initial_state(params), controls, params.dt,
                     throw=False)
    return truth_fields(target, status, truth.states, truth.success)


def verify_solution(solution: Solution, params: ScenarioParams, plant=None) -> Solution:
    """Re-simulate `solution.controls` on `plant` (default the inertial truth) and fill in the
    truth fields (`resimulated_fields`): what `score` does unless `verify=False`. An eager
    `sff_jax.solve` of MPSP or G-MPSP compiles its solver without it and runs it as a program
    of its own, shared by every method of the process (under an outer `jit` it is inlined)."""
    plant = MODELS["truth"] if plant is None else plant
    return with_truth_fields(solution, resimulated_fields(
        solution.controls, solution.target, solution.status, params, plant))
