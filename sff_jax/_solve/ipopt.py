"""Reference peers: the same discretised problem solved by CasADi + IPOPT or CasADi + fatrop
(optional extra).

min ½Σ U_kᵀR_kU_k (R_k = Δt·r·I₃) subject to X_{k+1} = F_RK4(X_k, U_k), X_0 given,
X_N = X*(t_f), by multiple shooting with the exact Hessian. The dynamics are written here
again, symbolically in CasADi (models `hcw`, `kepler`, `j2`), and the chief's anomaly comes from
NumPy's own Kepler solve, so the optimum shares no code with the JAX solvers it checks.
The problem is built once per (model, N, limit norm) as a parametric `Opti` problem;
re-solving for new numbers (initial state, target, chief, u_max) skips the symbolic set-up,
which is how a user would sweep with it.

**Two NLP solvers.** `IpoptTransfer` gives IPOPT the states and controls as two matrices and
the N shooting constraints as one mapped function; IPOPT's sparse linear solver (MUMPS) finds
the banded structure itself. `FatropTransfer` declares the variables stage by stage
(X_0, U_0, X_1, U_1, …, X_N) and each stage's constraints in stage order, the shooting
constraint first, so CasADi's `structure_detection="auto"` hands fatrop the optimal-control
structure it solves by a Riccati recursion (fatrop: Vanroye et al., IROS 2023).

**Control limits** (`[limits]`): the decision variables are the scaled controls V = U/u_max,
bounded by |V_i| ≤ 1 (box) or |V|² ≤ 1 (ball, one smooth inequality per step). Unscaled, the
controls are ~1e-6 km/s² against an objective weight r·Δt ~ 1e9 and IPOPT stalls once bounds
are active (its bound-push and barrier terms are absolute); scaled, it converges in tens of
iterations. Without limits the controls are not scaled (u_max = 1), as before.
"""

import dataclasses
import time

import numpy as np

from sff_jax._scenario.scenario import Scenario

IPOPT_MODELS = ("hcw", "kepler", "j2")


def _casadi():
    try:
        import casadi
    except ImportError:  # pragma: no cover - depends on the environment
        raise ImportError("the CasADi peers (ipopt, fatrop) need CasADi: pip install "
                          "'sff_jax[peer]'") from None
    return casadi


def _chief_numbers(scenario: Scenario, times: np.ndarray) -> np.ndarray:
    """Per time: r_c, ν̇, ν̈, and the ECI → Hill rotation (9) and chief ECI position (3)."""
    c = scenario.chief
    mu = scenario.mu_km3_s2
    a, e = c.a_km, c.e
    i, raan, argp, nu0 = np.radians([c.i_deg, c.raan_deg, c.argp_deg, c.nu0_deg])
    E0 = 2 * np.arctan2(np.sqrt(1 - e) * np.sin(nu0 / 2), np.sqrt(1 + e) * np.cos(nu0 / 2))
    M = E0 - e * np.sin(E0) + np.sqrt(mu / a**3) * times
    E = M.copy()
    for _ in range(30):
        E = E - (E - e * np.sin(E) - M) / (1 - e * np.cos(E))
    nu = 2 * np.arctan2(np.sqrt(1 + e) * np.sin(E / 2), np.sqrt(1 - e) * np.cos(E / 2))
    p = a * (1 - e**2)
    r = p / (1 + e * np.cos(nu))
    nu_dot = np.sqrt(mu * p) / r**2
    nu_ddot = -2 * mu * e * (1 + e * np.cos(nu)) ** 3 * np.sin(nu) / p**3
    out = np.zeros((len(times), 15))
    out[:, 0], out[:, 1], out[:, 2] = r, nu_dot, nu_ddot
    for k, (theta, rk) in enumerate(zip(argp + nu, r, strict=True)):
        ct, st, ci, si, cO, sO = (np.cos(theta), np.sin(theta), np.cos(i), np.sin(i),
                                  np.cos(raan), np.sin(raan))
        x_hat = np.array([cO * ct - sO * st * ci, sO * ct + cO * st * ci, st * si])
        z_hat = np.array([sO * si, -cO * si, ci])
        y_hat = np.cross(z_hat, x_hat)
        out[k, 3:12] = np.stack([x_hat, y_hat, z_hat]).reshape(-1)
        out[k, 12:15] = rk * x_hat
    return out


