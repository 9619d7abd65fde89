"""The guided methods' names and defaults, importable without JAX (the CLI's `--help`)."""

GUIDED = ("mpsp", "gmpsp")
"""The methods that re-plan (MPSP, G-MPSP)."""
FEEDBACK = ("lqr", "sdre", "fsdre", "lqr-nn")
"""The feedback controllers, flown on the estimate at every step."""
GUIDE_METHODS = (*GUIDED, *(f"{m}-open" for m in GUIDED), *FEEDBACK)
"""What `sff-jax guide --method` flies: MPSP and G-MPSP re-planning (`mpsp`, `gmpsp`) or
open loop (`mpsp-open`, `gmpsp-open`: the first plan flown out), and the feedback
controllers."""
DEFAULT_REPLAN_ITERATIONS = 1
"""Updates a re-plan may take (it stops earlier once the solver's stopping rules hold): one,
a Newton step of the remaining problem from the warm start per guidance instant (the
real-time iteration of nonlinear MPC). On issue 41's case a second update changes no printed
digit of the miss statistics and doubles the cost (docs/performance.md, guidance)."""
