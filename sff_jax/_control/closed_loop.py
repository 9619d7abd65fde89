"""Closed-loop solves of the baseline controllers: LQR, infinite-time SDRE, finite-time SDRE.

Each runs the sampled controller against the plant model named by `model` (the real plant's
chief, `params.plant`), then scores the applied control history on the truth plant. All are
compiled once per (model, options, N) and `vmap` over batches of `ScenarioParams`. With a
`[limits]` section the commands are saturated (`Saturated`: a thruster that cannot give more)
and the controller is not told: its terminal error says what that costs.
"""

import equinox as eqx
import jax.numpy as jnp

from sff_jax._common.status import Status
from sff_jax._control.finite_sdre import finite_sdre
from sff_jax._control.lqr import lqr_tracker
from sff_jax._control.sdre import SDRETracker, sdre_tracker, settling_time
from sff_jax._dynamics.model import InertialTruth, Model, default_plant, get_model
from sff_jax._dynamics.simulate import simulate_controller
from sff_jax._scenario.params import ControlLimits, ScenarioParams, saturated
from sff_jax._scenario.relative_orbit import initial_state, target_state
from sff_jax._scoring.solution import Solution, score


class Saturated(eqx.Module):
    """`controller` with every command clipped to `limits` (`ControlLimits.clip`)."""

    controller: eqx.Module
    limits: ControlLimits

    def __call__(self, t, X, c):
        u, c = self.controller(t, X, c)
        return self.limits.clip(u), c


def _run(controller, state0, params: ScenarioParams, model: Model, n_steps: int):
    if params.limits is not None:
        controller = Saturated(controller, params.limits)
    traj, final_state = simulate_controller(model, params.plant, initial_state(params),
                                            controller, state0, params.dt, n_steps, throw=False)
    status = jnp.where(traj.success, Status.CONVERGED, Status.FAILED)
    return traj, final_state, status


def _finish(method, params, model, traj, status, info) -> Solution:
    truth_states = traj.states if type(model) is InertialTruth else None
    return score(method, params, traj.controls, traj.states, status, 1, info=info,
                 truth_states=truth_states, plant=default_plant(model))


@eqx.filter_jit
def solve_lqr(params: ScenarioParams, *, model: str | Model = "truth") -> Solution:
    """LQR tracking on the HCW model of the design chief (thesis chapter 4), closed loop on
    `model`. `info`: `care_residual`."""
    model = get_model(model)
    controller, care = lqr_tracker(params)
    traj, _, status = _run(controller, None, params, model, params.n_steps)
    status = jnp.maximum(status, care.status)
    return _finish("lqr", params, model, traj, status, {"care_residual": care.residual})


@eqx.filter_jit
def solve_sdre(params: ScenarioParams, *, sdc: int | str = "1", model: str | Model = "truth",
               feedforward: bool = True, settle_tol_km: float | None = None,
               design: str = "nominal", integral: bool = False,
               integral_weight: float | None = None) -> Solution:
    """Infinite-time SDRE tracking (thesis chapter 5.1), CARE re-solved every step, closed
    loop on `model` over the scenario's N steps. `design="plant"` gives the SDC model the
    real plant's chief (full model knowledge, as the SDRE of thesis chapter 8; J2 in the SDC
    matrix with `sdc="1-j2"`). `integral`, `integral_weight`: integral action (see
    `sdre_tracker`).

    `info`: `settling_time_s` (first time after which the position tracking error stays within
    `settle_tol_km`, default 1% of the final ρ; +inf if never), `care_max_residual`.
    """
    model = get_model(model)
    controller = sdre_tracker(params, sdc=sdc, feedforward=feedforward, design=design,
                              integral=integral, integral_weight=integral_weight)
    traj, record, status = _run(controller, SDRETracker.initial_state(), params, model,
                                params.n_steps)
    tol = 0.01 * params.final.rho if settle_tol_km is None else settle_tol_km
    info = {"settling_time_s": settling_time(traj.ts, traj.states, controller.target, tol),
            "care_max_residual": record.max_residual}
    return _finish("sdre", params, model, traj, jnp.maximum(status, record.status), info)


FSDRE_TERMINAL_TOL_KM = 1e-3
"""With `[limits]`: the terminal position error (km, on the model flown) beyond which a
finite-time SDRE solve whose commands were clipped ends `infeasible` (`solve_fsdre`)."""


def limited_terminal_status(params: ScenarioParams, controls, final_error, tol_km):
    """`infeasible` where the limit clipped a command (some flown command sits on the limit,
    `saturated`) and the terminal position error `final_error` (6,) exceeds `tol_km`: the hard
    terminal constraint was not met because the thruster could not give what the plans asked
    for; `converged` otherwise (and always without `[limits]`)."""
    if params.limits is None:
        return jnp.asarray(Status.CONVERGED, dtype=jnp.int32)
    clipped = jnp.any(saturated(controls, params.limits.u_max, params.limits.norm, axis=-1))
    missed = jnp.linalg.norm(final_error[0::2]) > tol_km
    return jnp.where(clipped & missed, Status.INFEASIBLE, Status.CONVERGED).astype(jnp.int32)


@eqx.filter_jit
def solve_fsdre(params: ScenarioParams, *, sdc: int | str = "1", model: str | Model = "truth",
                freeze_steps: int = 0, terminal_tol_km: float = FSDRE_TERMINAL_TOL_KM
                ) -> Solution:
    """Finite-time SDRE with the hard terminal constraint (thesis chapter 5.2), Q = 0,
    R = r·I₃, closed loop on `model`. With `[limits]` the commands are clipped, and a solve
    they kept from the target — a clipped command and a terminal position error on `model`
    above `terminal_tol_km` (km) — ends `infeasible` (`limited_terminal_status`)."""
    model = get_model(model)
    controller = finite_sdre(params, sdc=sdc, freeze_steps=freeze_steps)
    traj, plan, status = _run(controller, controller.initial_plan(), params, model,
                              params.n_steps)
    miss = traj.states[-1] - target_state(params)  # Hill states of the model flown
    status = jnp.maximum(jnp.maximum(status, plan.status),
                         limited_terminal_status(params, traj.controls, miss, terminal_tol_km))
    return _finish("fsdre", params, model, traj, status, {})