def _vector_field(ca, model: str, mu: float, j2: float, r_e: float, omega: float):
    """CasADi f(x, u, chief) for one model; `chief` is the 15 numbers of `_chief_numbers`."""
    x, u, chief = ca.SX.sym("x", 6), ca.SX.sym("u", 3), ca.SX.sym("c", 15)
    if model == "hcw":
        acc = ca.vertcat(2 * omega * x[3] + 3 * omega**2 * x[0], -2 * omega * x[1],
                         -(omega**2) * x[4])
    else:
        r_c, nd, ndd = chief[0], chief[1], chief[2]
        rd3 = ((r_c + x[0]) ** 2 + x[2] ** 2 + x[4] ** 2) ** 1.5
        acc = ca.vertcat(
            2 * nd * x[3] + ndd * x[2] + nd**2 * x[0] - mu * (r_c + x[0]) / rd3 + mu / r_c**2,
            -2 * nd * x[1] - ndd * x[0] + nd**2 * x[2] - mu * x[2] / rd3,
            -mu * x[4] / rd3)
        if model == "j2":
            C = ca.reshape(chief[3:12], 3, 3).T  # rows x̂, ŷ, ẑ
            r_chief = chief[12:15]

            def a_j2(r):
                rn2 = ca.dot(r, r)
                s2 = r[2] ** 2 / rn2
                k = -1.5 * j2 * mu * r_e**2 / rn2**2.5
                return k * ca.vertcat(r[0] * (1 - 5 * s2), r[1] * (1 - 5 * s2),
                                      r[2] * (3 - 5 * s2))

            rho = ca.vertcat(x[0], x[2], x[4])
            acc = acc + C @ (a_j2(r_chief + C.T @ rho) - a_j2(r_chief))
    acc = acc + u
    xdot = ca.vertcat(x[1], acc[0], x[3], acc[1], x[5], acc[2])
    return ca.Function("f", [x, u, chief], [xdot])


@dataclasses.dataclass
class IpoptResult:
    controls: np.ndarray
    states: np.ndarray
    effort: float
    delta_v: float
    """Σ_k Δt|U_k| in the problem's fuel norm (the ball's for an energy problem), km/s."""
    status: str
    iterations: int
    build_s: float
    solve_s: float
    note: str = ""
    """How the result was made honest, where it was (fatrop with limits: the projection onto
    the bound, IPOPT's infeasibility verdict)."""


