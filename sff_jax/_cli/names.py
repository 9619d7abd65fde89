"""The library's registries that the parsers list (models, methods, SDC forms, gradient outputs,
scenario keys), as plain names.

Building a parser must not import JAX (`sff-jax COMMAND --help` answers in a fraction of a
second), and the modules that hold these registries import it; so the names are repeated here,
and `tests/test_cli_inputs.py` checks that each equals the registry it stands for
(`sff_jax._dynamics.model.MODELS`, `sff_jax._solve.timed.METHODS`, …). The sweep axes are not
repeated: their registry, `sff_jax._batch.axes.AXES`, has no JAX in it.
"""

MODELS = ("hcw", "kepler", "j2", "truth")
"""`sff_jax._dynamics.model.MODELS`' names."""

METHODS = {
    "lqr": "infinite-time LQR tracking on HCW (ch. 4)",
    "sdre": "infinite-time SDRE tracking, CARE every step (ch. 5.1)",
    "fsdre": "finite-time SDRE, hard terminal constraint (ch. 5.2)",
    "mpsp": "MPSP on a discrete map, Euler or RK4 (ch. 6)",
    "gmpsp": "G-MPSP, diffrax plant and vjp adjoint (ch. 7)",
    "lqr-nn": "nominal LQR + online NN identifier and costate networks (ch. 8)",
    "ipopt": "CasADi + IPOPT on the RK4-discretised problem (reference peer)",
    "fatrop": "CasADi + fatrop, the same problem stage-wise (structure-exploiting peer)",
}
"""`sff_jax._solve.timed.METHODS`: {name: description}."""

PEERS = ("ipopt", "fatrop")
"""`sff_jax._solve.timed.PEERS`: the CasADi peers, solved on the host (not jitted)."""

JITTED_METHODS = tuple(m for m in METHODS if m not in PEERS)
"""The methods a sweep batches (`METHODS[m].jitted`)."""

BENCH_METHODS = ("mpsp", "mpsp-euler", "gmpsp", "ipopt", "fatrop", "lqr", "sdre", "fsdre")
"""`sff_jax._batch.bench.BENCH_METHODS`."""

SDC_FORMS = ("1", "1-j2", "2", "2-thesis")
"""`sff_jax._control.sdc.SDC_FORMS`."""

DESIGNS = ("nominal", "plant")
"""`sff_jax._control.sdre.DESIGNS`."""

POSINGS = ("cancel", "thesis")
"""`sff_jax._control.lqr_nn.costate.POSINGS`."""

GRAD_SOLVE_METHODS = ("mpsp", "gmpsp", "lqr", "sdre")
"""`sff_jax._autodiff.report.GRAD_SOLVE_METHODS`."""

GRAD_OUTPUTS = ("effort", "delta_v", "terminal_position_error")
"""`sff_jax._autodiff.report.OUTPUTS`."""

GRAD_OUTPUT_ALIASES = {"terminal_error": "terminal_position_error"}
"""`sff_jax._autodiff.report.OUTPUT_ALIASES`."""

SCENARIO_KEYS = (
    "chief.a_km", "chief.e", "chief.i_deg", "chief.raan_deg", "chief.argp_deg", "chief.nu0_deg",
    "deputy.initial.rho_km", "deputy.initial.theta_deg", "deputy.initial.a_km",
    "deputy.initial.b_km", "deputy.initial.m", "deputy.initial.n",
    "deputy.final.rho_km", "deputy.final.theta_deg", "deputy.final.a_km", "deputy.final.b_km",
    "deputy.final.m", "deputy.final.n",
    "transfer.tf_s", "transfer.dt_s", "weights.q", "weights.r", "model.mu_km3_s2", "model.j2",
    "limits.u_max_km_s2",
)
"""`sff_jax._scenario.keys.SCENARIO_KEYS`: every numeric scenario-file key."""