class IpoptTransfer:
    """A parametric multiple-shooting problem for one (model, N, Δt), solved by IPOPT;
    `solve(scenario)` re-uses it for any scenario of that shape. `tol`: the NLP solver's
    convergence tolerance."""

    nlp_solver = "ipopt"
    """The CasADi `nlpsol` plugin that solves it."""

    def __init__(self, model: str, n_steps: int, dt: float, mu: float, j2: float,
                 r_e: float = 6378.137, tol: float = 1e-12, norm: str | None = None,
                 cost: str = "energy", fuel_norm: str = "ball"):
        if model not in IPOPT_MODELS:
            raise ValueError(f"the {self.nlp_solver} peer supports models "
                             f"{', '.join(IPOPT_MODELS)}")
        if norm not in (None, "box", "ball"):
            raise ValueError(f"norm = {norm!r}: None, 'box' or 'ball'")
        if cost not in ("energy", "fuel") or fuel_norm not in ("box", "ball"):
            raise ValueError(f"cost = {cost!r}, fuel_norm = {fuel_norm!r}: 'energy' or 'fuel', "
                             "'ball' or 'box'")
        if cost == "fuel" and self.nlp_solver != "ipopt":
            raise ValueError(f"the fuel objective has no {self.nlp_solver} formulation: use "
                             "the IPOPT peer")
        self.cost, self.fuel_norm = cost, fuel_norm
        ca = _casadi()
        t0 = time.perf_counter()
        self.model, self.n_steps, self.dt, self.norm = model, n_steps, dt, norm
        opti = ca.Opti()
        self._u_scale = opti.parameter()
        self._x0, self._xf = opti.parameter(6), opti.parameter(6)
        self._chief = opti.parameter(15, 3 * n_steps)  # t_k, t_k + Δt/2, t_k + Δt per step
        self._omega, self._r = opti.parameter(), opti.parameter()
        f = _vector_field(ca, model, mu, j2, r_e, self._omega) if model != "hcw" else None
        x, u = ca.MX.sym("x", 6), ca.MX.sym("u", 3)
        c1, c2, c3 = ca.MX.sym("c1", 15), ca.MX.sym("c2", 15), ca.MX.sym("c3", 15)
        if model == "hcw":
            w = ca.MX.sym("w")
            fw = lambda xx, uu, cc: ca.vertcat(  # noqa: E731
                xx[1], 2 * w * xx[3] + 3 * w**2 * xx[0] + uu[0], xx[3], -2 * w * xx[1] + uu[1],
                xx[5], -(w**2) * xx[4] + uu[2])
            extra = [w]
        else:
            fw = f
            extra = []
        k1 = fw(x, u, c1)
        k2 = fw(x + dt / 2 * k1, u, c2)
        k3 = fw(x + dt / 2 * k2, u, c2)
        k4 = fw(x + dt * k3, u, c3)
        step = ca.Function("F", [x, u, c1, c2, c3, *extra],
                           [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        self._step, self._hcw = step, bool(extra)
        self._X, self._V = self._shooting(ca, opti, step, extra)
        if cost == "energy":
            opti.minimize(0.5 * dt * self._r * self._u_scale**2 * ca.sumsqr(self._V))
        else:
            opti.minimize(dt * self._u_scale * ca.sum2(ca.sum1(self._slack)))
        self._opti = opti
        self._choose_solver(opti, tol)
        self.build_s = time.perf_counter() - t0

    @classmethod
    def for_scenario(cls, scenario: Scenario, model: str = "kepler"):
        """The problem of the scenario's shape (N, Δt, μ, J2 on or off, limit norm,
        objective)."""
        return cls(model, scenario.n_steps, scenario.dt_s, scenario.mu_km3_s2,
                   1.08263e-3 if scenario.j2 else 0.0,
                   norm=None if scenario.limits is None else scenario.limits.norm,
                   cost=scenario.objective.cost,
                   fuel_norm=scenario.objective.fuel_norm(scenario.limits))

    def _status(self, stats) -> str:
        """The solver's return status (IPOPT's own strings, e.g. `Solve_Succeeded`)."""
        return str(stats.get("return_status"))

    def _shooting(self, ca, opti, step, extra):
        """Decision variables X (6, N+1) and V (3, N) with the shooting, boundary and limit
        constraints: two matrices and one mapped shooting function (IPOPT)."""
        n_steps, c = self.n_steps, self._chief
        X = opti.variable(6, n_steps + 1)
        V = self._control_variables(ca, opti)
        args = [X[:, :-1], self._u_scale * V, c[:, 0::3], c[:, 1::3], c[:, 2::3]]
        if extra:
            args.append(ca.repmat(self._omega, 1, n_steps))
        opti.subject_to(X[:, 1:] == step.map(n_steps)(*args))
        opti.subject_to(X[:, 0] == self._x0)
        opti.subject_to(X[:, -1] == self._xf)
        if self.norm == "box":
            opti.subject_to(opti.bounded(-1.0, V, 1.0))
        elif self.norm == "ball":
            opti.subject_to(ca.sum1(V**2) <= 1.0)
        return X, V

    def _control_variables(self, ca, opti):
        """V = U/u_scale (3, N): a variable (energy), or for the fuel objective its smooth
        slack reformulation: ball, S (1, N) with |V_k|² ≤ S_k², S ≥ 0, cost ΣS; box,
        V = P − M with P, M ≥ 0, cost Σ(P + M) (`self._slack`)."""
        n_steps = self.n_steps
        if self.cost == "energy":
            return opti.variable(3, n_steps)
        if self.fuel_norm == "ball":
            V = opti.variable(3, n_steps)
            S = opti.variable(1, n_steps)
            opti.subject_to(S >= 0)
            opti.subject_to(ca.sum1(V**2) <= S**2)
            self._slack, self._slack_parts = S, (S,)
            return V
        P, M = opti.variable(3, n_steps), opti.variable(3, n_steps)
        opti.subject_to(ca.vec(P) >= 0)
        opti.subject_to(ca.vec(M) >= 0)
        self._slack, self._slack_parts = P + M, (P, M)
        return P - M

    def _choose_solver(self, opti, tol):
        # The fuel NLP is degenerate (every coasting step's slack sits on its bound, where the
        # ball's |V|² ≤ S² has no gradient): IPOPT's default relaxation of the bounds by 1e-8
        # then leaves Δv 1e-6 above the optimum after hundreds of iterations; unrelaxed
        # (`bound_relax_factor` 0) with the adaptive barrier it meets it in about a hundred.
        extra = {"max_iter": 200} if self.cost == "energy" else {
            "max_iter": 3000, "mu_strategy": "adaptive", "bound_relax_factor": 0.0}
        opti.solver("ipopt", {"print_time": False},
                    {"print_level": 0, "tol": tol, "constr_viol_tol": 1e-12,
                     "sb": "yes", **extra})

    def solve(self, scenario: Scenario, controls0: np.ndarray | None = None, *,
              x0: np.ndarray | None = None, t0_s: float = 0.0) -> IpoptResult:
        """Solve the scenario's problem, or with `x0` (the Hill state at `t0_s`, a whole
        number of steps) its remaining part from there to t_f: the re-plan a guided flight
        makes (docs/guidance.md); the problem is then built for the remaining steps."""
        from sff_jax._scenario.relative_orbit import initial_state, target_state

        skipped = int(round(t0_s / scenario.dt_s))
        if scenario.n_steps - skipped != self.n_steps or scenario.dt_s != self.dt:
            raise ValueError("scenario grid differs from the one this problem was built for")
        norm = None if scenario.limits is None else scenario.limits.norm
        if norm != self.norm:
            raise ValueError(f"the scenario's limit norm {norm!r} differs from the one this "
                             f"problem was built for ({self.norm!r})")
        if (scenario.objective.cost != self.cost
                or scenario.objective.fuel_norm(scenario.limits) != self.fuel_norm):
            raise ValueError("the scenario's objective differs from the one this problem was "
                             "built for")
        scale = 1.0 if scenario.limits is None else float(scenario.limits.u_max_km_s2)
        if self.cost == "fuel" and scenario.limits is None:
            # The fuel NLP is scaled by the controls' size: the guess's peak, else a
            # free-drift estimate |Δρ|/t_f² (IPOPT's barrier and bound push are absolute).
            if controls0 is not None and np.max(np.abs(controls0)) > 0:
                scale = float(np.max(np.abs(controls0)))
            else:
                scale = float(max(scenario.initial.rho_km, scenario.final.rho_km)
                              / (scenario.n_steps * scenario.dt_s) ** 2)
        p = scenario.params()
        opti = self._opti
        times = skipped * self.dt + self.dt * np.arange(self.n_steps)
        sub = np.stack([times, times + self.dt / 2, times + self.dt], axis=1).reshape(-1)
        self._chief_value = _chief_numbers(scenario, sub).T
        opti.set_value(self._chief, self._chief_value)
        start = np.asarray(initial_state(p)) if x0 is None else np.asarray(x0, dtype=float)
        opti.set_value(self._x0, start)
        self._x0_value = start
        opti.set_value(self._xf, np.asarray(target_state(p)))
        opti.set_value(self._omega, float(p.dynamics.mean_motion))
        opti.set_value(self._r, scenario.r_weight)
        opti.set_value(self._u_scale, scale)
        V0 = np.zeros((3, self.n_steps)) if controls0 is None else np.asarray(controls0).T / scale
        if self.cost == "energy":
            opti.set_initial(self._V, V0)
        elif self.fuel_norm == "ball":
            opti.set_initial(self._V, V0)
            opti.set_initial(self._slack_parts[0], np.linalg.norm(V0, axis=0)[None] + 1e-3)
        else:
            opti.set_initial(self._slack_parts[0], np.maximum(V0, 0) + 1e-3)
            opti.set_initial(self._slack_parts[1], np.maximum(-V0, 0) + 1e-3)
        opti.set_initial(self._X, np.tile(start[:, None], (1, self.n_steps + 1)))
        t0 = time.perf_counter()
        try:
            sol = opti.solve()
            stats = sol.stats()
            V, X = np.asarray(sol.value(self._V)).T, np.asarray(sol.value(self._X)).T
        except RuntimeError:
            stats = opti.stats()
            V, X = np.asarray(opti.debug.value(self._V)).T, np.asarray(opti.debug.value(self._X)).T
        U = scale * V
        solve_s = time.perf_counter() - t0
        return self._result(U, X, self._status(stats), int(stats.get("iter_count", -1)),
                            solve_s)

    def _result(self, U, X, status: str, iterations: int, solve_s: float,
                note: str = "") -> IpoptResult:
        """The result of controls U (N, 3) and states X (N+1, 6), its effort and Δv from U."""
        return IpoptResult(controls=U, states=X, effort=float(np.sum(U**2) * self.dt),
                           delta_v=float(self.dt * (np.abs(U).sum() if self.fuel_norm == "box"
                                                    else np.linalg.norm(U, axis=1).sum())),
                           status=status, iterations=iterations, build_s=self.build_s,
                           solve_s=solve_s, note=note)

    def rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The states X_0…X_N (N+1, 6) of the problem's own RK4 map under U (N, 3) from x0,
        on the chief of the last `solve`."""
        c = self._chief_value
        X = [np.asarray(x0, dtype=float)]
        omega = [float(self._opti.value(self._omega))] if self._hcw else []
        for k in range(self.n_steps):
            X.append(np.asarray(self._step(X[-1], U[k], c[:, 3 * k], c[:, 3 * k + 1],
                                           c[:, 3 * k + 2], *omega)).reshape(-1))
        return np.stack(X)


def solve_ipopt(scenario: Scenario, model: str = "kepler") -> IpoptResult:
    """Build and solve the scenario's discretised problem with IPOPT (`IpoptTransfer`). A fuel
    problem starts from IPOPT's energy optimum (as a CasADi user would start it; both
    solves are counted in `solve_s` and `iterations`)."""
    if scenario.objective.cost != "fuel":
        return IpoptTransfer.for_scenario(scenario, model).solve(scenario)
    from sff_jax._scenario.scenario import Objective

    energy_scenario = scenario.replace(objective=Objective())
    energy = IpoptTransfer.for_scenario(energy_scenario, model).solve(energy_scenario)
    fuel = IpoptTransfer.for_scenario(scenario, model).solve(scenario, energy.controls)
    return dataclasses.replace(fuel, solve_s=fuel.solve_s + energy.solve_s,
                               iterations=fuel.iterations + energy.iterations,
                               build_s=fuel.build_s + energy.build_s)


FATROP_BOUND_RELAX = 1e-8
"""fatrop relaxes every inequality by this much and has no option to stop it (IPOPT's
`bound_relax_factor` has no fatrop counterpart): with |V_i| ≤ 1 it returns |V_i| up to
1 + 1.0e-8, with |V|² ≤ 1 up to 1 + 1e-8 (thesis-mpsp-ecc, t_f = 300 s, 80 % of the peak).
`FatropTransfer` declares the bounds this much tighter, so what it returns is admissible."""

FATROP_BOUNDED_TOL = 1e-10
"""fatrop's convergence tolerance with limits. Its dual infeasibility is unscaled (IPOPT scales
the NLP first) and the bounded problem's objective is ~1e4 in the scaled controls V: at the
unbounded problem's 1e-12 it cycles at its smallest barrier parameter with a dual
infeasibility of 5e-9 and ends `failed` (box limits at 80 % of the peak, thesis-mpsp-ecc,
t_f = 300 s); at 1e-10 it converges in 14 iterations to an effort 5e-14 above the exact
bounded optimum (MPSP's)."""


class FatropTransfer(IpoptTransfer):
    """The same parametric problem, declared stage by stage for CasADi's fatrop plugin
    (`structure_detection="auto"`): per stage k the variables X_k, V_k in that order, then the
    shooting constraint X_{k+1} = F(X_k, U_k) first and the stage's own constraints after it
    (X_0 given at stage 0, the limits on V_k), X_N = X*(t_f) at the last stage. Controls are
    unscaled without limits, as for IPOPT.

    With limits, fatrop runs to `FATROP_BOUNDED_TOL`, and the bounds are declared
    `FATROP_BOUND_RELAX` tighter (|V_i| ≤ 1 − 1e-8,
    |V|² ≤ 1 − 1e-8) so that fatrop's relaxation lands on them; the returned controls are then
    projected onto the bound exactly (a change at rounding level), the states re-run through
    the same RK4 map under them, and the effort and Δv computed from them: every number
    reported is that of an admissible control history."""

    nlp_solver = "fatrop"

    def _shooting(self, ca, opti, step, extra):
        n_steps, c = self.n_steps, self._chief
        bound = 1.0 - FATROP_BOUND_RELAX
        xs, vs = [], []
        for k in range(n_steps + 1):
            xs.append(opti.variable(6))
            if k < n_steps:
                vs.append(opti.variable(3))
        for k in range(n_steps):
            u = self._u_scale * vs[k]
            opti.subject_to(xs[k + 1] == step(xs[k], u, c[:, 3 * k], c[:, 3 * k + 1],
                                              c[:, 3 * k + 2], *([self._omega] if extra else [])))
            if k == 0:
                opti.subject_to(xs[0] == self._x0)
            if self.norm == "box":
                opti.subject_to(opti.bounded(-bound, vs[k], bound))
            elif self.norm == "ball":
                opti.subject_to(ca.sumsqr(vs[k]) <= bound)
        opti.subject_to(xs[-1] == self._xf)
        return ca.horzcat(*xs), ca.horzcat(*vs)

    def solve(self, scenario: Scenario, controls0: np.ndarray | None = None, *,
              x0: np.ndarray | None = None, t0_s: float = 0.0) -> IpoptResult:
        """As `IpoptTransfer.solve`; with limits, the controls projected onto the bound and
        the states and metrics recomputed from them (class doc)."""
        result = super().solve(scenario, controls0, x0=x0, t0_s=t0_s)
        if scenario.limits is None:
            return result
        u_max = float(scenario.limits.u_max_km_s2)
        U = result.controls
        if self.norm == "box":
            U = np.clip(U, -u_max, u_max)
        else:
            U = U * np.minimum(1.0, u_max / np.maximum(np.linalg.norm(U, axis=1), 1e-300))[:, None]
        X = self.rollout(self._x0_value, U)
        return self._result(U, X, result.status, result.iterations, result.solve_s,
                            note="controls projected onto the bound, states re-run")

    def _status(self, stats) -> str:
        """fatrop returns an integer code with `success`: success is reported as IPOPT's
        `Solve_Succeeded` (so both peers map to one `Status`), any other end by CasADi's
        unified status and the code."""
        if stats.get("success"):
            return "Solve_Succeeded"
        return f"{stats.get('unified_return_status')} (fatrop code {stats.get('return_status')})"

    def _choose_solver(self, opti, tol):
        if self.norm is not None:
            tol = max(tol, FATROP_BOUNDED_TOL)
        opti.solver("fatrop", {"structure_detection": "auto", "expand": True,
                               "print_time": False, "debug": False,
                               "fatrop": {"print_level": 0, "tol": tol, "max_iter": 200}})


def solve_fatrop(scenario: Scenario, model: str = "kepler") -> IpoptResult:
    """Build and solve the scenario's discretised problem with fatrop (`FatropTransfer`).

    fatrop has no infeasibility detection of its own: a bounded solve it does not finish is
    put to IPOPT on the same problem (`solve_ipopt`), and reported
    `Infeasible_Problem_Detected` when IPOPT's restoration phase proves it infeasible — the
    test the IPOPT peer's `infeasible` rests on — with fatrop's own iterate, both solves'
    time and iterations, and a `note` saying so; otherwise fatrop's status stands (`failed`)."""
    result = FatropTransfer.for_scenario(scenario, model).solve(scenario)
    if scenario.limits is None or result.status == "Solve_Succeeded":
        return result
    verdict = solve_ipopt(scenario, model)
    if verdict.status != "Infeasible_Problem_Detected":
        return result
    return dataclasses.replace(
        result, status=verdict.status, iterations=result.iterations + verdict.iterations,
        solve_s=result.solve_s + verdict.solve_s,
        note=(result.note + "; " if result.note else "") + "fatrop stopped with "
        f"{result.status}; IPOPT's restoration phase proved the bounded problem infeasible")
